"""ds_mission: missions, Monte Carlo evaluation and analysis, the mission node and the recorder."""
