"""Pace-and-Path Correction: a closed-form, training-free correction of action chunks
for a moving target, and its constrained-QP form.

Public API (SPEC §1)::

    ppc_opt.correct(chunk, v, *, mode="closed", accel=None, dp=None, tcp=None,
                    jacobian=None, reach_rows=None, config=None) -> Correction

``tcp`` switches the workspace constraint on, ``jacobian`` the joint-velocity one and
``reach_rows`` (caller-built rows ``A p <= b`` on the TCP waypoints) the reachability
one (qp/auto; docs/api.md "Constraints"). The stateful wrapper is :class:`PPC`.
"""
from ppc_opt.config import CONSTRAINT_NAMES, PPCConfig
from ppc_opt.correct import BatchCorrection, Correction, correct, correct_batch, identity
from ppc_opt.errors import PPCError, PPCInputError
from ppc_opt.wrapper import PPC, ResetTrace

__all__ = [
    "CONSTRAINT_NAMES",
    "PPCConfig",
    "Correction",
    "BatchCorrection",
    "correct",
    "correct_batch",
    "identity",
    "PPC",
    "ResetTrace",
    "PPCError",
    "PPCInputError",
]
