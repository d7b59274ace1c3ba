"""Numbers read from vendor sensor files (Ouster metadata, Velodyne calibrations):
finite ints and floats only, since JSON/YAML strings and booleans would otherwise
slip through a float() conversion."""

from __future__ import annotations

import math
from typing import Any

from common.errors import InputError


def is_number(v: Any) -> bool:
    """A finite int or float (YAML/JSON strings and booleans are refused, not converted)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def number_list(value: Any, where: str, n: int | None = None) -> list[float]:
    ok = isinstance(value, list) and all(is_number(v) for v in value)
    if not ok or (n is not None and len(value) != n):
        size = f"{n} " if n is not None else ""
        raise InputError(f"{where}: expected a list of {size}finite numbers")
    return [float(v) for v in value]
