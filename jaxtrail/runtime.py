"""XLA:CPU settings jaxtrail applies before JAX starts (docs/PERF.md, "The CPU training step").

jaxlib 0.9 and 0.10 hand every lone convolution on the CPU to the YNNPACK
library. For the convolutions of jaxtrail's classifiers that path is slower
than XLA's own (Eigen) convolution, most of all for the kernel gradients: the
training steps of the small CNN at 64x64 and of AlexNet at 227x227 both ran
about twice as fast without it (``experiments/bench_classifiers.py --levers``
measures both settings, each against PyTorch in the same process). :data:`CPU_FLAGS` turns it off;
matrix products, reductions and elementwise fusions keep YNNPACK.

``import jaxtrail`` calls :func:`apply` once. It only touches ``XLA_FLAGS`` when

* the installed jaxlib is one these flags were measured on (``0.9 <= jaxlib < 0.11``:
  XLA aborts the process on a flag it does not know, so newer versions are left alone),
* ``XLA_FLAGS`` does not already set ``--xla_cpu_experimental_ynn_fusion_type``
  (yours win), and
* ``JAXTRAIL_XLA_FLAGS`` is not ``0`` (the opt-out).

XLA reads ``XLA_FLAGS`` when its CPU backend starts, so the flags take effect
only if ``jaxtrail`` is imported before the first JAX computation of the
process; :func:`active` says whether they did.
"""

from __future__ import annotations

import os
import sys
from importlib import metadata

CPU_FLAGS = ("--xla_cpu_experimental_ynn_fusion_type=-individual_convolution",)
OPT_OUT = "JAXTRAIL_XLA_FLAGS"
_FLAG_NAME = "--xla_cpu_experimental_ynn_fusion_type"
_TESTED = ((0, 9), (0, 11))  # [low, high) jaxlib (major, minor)


def jaxlib_version() -> tuple[int, ...] | None:
    """The installed jaxlib version as integers (None when jaxlib is not installed)."""
    try:
        text = metadata.version("jaxlib")
    except metadata.PackageNotFoundError:
        return None
    parts = []
    for piece in text.split(".")[:3]:
        digits = "".join(ch for ch in piece if ch.isdigit())
        if not digits:
            break
        parts.append(int(digits))
    return tuple(parts)


def supported(version: tuple[int, ...] | None = None) -> bool:
    """Whether :data:`CPU_FLAGS` are known to the installed (or given) jaxlib version."""
    version = jaxlib_version() if version is None else version
    return version is not None and _TESTED[0] <= tuple(version[:2]) < _TESTED[1]


def flags_for(xla_flags: str, *, version: tuple[int, ...] | None = None, opt_out: str | None = None) -> str:
    """``xla_flags`` with :data:`CPU_FLAGS` appended where :func:`apply` would append them.

    Args:
      xla_flags: the current ``XLA_FLAGS`` value ("" when unset).
      version: jaxlib ``(major, minor, ...)``; the installed one when None.
      opt_out: the value of ``JAXTRAIL_XLA_FLAGS`` (``"0"`` leaves the flags alone).

    Returns:
      The new ``XLA_FLAGS`` value (``xla_flags`` itself when nothing is added).
    """
    if (opt_out or "").strip() == "0" or _FLAG_NAME in xla_flags or not supported(version):
        return xla_flags
    return " ".join(part for part in (xla_flags.strip(), *CPU_FLAGS) if part)


def apply(environ=None) -> bool:
    """Appends :data:`CPU_FLAGS` to ``XLA_FLAGS`` in ``environ`` (``os.environ``) when allowed.

    Returns:
      Whether ``XLA_FLAGS`` was changed. A JAX backend started before this call
      does not see the change (see :func:`active`).
    """
    environ = os.environ if environ is None else environ
    before = environ.get("XLA_FLAGS", "")
    after = flags_for(before, opt_out=environ.get(OPT_OUT))
    if after == before:
        return False
    environ["XLA_FLAGS"] = after
    return True


def active() -> bool:
    """Whether :data:`CPU_FLAGS` are in effect: in ``XLA_FLAGS`` and no JAX backend ran before jaxtrail's import.

    (A backend started earlier read ``XLA_FLAGS`` without them, unless the user had set them.)
    """
    return _carries_flags(os.environ.get("XLA_FLAGS", "")) and (not _STARTED_BEFORE or _SET_BEFORE)


def started_before() -> bool:
    """Whether a JAX backend was already running when jaxtrail was imported (the flags then came too late)."""
    return _STARTED_BEFORE


def _backends_started() -> bool:
    bridge = sys.modules.get("jax._src.xla_bridge")
    return bool(bridge is not None and getattr(bridge, "_backends", None))


def _carries_flags(xla_flags: str) -> bool:
    return all(flag in xla_flags for flag in CPU_FLAGS)


# Snapshots at import, before apply(): did a backend already run, and had the user set the flags?
_STARTED_BEFORE = _backends_started()
_SET_BEFORE = _carries_flags(os.environ.get("XLA_FLAGS", ""))
