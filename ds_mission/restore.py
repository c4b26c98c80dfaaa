"""``python -m ds_mission.restore``: a lost sweep folder's trials back from the published tables (it lives in :mod:`ds_mission.analysis.restore`)."""

import sys

from ds_mission.analysis.restore import main

if __name__ == "__main__":
    sys.exit(main())
