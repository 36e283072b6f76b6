"""Strict JSON for every file the project writes (config, run_info, eval, summary, comparison,
finetune): NaN and ±Inf become null, numpy and jax values plain Python, and the file is replaced
atomically, so a reader never sees a half-written file and strict parsers (JavaScript's
`JSON.parse`, Python's `json.loads` with `parse_constant` raising) accept every one of them."""
from __future__ import annotations

import json
import math
import os


def jsonable(o):
    """`o` with dict keys as strings, tuples as lists, arrays as (nested) lists, numpy scalars
    as Python numbers and non-finite floats as None."""
    if isinstance(o, dict):
        return {str(k): jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [jsonable(v) for v in o]
    if isinstance(o, (str, bool)) or o is None:
        return o
    if hasattr(o, "__array__"):
        import numpy as np

        a = np.asarray(o)
        return jsonable(a.tolist()) if a.ndim else jsonable(a.item())
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def dumps(obj, **kw) -> str:
    """Strict JSON text of `obj` (`jsonable` first; allow_nan=False as a guard)."""
    return json.dumps(jsonable(obj), allow_nan=False, **kw)


def write_json(path: str, obj, indent: int = 1, **kw) -> str:
    """Write `obj` as strict JSON to `path` through a temporary file and a rename; returns path."""
    text = dumps(obj, indent=indent, **kw)
    tmp = f"{path}.tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
    os.replace(tmp, path)
    return path


def read_json(path: str):
    """The JSON in `path`, or None where the file is missing or unreadable (a cut-short write
    elsewhere, a hand edit): callers treat None as "not there yet"."""
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except (OSError, json.JSONDecodeError):
        return None
