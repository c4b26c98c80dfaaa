"""``python -m ds_mission.evaluate``: the evaluation command (it lives in :mod:`ds_mission.analysis.evaluate`)."""

import sys

from ds_mission.analysis.evaluate import main

if __name__ == "__main__":
    sys.exit(main())
