"""What the MoveBench task is, without the simulator: env ids, episode cap, control period.

Everything here is plain Python/NumPy, so code that only needs the task's numbers
(a policy loading its checkpoint, the command line parsing ``--envs``) never imports
SAPIEN or ManiSkill. :mod:`movebench.envs.pick_moving` builds the simulated task from
these and registers the ids.
"""

from __future__ import annotations

import numpy as np

from movebench.envs.motion import REGIMES

ENV_SUFFIXES: tuple[str, ...] = tuple(REGIMES)
"""Regime names in the paper's table order (Static, MovingEasy, ..., Teleport)."""
ENV_IDS: tuple[str, ...] = tuple(f"MoveBench-{s}-v1" for s in ENV_SUFFIXES)
"""The ten registered environment ids, in the same order."""

CONTROL_FREQ_HZ = 20
"""Control rate of every MoveBench env (ManiSkill's default ``control_freq``), SPEC §6."""
DT_S = 1.0 / CONTROL_FREQ_HZ
"""Control period (s): one env step, one policy action row (0.05 s)."""
MAX_EPISODE_STEPS = 200
"""Episode cap (control steps, 10 s at 20 Hz), SPEC §6."""

TOOL_DOWN_ROTATION = np.diag([1.0, -1.0, -1.0])
"""Reference TCP orientation of the proprio axis-angle (world frame): tool axis down,
jaw closing along world -y; the xArm6 rest pose within its joint noise."""
