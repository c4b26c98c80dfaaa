"""``python -m ds_mission.recheck``: the cited policy files of a published ablation folder on missions its tables never flew (it lives in :mod:`ds_mission.analysis.recheck`)."""

import sys

from ds_mission.analysis.recheck import main

if __name__ == "__main__":
    sys.exit(main())
