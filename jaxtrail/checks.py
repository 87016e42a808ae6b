"""Arguments checked at the boundary, the same way everywhere: a clear error naming the argument."""

from __future__ import annotations

import math
import numbers
from typing import NamedTuple, Sequence

import numpy as np


def as_image_size(value, name: str = "image_size") -> tuple[int, int]:
    """``(H, W)`` from an int (a square: ``48`` is ``(48, 48)``) or a pair (tuple, list, array).

    Raises:
      ValueError: not one or two positive integers, naming ``name``.
    """
    if isinstance(value, bool):
        raise ValueError(f"{name} must be an int or (H, W) of positive ints, got {value!r}")
    values: Sequence = (value, value) if isinstance(value, int) or hasattr(value, "__index__") else value
    try:
        pair = tuple(values)
    except TypeError:
        raise ValueError(f"{name} must be an int or (H, W) of positive ints, got {value!r}") from None
    if len(pair) != 2 or any(isinstance(v, bool) or int(v) != v or int(v) < 1 for v in pair):
        raise ValueError(f"{name} must be an int or (H, W) of positive ints, got {value!r}")
    return int(pair[0]), int(pair[1])


__all__ = ["as_image_size"]


#: The largest value an int32 field (a head's iteration caps) holds.
INT32_MAX = 2**31 - 1


class Range(NamedTuple):
    """The values a number may take: above ``low`` (``low_open``: strictly), up to ``high``
    (``high_open``: strictly; ``None``: no bound), an integer where ``integer``."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    integer: bool = False

    def describe(self) -> str:
        kind = "an integer" if self.integer else "a number"
        parts = []
        if self.low is not None:
            parts.append(f"{'>' if self.low_open else '>='} {_number(self.low)}")
        if self.high is not None:
            parts.append(f"{'<' if self.high_open else '<='} {_number(self.high)}")
        return f"{kind} {' and '.join(parts)}" if parts else kind


def _number(x) -> str:
    return str(int(x)) if float(x).is_integer() else f"{x:g}"


def check_range(value, allowed: Range, name: str):
    """``value`` if it is a finite real number (Python's or NumPy's; a bool is not) in
    ``allowed``, an integer type where ``allowed.integer``, else a ValueError naming
    ``name``, the value and the allowed range."""
    ok = isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))
    if ok and allowed.integer:
        ok = isinstance(value, numbers.Integral)
    try:
        ok = ok and math.isfinite(value)
    except OverflowError:  # an int too large for a float: beyond every bound here
        ok = False
    if ok and allowed.low is not None:
        ok = value > allowed.low if allowed.low_open else value >= allowed.low
    if ok and allowed.high is not None:
        ok = value < allowed.high if allowed.high_open else value <= allowed.high
    if not ok:
        raise ValueError(f"{name}: must be {allowed.describe()}, got {value!r}")
    return value
