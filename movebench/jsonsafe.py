"""Plain JSON from NumPy-laden data: what every record, config and report of MoveBench is written as.

The bottom of the package: imports nothing of ``movebench``, so a wrapper (its
``config()`` and diagnostics) and the results files (their lines and config hashes)
share one conversion.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np


def json_safe(x: Any) -> Any:
    """``x`` as plain JSON data: NumPy scalars/arrays to Python, NaN/inf to None."""
    if isinstance(x, bool) or x is None or isinstance(x, str):
        return x
    if isinstance(x, (int, np.integer)) and not isinstance(x, np.bool_):
        return int(x)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else None
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    return str(x)


def canonical_json(x: Any) -> str:
    """Compact JSON with sorted keys (what the hash and the file lines use)."""
    return json.dumps(json_safe(x), sort_keys=True, separators=(",", ":"), allow_nan=False)
