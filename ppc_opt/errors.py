"""Exceptions of the PPC operator.

Every error a caller can cause carries the offending argument's name and what was
expected (shape, unit), so the message alone says how to fix the call::

    PPCInputError: chunk: expected shape (T_policy >= 16, 7) in (m/step, rad/step,
    gripper), got (12, 6)
"""
from __future__ import annotations

from typing import Any


class PPCError(Exception):
    """Base class of every exception raised by ``ppc_opt``."""


class PPCInputError(PPCError, ValueError):
    """A caller-supplied argument (or config field) is invalid.

    Attributes
    ----------
    argument : str
        Name of the argument or config field, e.g. ``"chunk"`` or ``"config.K"``.
    expected : str
        What was expected: shape, unit, range.
    got : str
        What was received (a short repr: a shape, a value).
    """

    def __init__(self, argument: str, expected: str, got: Any = None) -> None:
        self.argument = argument
        self.expected = expected
        self.got = "" if got is None else str(got)
        message = f"{argument}: expected {expected}"
        if got is not None:
            message += f", got {self.got}"
        super().__init__(message)

