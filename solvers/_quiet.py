"""Silence C-level stdout for one-off calls (solver banners at build time only).

Some solver libraries print from C with ``printf`` regardless of their verbosity
settings (qpOASES prints its licence banner whenever a solver is created). Python's
``sys.stdout`` cannot catch that, so file descriptor 1 is pointed at ``/dev/null``
for the duration of the block. It is process-wide, so it is used only around
workspace *builds* (rare, milliseconds), never around per-solve calls.
"""
from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import sys
from collections.abc import Iterator

_LIBC: ctypes.CDLL | None
try:  # C's own stdout buffer must be flushed while fd 1 still points at /dev/null
    _LIBC = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    _LIBC.fflush.argtypes = [ctypes.c_void_p]
except (OSError, AttributeError):
    _LIBC = None


def _flush_c() -> None:
    if _LIBC is not None:
        _LIBC.fflush(None)


@contextlib.contextmanager
def c_stdout_silenced() -> Iterator[None]:
    try:
        sys.stdout.flush()
        _flush_c()
        saved = os.dup(1)
    except (AttributeError, OSError, ValueError):  # no real fd 1 (e.g. some notebooks)
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        try:
            _flush_c()  # text the C code queued (stdout is block-buffered in a pipe)
            sys.stdout.flush()
        finally:
            os.dup2(saved, 1)
            os.close(saved)
            os.close(devnull)
