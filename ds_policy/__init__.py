"""ds_policy: training (SAC, PPO), export to TorchScript, and the policy node.

``ds_policy.load_policy("default")`` loads the shipped E1 policy.
"""

import os

# idle OpenMP threads sleep instead of spinning: a spinning team beside another busy process made
# one SAC update 30-60x slower here (read once, when torch loads OpenMP: before the first import)
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from ds_policy.policy_file import LoadedPolicy, PolicyFileError, export_policy, load_policy, read_metadata

__all__ = ["LoadedPolicy", "PolicyFileError", "export_policy", "load_policy", "read_metadata"]
