"""``python -m ds_mission.sweep``: ablation studies on Ray (it lives in :mod:`ds_mission.analysis.sweep`)."""

import sys

from ds_mission.analysis.sweep import main

if __name__ == "__main__":
    sys.exit(main())
