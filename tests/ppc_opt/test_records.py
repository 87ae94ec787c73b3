"""Keyword constructors of the hot-path records (ppc_opt.records)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ppc_opt.correct import Correction, _new_correction
from ppc_opt.records import keyword_factory
from ppc_opt.wrapper import ResetTrace


def _correction_kwargs() -> dict:
    return dict(chunk=np.ones((2, 7)), alpha=1.5, k_exec=2, deltas=np.zeros((2, 3)), residual=np.ones(3),
                dp=np.full(3, 0.01), mode_used="qp", enabled_constraints=("vmax",), active_constraints=(),
                status="ok", solver_status="solved", iterations=3, time_s=1e-5, fallback_reason=None,
                bypass_reason=None, time_limit_exceeded=True)


def test_frozen_record_equals_the_class_constructor():
    kw = _correction_kwargs()
    a, b = _new_correction(**kw), Correction(**kw)
    assert type(a) is Correction
    for f in dataclasses.fields(Correction):
        assert getattr(a, f.name) is getattr(b, f.name)
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.alpha = 2.0                                        # still frozen
    kw.pop("time_limit_exceeded")
    assert _new_correction(**kw).time_limit_exceeded is False   # the declared default


def test_missing_unknown_or_positional_arguments_raise():
    kw = _correction_kwargs()
    with pytest.raises(TypeError, match="alpha"):
        _new_correction(**{k: v for k, v in kw.items() if k != "alpha"})
    with pytest.raises(TypeError, match="q"):
        _new_correction(**kw, q=None)
    with pytest.raises(TypeError):
        _new_correction(*kw.values())


def test_non_frozen_record():
    make = keyword_factory(ResetTrace)
    names = [f.name for f in dataclasses.fields(ResetTrace)]
    kw = {n: i for i, n in enumerate(names)}
    assert dataclasses.asdict(make(**kw)) == dataclasses.asdict(ResetTrace(**kw)) == kw


def test_frozen_without_slots_is_refused():
    @dataclasses.dataclass(frozen=True)
    class NoSlots:
        x: int

    with pytest.raises(TypeError, match="slots"):
        keyword_factory(NoSlots)
