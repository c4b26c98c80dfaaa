"""ds_policy: training (SAC, PPO), export to TorchScript, and the policy node.

``ds_policy.load_policy("default")`` loads the shipped E1 policy.
"""

from ds_policy.policy_file import LoadedPolicy, PolicyFileError, export_policy, load_policy, read_metadata

__all__ = ["LoadedPolicy", "PolicyFileError", "export_policy", "load_policy", "read_metadata"]
