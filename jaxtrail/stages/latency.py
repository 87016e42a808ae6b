"""The latency stage: l_g, the fusion path, always fusing, and a gated run of Fig. 12.

Run by ``jaxtrail reproduce``. Reads the two trained classifiers, the features split
the heads train on (``FEATURES_DIR/fusion.npz``, else ``train.npz``), the run's one
threshold (``PRED_DIR/threshold.json``) and the first frames of the test split; fits the
papers' best head per input kind (:data:`LATENCY_HEADS`) on that split (one seed) and
times it with :func:`jaxtrail.latency.measure_latency`. Writes ``latency_<kind>.json``
(one :class:`jaxtrail.latency.LatencyReport` each), ``latency.json`` (Fig. 12, what the
report reads) and ``summary.json`` (what the analysis reads: docs/CONTRACTS.md). Every
Theorem 2 term in them is a mean over the same timed decisions, and the gated and ungated
runs are timed end to end (docs/METHOD.md, Theorem 2).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Callable

import numpy as np

from jaxtrail import io
from jaxtrail.configs import FusionConfig, LatencyConfig

_log = logging.getLogger(__name__)

#: The papers' best head per input kind (SF-Cooper Table 3).
LATENCY_HEADS = {"decision": "svm", "feature": "dnn"}


def run_latency(out_dir, *, features_dir, predictions_dir, data_dir, ground_run, aerial_run,
                latency_cfg: LatencyConfig = LatencyConfig(), fusion_cfg: FusionConfig = FusionConfig(),
                seed: int = 0, log: Callable[[str], None] = _log.info) -> dict:
    """Times every input kind and writes the stage's files into ``out_dir``; returns the summary.

    Args:
      out_dir: the stage folder.
      features_dir: FEATURES_DIR of the extraction.
      predictions_dir: PRED_DIR of the fuse stage (its ``threshold.json``).
      data_dir: the dataset (its test split gives the frames).
      ground_run, aerial_run: the classifiers' run folders.
      latency_cfg: the gate threshold (None: the run's eq. 7 threshold from
        ``threshold.json``), the decisions in the timed run (one per frame pair, the
        papers' one per metre), the extra staged calls behind the diagnostic stage
        medians and the link model.
      fusion_cfg: the heads' options (:data:`LATENCY_HEADS` are timed).
      seed: the heads' seed.
      log: progress messages.

    Returns:
      The ``summary.json`` dict.
    """
    import jax

    from jaxtrail import data, fusion, latency, train
    from jaxtrail.stages.fuse import load_split

    out_dir, features_dir = Path(out_dir), Path(features_dir)
    ground_model, ground_params = train.load_params(str(ground_run))
    aerial_model, aerial_params = train.load_params(str(aerial_run))
    split = "fusion" if (features_dir / "fusion.npz").is_file() else "train"
    fit_split = load_split(str(features_dir), split)
    threshold, decisions = latency_cfg.threshold, latency_cfg.decisions
    if threshold is None:
        threshold = float(json.loads((Path(predictions_dir) / "threshold.json").read_text())["threshold"])
    test = data.load(str(data_dir), "test")
    n = min(int(decisions), len(test))
    frames = [test[i] for i in range(n)]
    ground_frames = np.stack([f["ground"] for f in frames])
    aerial_frames = np.stack([f["aerial"] for f in frames])
    summary = {"threshold": threshold, "threshold_split": split, "decisions": n, "kinds": {}}
    reports = []
    for kind, head_name in LATENCY_HEADS.items():
        section = fusion_cfg.section(head_name)
        head = section.head()
        inputs = fusion.select_inputs(fit_split, kind)
        params = jax.jit(head.fit)(jax.random.key(seed), inputs, fit_split["label"], section.hparams())
        jax.block_until_ready(params)  # the fit, dispatched asynchronously, must not run into the timed calls
        report = latency.measure_latency(ground_model, ground_params, aerial_model, aerial_params,
                                         head.predict, params, ground_frames, aerial_frames,
                                         input_kind=kind, threshold=threshold, link=latency_cfg.link(),
                                         n_repeats=latency_cfg.repeats)
        latency.save_report(report, out_dir / f"latency_{kind}.json")
        reports.append(report)
        # l_g, l_extra, l_f and gated_mean: one statistic (report.statistic, the mean) over the
        # same decisions; stage_medians is a diagnostic, no Theorem 2 term (docs/METHOD.md).
        summary["kinds"][kind] = {"head": head_name, "statistic": report.statistic, "timing": report.timing,
                                  "l_g": report.l_g, "l_extra": report.l_extra,
                                  "l_f": report.l_f, "mu": report.mu, "gated_mean": report.gated_mean,
                                  "theorem2_gated": report.theorem2_gated, "reuse_gated": report.reuse_gated,
                                  "transfer_s": report.transfer_s, "link": report.link,
                                  "stage_medians": report.stage_medians}
        log(f"[latency] {kind} fusion ({head_name}; {report.statistic}s, runs timed {report.timing}): "
            f"l_g {report.l_g * 1e3:.2f} ms, "
            f"l_extra {report.l_extra * 1e3:.2f} ms, always fusing (l_f) {report.l_f * 1e3:.2f} ms, "
            f"mu {report.mu:.2f}, gated mean {report.gated_mean * 1e3:.2f} ms vs Theorem 2 "
            f"{report.theorem2_gated * 1e3:.2f} ms, reuse {report.reuse_gated * 1e3:.2f} ms")
    io.write_json(out_dir / "summary.json", summary)
    latency.save_fig12(reports, out_dir / "latency.json")  # what the report reads (Fig. 12)
    return summary


__all__ = ["LATENCY_HEADS", "run_latency"]
