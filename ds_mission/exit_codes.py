"""The exit codes of every command, one table for all (docs/ros-stack.md and docs/bad-input.md
show it), and the one-line error they print for input they refuse. The codes and helpers live in
:mod:`ds_sim.command_line` (the lowest layer, so that ``ds_policy.train`` and the analysis
commands share them); this module is the ROS side's name for them.

| code | meaning |
|---|---|
| 0 | done: the mission succeeded; the tool did its work |
| 1 | the flight ended in a crash or timeout; compare_policy: actions beyond the tolerances; ``ds_mission.recheck``: a cited file beyond its tolerance; ``optimal_control cycle``: the solver found no cycle |
| 2 | cannot run: refused input (argument, number, policy file, a policy that does not fit, ``--out``, run directory, bag, ROS_DOMAIN_ID, port), or the stack could not fly (a node died, no outcome within ``--flight-timeout``) |
| 3 | the flight reached its outcome but the recorder died (the launcher repaired the bag) |
| 130 | interrupted (Ctrl-C, SIGTERM) |

The commands: ``scripts/run_stack.py``, ``swap_policy.py``, ``replay.py``, ``plot_bag.py``,
``compare_policy.py``, ``record_video.py``, ``python -m ds_policy.train``,
``python -m ds_mission.evaluate``, ``python -m ds_mission.optimal_control``,
``python -m ds_mission.sweep``, ``python -m ds_mission.recheck``, ``python -m ds_mission.summary``, and the ``ds-*`` nodes started by hand (0 after a stop, 2 for refused input).
"""

from ds_sim.command_line import (
    CANNOT_RUN,
    FLIGHT_FAILED,
    INTERRUPTED,
    RECORDER_DIED,
    SUCCESS,
    ArgumentParser,
    fail,
    one_line,
)

__all__ = ["CANNOT_RUN", "FLIGHT_FAILED", "INTERRUPTED", "RECORDER_DIED", "SUCCESS", "ArgumentParser", "fail",
           "one_line"]
