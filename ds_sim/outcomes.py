"""Episode outcome and crash-reason codes (int8 per episode) and the names ``info`` shows."""

import numpy as np

RUNNING, SUCCESS, CRASH, TIMEOUT = 0, 1, 2, 3
OUTCOMES = np.array(["", "success", "crash", "timeout"])

ALTITUDE, AIRSPEED, STEEP, NONFINITE = 1, 2, 3, 4
CRASH_REASONS = np.array(
    ["", "altitude below z_min", "airspeed at or below u_min", "flight-path angle beyond theta_limit", "non-finite state"]
)
