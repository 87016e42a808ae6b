"""Arguments checked at the boundary, the same way everywhere: a clear error naming the argument."""

from __future__ import annotations

import math
import numbers
import os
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


def available_memory(device=None) -> int | None:
    """Bytes a compiled call may still use on ``device`` (a ``jax.Device``; ``None``: the
    host): a GPU's memory limit less what is in use (``Device.memory_stats``), the host's
    ``MemAvailable`` (``/proc/meminfo``), else its free physical pages; ``None`` when the
    platform says neither."""
    if device is not None and getattr(device, "platform", "cpu") != "cpu":
        stats = device.memory_stats() or {}
        if "bytes_limit" in stats:
            return int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))
        return None
    try:
        with open("/proc/meminfo") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        return None


def compiled_bytes(compiled) -> int | None:
    """The bytes a compiled JAX call holds while it runs: its arguments, outputs and
    temporaries (XLA's ``memory_analysis``; aliased buffers once); ``None`` where the backend
    gives no analysis."""
    try:
        stats = compiled.memory_analysis()
    except (AttributeError, NotImplementedError, RuntimeError):
        return None
    if stats is None:
        return None
    return int(stats.argument_size_in_bytes + stats.output_size_in_bytes + stats.temp_size_in_bytes
               - stats.alias_size_in_bytes)


def _gib(n: float) -> str:
    return f"{n / 2**30:.1f} GiB" if n >= 2**30 else f"{n / 2**20:.1f} MiB"


def check_fits(needed: int | None, count: int, name: str, unit: str, available: int | None = None, *,
               advice: str = "ask for fewer") -> None:
    """Refuses a request of ``count`` ``unit``s (the field ``name``) whose compiled call needs
    ``needed`` bytes when fewer are available (:func:`available_memory` unless given), before
    it runs; the message gives the estimate, the memory available and how many would fit.
    Nothing is checked when either number is unknown."""
    available = available_memory() if available is None else available
    if needed is None or available is None or needed <= available:
        return
    per = needed / max(int(count), 1)
    fit = int(available // per) if per > 0 else 0
    raise ValueError(f"{name}: {count} {unit}(s) in one compiled call need about {_gib(needed)} "
                     f"({_gib(per)} per {unit}, XLA's memory analysis), more than the {_gib(available)} "
                     f"available here; at most about {fit} fit: {advice}")


def check_compiled_fits(compiled, count: int, name: str, unit: str, *, advice: str = "ask for fewer") -> None:
    """:func:`check_fits` for a compiled JAX call about to run on the default device: the
    bytes it needs (:func:`compiled_bytes`) against what that device has available."""
    import jax

    check_fits(compiled_bytes(compiled), count, name, unit, available_memory(jax.devices()[0]), advice=advice)


__all__ = ["INT32_MAX", "Range", "as_image_size", "available_memory", "check_compiled_fits", "check_fits",
           "check_range", "compiled_bytes"]
