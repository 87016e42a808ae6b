"""The threshold stage: the run's one gate threshold, DL-Cooper's eq. 7.

Run by ``jaxtrail reproduce`` after the extraction, and by ``jaxtrail fuse`` beside its
predictions. Reads the split the fusion heads train on (``FEATURES_DIR/fusion.npz``, else
``train.npz``: :func:`jaxtrail.contracts.fit_split`) and writes ``threshold.json``
(:func:`jaxtrail.contracts.write_threshold`): eq. 7 on every pair of that split
(:func:`jaxtrail.analysis.choose_threshold`, docs/METHOD.md, threshold choice).

It owns the ``analysis`` section's threshold options (grid, eq. 7's smoothing and least
count): changing them reruns this stage and those after it, never the heads' fits.
"""

from __future__ import annotations

import logging
import os
from typing import Callable

from jaxtrail import analysis, contracts
from jaxtrail.configs import AnalysisConfig

_log = logging.getLogger(__name__)


def choose(features_dir: str | os.PathLike, out_dir: str | os.PathLike,
           analysis_cfg: AnalysisConfig = AnalysisConfig(), *, log: Callable[[str], None] = _log.info) -> dict:
    """Chooses the threshold on ``features_dir``'s fit split and writes ``out_dir/threshold.json``.

    Args:
      features_dir: FEATURES_DIR of the extraction.
      out_dir: the folder to write ``threshold.json`` into.
      analysis_cfg: the threshold grid, eq. 7's smoothing and its least count.
      log: progress messages.

    Returns:
      The choice, as written.
    """
    split, arrays = contracts.read_fit_split(features_dir)
    if split != "fusion":
        log(f"threshold: {features_dir}/fusion.npz not found; eq. 7 on the 'train' split instead")
    choice = analysis.choose_threshold(arrays, split, analysis_cfg.thresholds(), smoothing=analysis_cfg.eq7_smoothing,
                                       min_count=analysis_cfg.eq7_min_count)
    os.makedirs(out_dir, exist_ok=True)
    contracts.write_threshold(out_dir, choice)
    log(f"threshold: eq. 7 on {split}: {choice['threshold']:.2f} (at least {max(analysis_cfg.eq7_min_count, 1)} of "
        f"each count; without that minimum: {choice['threshold_interior']:.2f}; exact eq. 7: "
        f"{choice['threshold_exact']:.2f})")
    return choice


# The threshold stage of jaxtrail reproduce (jaxtrail.pipeline.STAGES).
INPUTS = ("extract",)
#: The section its key draws on; :func:`config_key` hashes only eq. 7's three fields of it.
SECTIONS = ("analysis",)


def config_key(cfg) -> dict:
    """Only the analysis options eq. 7 uses: Theorem 1's extra rows rerun the analysis alone."""
    a = cfg.analysis
    return {"threshold_steps": a.threshold_steps, "eq7_smoothing": a.eq7_smoothing, "eq7_min_count": a.eq7_min_count}


def run(cfg, inputs: dict, out, ctx) -> None:
    """:func:`choose` on the extraction's fit split."""
    choose(inputs["extract"], out, cfg.analysis, log=ctx.log)


__all__ = ["choose"]
