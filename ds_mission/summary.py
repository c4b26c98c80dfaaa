"""``python -m ds_mission.summary``: one study of a published ablation folder as the README's short table (it lives in :mod:`ds_mission.analysis.study_summary`)."""

import sys

from ds_mission.analysis.study_summary import main

if __name__ == "__main__":
    sys.exit(main())
