"""MoveBench environments: the pick task, its motion regimes and its objects (SPEC §6).

=====================  ==========================================================
module                 holds
=====================  ==========================================================
``constants``          env ids, control period ``DT_S``, episode cap (no simulator)
``motion``             the ten motion regimes as pure rules (no simulator)
``objects``            the nine-object pool and its instructions (no simulator)
``pick_moving``        the ManiSkill task; importing it registers the ten ids
=====================  ==========================================================

Registration: the ten ``MoveBench-*-v1`` ids are registered with ManiSkill and
Gymnasium when :mod:`movebench.envs.pick_moving` is imported, i.e. by
:func:`register_envs` or by reading one of its names from this package
(``movebench.envs.MoveBenchPickEnv``, ``TABLE_REGION``, ...; PEP 562). Importing
``movebench.envs`` itself does not import the simulator, so that a policy can use the
object pool and the env constants, and load its checkpoint, without SAPIEN
(docs/architecture.md, "Environment registration").
"""

from __future__ import annotations

import importlib
from typing import Any

from movebench.envs.constants import CONTROL_FREQ_HZ, DT_S, ENV_IDS, ENV_SUFFIXES, MAX_EPISODE_STEPS

#: Names read from :mod:`movebench.envs.pick_moving` on first access (imports the simulator).
_SIMULATOR_NAMES = (
    "DEFAULT_ROBOT_UID",
    "LIFT_SUCCESS_M",
    "ROBOT_BASE_POSITION_M",
    "SPAWN_CENTER_M",
    "SPAWN_HALF_SIZE_M",
    "TABLE_REGION",
    "MoveBenchPickEnv",
)


def register_envs() -> tuple[str, ...]:
    """Register the ten ``MoveBench-*-v1`` ids with ManiSkill and Gymnasium; return them.

    Imports SAPIEN and ManiSkill (:mod:`movebench.envs.pick_moving`); calling it again
    does nothing more.
    """
    importlib.import_module("movebench.envs.pick_moving")
    return ENV_IDS


def __getattr__(name: str) -> Any:
    if name in _SIMULATOR_NAMES:
        return getattr(importlib.import_module("movebench.envs.pick_moving"), name)
    raise AttributeError(f"module 'movebench.envs' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_SIMULATOR_NAMES])


__all__ = [
    "CONTROL_FREQ_HZ",
    "DT_S",
    "ENV_IDS",
    "ENV_SUFFIXES",
    "MAX_EPISODE_STEPS",
    "register_envs",
    *_SIMULATOR_NAMES,
]
