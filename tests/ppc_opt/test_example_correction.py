"""``python -m ppc_opt.example_correction``: the tables it prints hold what it claims."""
from __future__ import annotations

import pytest

from ppc_opt import example_correction as ex
from ppc_opt.config import PPCConfig


def test_one_control_period_definition():
    assert ex.DT_S == PPCConfig().dt_s


def test_slow_scene_closed_equals_qp_and_beats_the_bare_chunk():
    _, rows = ex.scene("slow", 0.20, 0.05)
    bare, closed, qp = rows
    assert [r[0] for r in rows] == ["bare chunk", "closed", "qp"]
    assert closed[1] == qp[1] and closed[2] == qp[2]                 # alpha, K_exec: no constraint active
    assert float(closed[3]) < float(bare[3]) / 10                     # mean tracking error, mm
    assert qp[6] == "none" and qp[7] == "ok / solved"


def test_fast_scene_the_speed_bound_binds_only_in_qp():
    _, rows = ex.scene("fast", 0.80, 0.50)
    _, closed, qp = rows
    assert float(closed[9]) > 1.0                                      # closed exceeds 1 m/s per axis
    assert float(qp[9]) == pytest.approx(1.0, abs=5e-3) and "vmax" in qp[6]
