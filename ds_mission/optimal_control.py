"""Optimal control of dynamic soaring: periodic cycles, minimum wind and envelopes by direct
collocation (CasADi + IPOPT); see docs/optimal-control.md and
``ds_mission.analysis.optimal_control``.

    python -m ds_mission.optimal_control cycle --w-ref 10 --delta 0.8 --z0 4 --psi-t 90 --json OUT.json
    python -m ds_mission.optimal_control min-wind --delta 0.8 --z0 4 --json OUT.json
    python -m ds_mission.optimal_control envelope --w-ref 6 10 18 --out DIR
"""

from ds_mission.analysis.optimal_control.cli import main

if __name__ == "__main__":
    main()
