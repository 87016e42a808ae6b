"""Training curves and sweep results as TensorBoard event files, beside the JSON.

The JSON files stay the record the stages read (docs/CONTRACTS.md); these are for looking at
the numbers with the tools researchers use: ``tensorboard --logdir RUN`` shows every
classifier's training curve, a sweep's table (TensorBoard's HParams tab) and PPO's curves.
Written through tensorboardX's ``SummaryWriter``.

* :func:`write_scalars`: series of numbers by name (a tag such as ``train/loss``), one point
  per step; NaN and infinite values are left out (TensorBoard cannot draw them).
* :func:`write_table`: rows of a table, each row one run under the folder with its parameters
  and metrics (TensorBoard's HParams plugin), for a sweep's grid.
* :func:`read_scalars`: the scalars of a folder back, through TensorBoard's own reader
  (``tensorboard`` installed: the ``test`` extra has it).

Each call writes its whole folder into a scratch folder beside it and then renames it over
the target (:func:`jaxtrail.io.replaced_folder`, the mechanism of the commands' output units),
so that a reader never sees half a folder, a killed call leaves the previous one, and a
rewrite (a resumed training's curve, longer by an epoch) replaces the old one.
"""

from __future__ import annotations

import math
import os
from typing import Mapping, Sequence

from jaxtrail import io

#: The folder name the stages write their event files to, inside their own folder.
EVENTS_DIR = "tb"


def _replace_dir(target: str | os.PathLike, fill) -> str:
    """Runs ``fill(folder)`` on a scratch folder beside ``target`` that then takes its place
    whole (:func:`jaxtrail.io.replaced_folder`, which gives it the umask's mode; tensorboardX's
    own files and folders get theirs as any new file does)."""
    with io.replaced_folder(target) as staging:
        fill(str(staging))
    return os.path.abspath(os.fspath(target))


def _writer(folder: str):
    from tensorboardX import SummaryWriter

    return SummaryWriter(logdir=folder, flush_secs=3600)


def _finite(value) -> bool:
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


def write_scalars(log_dir: str | os.PathLike, series: Mapping[str, Sequence[float]],
                  steps: Sequence[int] | None = None) -> str:
    """Writes each series of ``series`` as a TensorBoard scalar (its name the tag).

    Args:
      log_dir: the folder (replaced whole: module docstring).
      series: ``{tag: values}``, every series as long as ``steps``.
      steps: the step of each value (default ``0, 1, ...``).

    Returns:
      The folder.

    Raises:
      ValueError: series of different lengths, or ``steps`` of another length, naming the tag.
    """
    series = {str(tag): list(values) for tag, values in series.items()}
    lengths = {tag: len(values) for tag, values in series.items()}
    n = len(steps) if steps is not None else (max(lengths.values()) if lengths else 0)
    bad = [f"{tag} ({length})" for tag, length in lengths.items() if length != n]
    if bad:
        raise ValueError(f"write_scalars: every series needs {n} values (one per step); got {', '.join(bad)}")
    steps = list(range(n)) if steps is None else [int(s) for s in steps]

    def fill(folder):
        writer = _writer(folder)
        try:
            for tag, values in series.items():
                for step, value in zip(steps, values):
                    if _finite(value):
                        writer.add_scalar(tag, float(value), step)
        finally:
            writer.close()

    return _replace_dir(log_dir, fill)


def write_table(log_dir: str | os.PathLike, rows: Sequence[Mapping], params: Sequence[str],
                metrics: Sequence[str]) -> str:
    """Writes each row of a table as one run ``row-<i>`` under ``log_dir`` with its
    ``params`` (numbers, strings or booleans) and ``metrics`` (numbers; NaN left out), for
    TensorBoard's HParams tab.

    Raises:
      ValueError: a row without one of the columns, naming the row and the column.
    """
    rows = list(rows)
    for i, row in enumerate(rows):
        missing = [c for c in (*params, *metrics) if c not in row]
        if missing:
            raise ValueError(f"write_table: row {i} has no column(s) {missing}")

    def plain(value):
        if isinstance(value, (bool, int, float, str)):
            return value
        if hasattr(value, "item"):
            return value.item()
        return str(value)

    def fill(folder):
        width = len(str(max(len(rows) - 1, 0)))
        for i, row in enumerate(rows):
            writer = _writer(os.path.join(folder, f"row-{i:0{width}d}"))
            try:
                writer.add_hparams({p: plain(row[p]) for p in params},
                                   {m: float(row[m]) for m in metrics if _finite(row[m])}, name=".")
            finally:
                writer.close()

    return _replace_dir(log_dir, fill)


def read_scalars(log_dir: str | os.PathLike) -> dict[str, tuple[list[int], list[float]]]:
    """``{tag: (steps, values)}`` of the scalars in ``log_dir`` (its own event files, not its
    subfolders'), read by TensorBoard's ``EventAccumulator``."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    accumulator = EventAccumulator(os.fspath(log_dir))
    accumulator.Reload()
    return {tag: ([e.step for e in accumulator.Scalars(tag)], [e.value for e in accumulator.Scalars(tag)])
            for tag in accumulator.Tags()["scalars"]}


__all__ = ["EVENTS_DIR", "read_scalars", "write_scalars", "write_table"]
