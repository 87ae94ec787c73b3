"""Keyword constructors for the hot-path records (``Correction``, ``ResetTrace``).

Records are built by keyword (issue 8: a positional call silently shifts every field
when one is added), but a keyword call of a dataclass goes through ``type.__call__``,
which packs the keywords into a dict: 2 us more than a positional call for the 27
fields of ``ResetTrace``, and a frozen dataclass's ``__init__`` pays one
``object.__setattr__`` per field on top (docs/benchmarks.md). :func:`keyword_factory`
generates, once per class, a plain function with keyword-only parameters (a vectorcall:
no dict) that fills the instance: a non-frozen class through its positional
``__init__``, a frozen ``slots`` class through its slot descriptors (what
``object.__setattr__`` does, without the per-field frozen check). Generated from
``dataclasses.fields``, so it cannot drift from the class; same code generation as
``dataclasses`` itself uses.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, TypeVar

R = TypeVar("R")


def keyword_factory(cls: type[R]) -> Callable[..., R]:
    """A keyword-only constructor of dataclass ``cls`` (fields and defaults as declared).

    Parameters
    ----------
    cls : dataclass type
        A frozen class must use ``slots=True``.

    Returns
    -------
    callable
        ``make(*, field=value, ...) -> cls``: same instance as ``cls(field=value, ...)``;
        a missing or unknown keyword raises ``TypeError`` as the class would.
    """
    flds = [f for f in dataclasses.fields(cls) if f.init]  # type: ignore[arg-type]
    names = [f.name for f in flds]
    env: dict[str, Any] = {"_cls": cls, "_new": object.__new__}
    params = []
    for f in flds:
        if f.default is not dataclasses.MISSING:
            env[f"_d_{f.name}"] = f.default
            params.append(f"{f.name}=_d_{f.name}")
        elif f.default_factory is not dataclasses.MISSING:
            raise TypeError(f"{cls.__name__}.{f.name}: default_factory fields are not supported")
        else:
            params.append(f.name)
    frozen = cls.__dataclass_params__.frozen  # type: ignore[attr-defined]
    if frozen:
        if "__slots__" not in cls.__dict__:
            raise TypeError(f"{cls.__name__}: a frozen record needs slots=True")
        body = ["    o = _new(_cls)"]
        for name in names:
            env[f"_s_{name}"] = cls.__dict__[name].__set__   # the slot's member descriptor
            body.append(f"    _s_{name}(o, {name})")
        body.append("    return o")
    else:
        body = [f"    return _cls({', '.join(names)})"]
    src = f"def make(*, {', '.join(params)}):\n" + "\n".join(body) + "\n"
    exec(src, env)  # noqa: S102 - generated from the class's own field names
    make = env["make"]
    make.__name__ = make.__qualname__ = f"make_{cls.__name__}"
    make.__doc__ = f"Keyword-only constructor of :class:`{cls.__module__}.{cls.__name__}`."
    return make
