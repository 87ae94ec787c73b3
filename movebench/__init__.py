"""MoveBench: ten ManiSkill 3 pick environments that differ only in how the target moves.

``import movebench`` registers the xArm6 agent and the ten environment ids
(``movebench.ENV_IDS``) with ManiSkill and Gymnasium; the simulator is imported then.
"""

from movebench.envs import ENV_IDS, MoveBenchPickEnv  # noqa: F401  (registers the envs)

__all__ = ["ENV_IDS", "MoveBenchPickEnv"]
