"""Loading and running a policy imports no simulator (docs/architecture.md, "Environment registration").

Each check runs in a fresh interpreter, since this test process has SAPIEN loaded by
other tests already.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
CHECKPOINT = ROOT / "checkpoints" / "bc_movebench"
SIMULATOR = ("sapien", "mani_skill")


def _loaded_after(code: str) -> list[str]:
    """The simulator packages in ``sys.modules`` after running ``code`` in a new interpreter."""
    probe = f"{code}\nimport sys\nprint(sorted(m for m in {SIMULATOR!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return eval(out.stdout.strip().splitlines()[-1])


def test_the_probe_sees_the_simulator():
    # the check itself can fail: registering the envs does import both packages
    assert _loaded_after("from movebench.envs import register_envs; register_envs()") == ["mani_skill", "sapien"]


@pytest.mark.parametrize("code", [
    "import movebench",
    "import movebench.policies.bc",
    "import movebench.envs, movebench.robot, movebench.envs.objects, movebench.robot.kinematics",
    "from movebench.cli import build_parser; build_parser()",
])
def test_imports_load_no_simulator(code):
    assert _loaded_after(code) == []


def test_loading_and_running_the_shipped_checkpoint_loads_no_simulator():
    code = f"""
import numpy as np
from movebench.policies.base import Snapshot
from movebench.policies.bc import BCChunkPolicy
policy = BCChunkPolicy.load({str(CHECKPOINT)!r})
snap = Snapshot(tick=0, tcp_pos_m=np.array([-0.2, 0.0, 0.2]), tcp_axis_angle_rad=np.zeros(3), gripper_width_m=0.086,
                qpos_rad=np.zeros(6), obj_pos_m=np.array([-0.1, 0.0, 0.02]), obj_quat_wxyz=np.array([1.0, 0, 0, 0]),
                obj_vel_reported_mps=np.zeros(3), instruction="Pick up the tomato soup can.", holding=False)
chunk = policy.predict_chunk(snap)
assert chunk.shape == (policy.chunk_size, 7) and np.all(np.isfinite(chunk)), chunk.shape
"""
    assert _loaded_after(code) == []
