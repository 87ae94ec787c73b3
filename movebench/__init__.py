"""MoveBench: ten ManiSkill 3 pick environments that differ only in how the target moves.

``import movebench`` imports no simulator (so a policy loads without SAPIEN).
:func:`movebench.envs.register_envs` registers the xArm6 agent and the ten environment
ids (``movebench.ENV_IDS``) with ManiSkill and Gymnasium; reading
``movebench.MoveBenchPickEnv`` does the same (PEP 562). See docs/architecture.md for
the package layout and the layer rule.
"""

from __future__ import annotations

import importlib
from typing import Any

from movebench.envs.constants import ENV_IDS


def __getattr__(name: str) -> Any:
    if name == "MoveBenchPickEnv":  # imports the simulator and registers the ids
        return importlib.import_module("movebench.envs.pick_moving").MoveBenchPickEnv
    raise AttributeError(f"module 'movebench' has no attribute {name!r}")


__all__ = ["ENV_IDS", "MoveBenchPickEnv"]
