"""Arguments checked at the boundary, the same way everywhere: a clear error naming the argument."""

from __future__ import annotations

from typing import Sequence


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
