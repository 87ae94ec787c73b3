"""MoveBench environments; importing registers the ten ``MoveBench-*-v1`` ids."""

from movebench.envs.pick_moving import (
    DEFAULT_ROBOT_UID,
    ENV_IDS,
    ENV_SUFFIXES,
    LIFT_SUCCESS_M,
    MAX_EPISODE_STEPS,
    ROBOT_BASE_POSITION_M,
    SPAWN_CENTER_M,
    SPAWN_HALF_SIZE_M,
    TABLE_REGION,
    MoveBenchPickEnv,
)

__all__ = [
    "DEFAULT_ROBOT_UID",
    "ENV_IDS",
    "ENV_SUFFIXES",
    "LIFT_SUCCESS_M",
    "MAX_EPISODE_STEPS",
    "ROBOT_BASE_POSITION_M",
    "SPAWN_CENTER_M",
    "SPAWN_HALF_SIZE_M",
    "TABLE_REGION",
    "MoveBenchPickEnv",
]
