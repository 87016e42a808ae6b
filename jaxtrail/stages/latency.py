"""The latency stage: l_g, the fusion path, always fusing, and a gated run of Fig. 12.

Run by ``jaxtrail reproduce``. Reads the two trained classifiers, the features split
the heads train on (``FEATURES_DIR/fusion.npz``, else ``train.npz``, for the heads' shapes),
the run's one threshold (the threshold stage's ``threshold.json``), the papers' best head per
input kind (:data:`LATENCY_HEADS`) as the fuse stage fitted its first seed
(``PRED_DIR/heads.npz``) and the first frames of the test split, and times them with
:func:`measure_latency` (below). Writes ``latency_<kind>.json``
(one :class:`jaxtrail.latency.LatencyReport` each), ``latency.json`` (Fig. 12, what the
report reads) and ``summary.json`` (what the analysis reads: docs/CONTRACTS.md). Every
Theorem 2 term in them is a mean over the same timed decisions, and the gated and ungated
runs are timed end to end (docs/METHOD.md, Theorem 2).

The timing harness, :func:`measure_latency`, is this stage's; the maths of a
:class:`jaxtrail.latency.LatencyReport` (Theorem 2's terms, the curves, the files) are the
kernel :mod:`jaxtrail.latency`'s.

Timing. Each stage is a jitted function of fixed shapes (a ``[1, H, W, 3]`` frame;
one trace per model, cached across calls), warmed up ``n_warmup`` times so
compilation is excluded, and synchronised with the host:

* ground stage: frame -> probabilities and features, plus the read-back of ``psi``
  and the ground class to the host, because the gate decides there and a confident
  decision steers with that class;
* aerial stage: frame -> the payload, copied to the host (it leaves the aerial
  robot);
* head stage: ``head_predict(head_params, (ground_payload, aerial_payload))`` ->
  the fused class, read back.

Every decision ``i`` of the run is timed three ways, in an order that rotates with
``i`` (so no way is always first), all on frame pair ``i``:

* staged: the three stages back to back, the clock read between them: the
  decision's ``ground_seconds``, ``aerial_seconds`` and ``head_seconds``, whose means
  give ``l_g`` and ``l_extra``;
* ungated, end to end: ground, aerial and head as one timed call (Fig. 12 "without
  threshold"): ``ungated_latency``, mean ``l_f``;
* gated, end to end: the ground stage, the real gate on the host, and, where it
  fuses, the real aerial and head stages, timed as a whole (Fig. 12 "with
  threshold"): ``gated_latency``, mean ``l_s``; its outcomes are ``fused`` and
  ``decision``.

So the two Fig. 12 series are not assembled from the stage times: ``l_s = l_g + mu
l_extra`` is a measured agreement, not an identity. The modelled link time (below)
is added to each fused decision of every series, since it is not measured. The
staged, ungated and gated calls of decision ``i`` and the ``n_repeats`` stage-median
repeats alternate call by call, so a change of load on the shared machine moves
them alike. The timed loops are Python loops on purpose: a decision's latency is
the wall time of separate device calls, which a ``lax.scan`` would fuse into one
program.
"""

from __future__ import annotations

import functools
import logging
import math
import time
from pathlib import Path
from typing import Callable

import jax
import numpy as np

from jaxtrail import gate, io, models, theory
from jaxtrail.configs import FusionConfig, LatencyConfig
from jaxtrail.fusion._common import first_argmax
from jaxtrail.latency import DEFAULT_LINK, INPUT_KINDS, STATISTIC, TIMING, LatencyReport, WifiLink

_log = logging.getLogger(__name__)

#: The papers' best head per input kind (SF-Cooper Table 3).
LATENCY_HEADS = {"decision": "svm", "feature": "dnn"}


def run_latency(out_dir, *, features_dir, predictions_dir, threshold_dir, data_dir, ground_run, aerial_run,
                latency_cfg: LatencyConfig = LatencyConfig(), fusion_cfg: FusionConfig = FusionConfig(),
                log: Callable[[str], None] = _log.info) -> dict:
    """Times every input kind and writes the stage's files into ``out_dir``; returns the summary.

    Args:
      out_dir: the stage folder.
      features_dir: FEATURES_DIR of the extraction.
      predictions_dir: PRED_DIR of the fuse stage (its ``heads.npz``).
      threshold_dir: the threshold stage's folder (its ``threshold.json``).
      data_dir: the dataset (its test split gives the frames).
      ground_run, aerial_run: the classifiers' run folders.
      latency_cfg: the gate threshold (None: the run's eq. 7 threshold from
        ``threshold.json``), the decisions in the timed run (one per frame pair, the
        papers' one per metre), the extra staged calls behind the diagnostic stage
        medians and the link model.
      fusion_cfg: the heads' options (:data:`LATENCY_HEADS` are timed; the run must have
        fitted them).
      log: progress messages.

    Raises:
      ValueError: the fuse stage fitted no head of :data:`LATENCY_HEADS`, naming it.

    Returns:
      The ``summary.json`` dict.
    """
    import jax

    from jaxtrail import contracts, data, latency

    out_dir = Path(out_dir)
    ground_model, ground_params = contracts.load_classifier(str(ground_run))
    aerial_model, aerial_params = contracts.load_classifier(str(aerial_run))
    split, fit_split = contracts.read_fit_split(features_dir)
    fitted = [c["name"] for c in contracts.read_manifest(predictions_dir)["combos"]]
    missing = [f"{head}_{kind}" for kind, head in LATENCY_HEADS.items() if f"{head}_{kind}" not in fitted]
    if missing:
        raise ValueError(f"latency: the fuse stage at {predictions_dir} fitted no {missing} (it fitted {fitted}); "
                         f"the latency stage times the papers' best heads, {LATENCY_HEADS}: keep them in "
                         "fusion.heads and fusion.inputs")
    stored, heads_path = contracts.read_heads(predictions_dir)
    threshold, decisions = latency_cfg.threshold, latency_cfg.decisions
    if threshold is None:
        threshold = float(contracts.read_threshold(threshold_dir)["threshold"])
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
        params = jax.device_put(contracts.stored_head(stored, heads_path, f"{head_name}_{kind}", head,
                                                      section.hparams(), fit_split, jax.random.key(0)))
        jax.block_until_ready(params)
        report = measure_latency(ground_model, ground_params, aerial_model, aerial_params,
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
    io.write_json(out_dir / contracts.LATENCY_SUMMARY_FILE, summary)  # read by contracts.read_latency_summary
    latency.save_fig12(reports, out_dir / "latency.json")  # what the report reads (Fig. 12)
    return summary


def _cached(builder):
    """``lru_cache`` for hashable keys; builds afresh for unhashable (duck-typed) ones."""
    cached = functools.lru_cache(maxsize=32)(builder)

    @functools.wraps(builder)
    def get(*keys):
        try:
            return cached(*keys)
        except TypeError:  # unhashable model or head: no cache, still one trace per call
            return builder(*keys)

    return get


@_cached
def _extractor(model) -> Callable:
    """Jitted ``(params, frame [1,H,W,3]) -> (probs [1,3], features [1,D], psi [], class [])``."""

    def extract(params, frame):
        _, aux = model.apply(params, models.prepare_images(frame, model.image_size), train=False)
        probs = aux["probs"]
        # psi (the gate's confidence) and the ground class (first argmax, as jaxtrail.gate).
        return probs, aux["features"], gate.confidence(probs)[0], first_argmax(probs)[0]

    return jax.jit(extract)


@_cached
def _fuser(head_predict) -> Callable:
    """Jitted ``(head_params, ground [1,d], aerial [1,d]) -> (scores [1,3], class [])``."""

    def fuse(head_params, ground_payload, aerial_payload):
        scores = head_predict(head_params, (ground_payload, aerial_payload))
        return scores, first_argmax(scores)[0]

    return jax.jit(fuse)


def _check_frames(images, name: str) -> np.ndarray:
    images = np.asarray(images)
    if images.ndim != 4 or images.shape[-1] != 3 or images.shape[0] == 0:
        raise ValueError(f"{name}: expected frames [M >= 1, H, W, 3], got shape {images.shape}")
    if not (images.dtype == np.uint8 or np.issubdtype(images.dtype, np.floating)):
        raise ValueError(f"{name}: expected uint8 or float frames, got dtype {images.dtype}")
    return images


def _check_count(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or int(value) != value or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def measure_latency(
    ground_model,
    ground_params,
    aerial_model,
    aerial_params,
    head_predict: Callable,
    head_params,
    ground_images,
    aerial_images,
    *,
    input_kind: str,
    threshold: float,
    link: WifiLink = DEFAULT_LINK,
    payload_values: int | None = None,
    n_warmup: int = 5,
    n_repeats: int = 50,
    clock: Callable[[], float] = time.perf_counter,
) -> LatencyReport:
    """Times ``l_g``, ``l_extra``, ``l_f`` and a gated run of one decision per frame pair.

    Each frame pair ``i`` is one decision, timed three ways (module docstring):
    staged (the clock read between ground, aerial and head), ungated end to end, and
    gated end to end (the real gate on the host, the real fusion path where it fuses).
    Every Theorem 2 term is the mean over these M decisions (docs/METHOD.md, Theorem 2).

    Args:
      ground_model: the ground classifier (:func:`jaxtrail.models.create`; anything
        with ``image_size`` and ``apply(params, images, train=False)``).
      ground_params: its parameters.
      aerial_model: the aerial classifier.
      aerial_params: its parameters.
      head_predict: a fusion head's ``predict(params, inputs) -> scores [n, 3]``
        (``jaxtrail.fusion.svm.predict``, ``softmax.predict``, ``dnn.predict``).
      head_params: the fitted head.
      ground_images: ``UInt8[Array, "M H W 3"]`` (or float in [0, 1]) ground frames,
        resized to the model's size inside the timed call.
      aerial_images: ``[M, H', W', 3]`` aerial partner frames.
      input_kind: ``"decision"`` (probabilities cross the link) or ``"feature"``.
      threshold: gate threshold, fuse where ``psi < threshold``; >= 0.
      link: the transfer model.
      payload_values: values per reply; default the aerial output's width (3 for a
        decision, the feature size, 4,096 for AlexNet, for a feature).
      n_warmup: untimed rounds of every timed path first (>= 1: compilation excluded).
      n_repeats: extra staged calls behind the diagnostic ``stage_medians`` (>= 1).
      clock: seconds as a float (``time.perf_counter``; tests inject a fake). Per
        decision it is read 4 times for the staged call (before ground, after ground,
        after aerial, after head) and twice (start, end) for each end-to-end call.

    Returns:
      A :class:`LatencyReport`.

    Raises:
      ValueError: unknown ``input_kind``, bad threshold, counts or frames, or a
        head that does not return ``[1, 3]`` scores.
    """
    if input_kind not in INPUT_KINDS:
        raise ValueError(f"input_kind {input_kind!r} is not one of {sorted(INPUT_KINDS)}")
    try:
        threshold_value = float(threshold)
    except (TypeError, ValueError):
        threshold_value = math.nan
    if isinstance(threshold, bool) or not math.isfinite(threshold_value) or threshold_value < 0:
        raise ValueError(f"threshold must be a finite number >= 0, got {threshold!r}")
    threshold = threshold_value
    if not isinstance(link, WifiLink):
        raise ValueError(f"link must be a WifiLink, got {type(link).__name__}")
    n_warmup = _check_count("n_warmup", n_warmup, 1)
    n_repeats = _check_count("n_repeats", n_repeats, 1)
    ground_images = _check_frames(ground_images, "ground_images")
    aerial_images = _check_frames(aerial_images, "aerial_images")
    n_decisions = ground_images.shape[0]
    if aerial_images.shape[0] != n_decisions:
        raise ValueError(
            f"ground_images and aerial_images must pair up: {n_decisions} ground frames, "
            f"{aerial_images.shape[0]} aerial frames"
        )
    payload_index = 0 if input_kind == "decision" else 1
    extract_ground, extract_aerial = _extractor(ground_model), _extractor(aerial_model)
    fuse = _fuser(head_predict)
    gate_threshold = np.float32(threshold)  # jaxtrail.gate.fuse_mask compares in psi's dtype, float32

    def ground(i):
        out = jax.block_until_ready(extract_ground(ground_params, ground_images[i : i + 1]))
        psi, ground_class = jax.device_get((out[2], out[3]))  # the gate and the steering decide on the host
        return out[payload_index], float(psi), int(ground_class)

    def aerial(i):
        out = extract_aerial(aerial_params, aerial_images[i : i + 1])
        return np.asarray(out[payload_index])  # leaves the aerial robot

    def head(ground_payload, aerial_payload):
        scores, fused_class = jax.block_until_ready(fuse(head_params, ground_payload, aerial_payload))
        return scores, int(fused_class)

    def gate_fuses(psi: float) -> bool:
        # jaxtrail.gate.fuse_mask for one decision, on the host where the gate runs.
        return bool(np.float32(psi) < gate_threshold or gate_threshold >= 1)

    def staged(i):
        """The three stages of decision i, each timed: (ground_s, aerial_s, head_s, outputs)."""
        t0 = clock()
        ground_payload, psi, ground_class = ground(i)
        t1 = clock()
        aerial_payload = aerial(i)
        t2 = clock()
        scores, fused_class = head(ground_payload, aerial_payload)
        t3 = clock()
        return t1 - t0, t2 - t1, t3 - t2, (psi, ground_class, fused_class, scores, aerial_payload)

    def ungated(i):
        """Decision i always fused, timed as a whole (the compute; the link is added, modelled)."""
        start = clock()
        ground_payload, _, _ = ground(i)
        head(ground_payload, aerial(i))
        return clock() - start + transfer_s

    def gated(i):
        """Decision i through the real gate, timed as a whole: (seconds, fused, decision, psi)."""
        start = clock()
        ground_payload, psi, decision = ground(i)
        fuses = gate_fuses(psi)
        if fuses:
            _, decision = head(ground_payload, aerial(i))
        elapsed = clock() - start
        return elapsed + (transfer_s if fuses else 0.0), fuses, decision, psi

    first = staged(0)  # the first call compiles
    scores, aerial_payload = first[3][3], first[3][4]
    if tuple(scores.shape) != (1, 3):
        raise ValueError(f"head_predict must return scores [1, 3] for one decision, got {tuple(scores.shape)}")
    n_values = int(aerial_payload.shape[-1]) if payload_values is None else _check_count("payload_values",
                                                                                       payload_values, 1)
    transfer_s = link.transfer_seconds(n_values)
    for i in range(n_warmup):
        staged(i % n_decisions)
        ungated(i % n_decisions)
        gated(i % n_decisions)
    # The median repeats and the run (one decision per frame pair, SF-Cooper Fig. 12's one
    # per metre) alternate call by call, and each decision's three timings rotate their
    # order, so a change of load on the shared machine moves all alike.
    repeats, stages, gated_run, ungated_run = [], [None] * n_decisions, [None] * n_decisions, [0.0] * n_decisions
    for step in range(max(n_repeats, n_decisions)):
        if step < n_repeats:
            repeats.append(staged(step % n_decisions)[:3])
        if step < n_decisions:
            for way in (("staged", "ungated", "gated") * 2)[step % 3 : step % 3 + 3]:
                if way == "staged":
                    stages[step] = staged(step)
                elif way == "ungated":
                    ungated_run[step] = ungated(step)
                else:
                    gated_run[step] = gated(step)
    median_g, median_aerial, median_head = (float(v) for v in np.median(np.asarray(repeats, np.float64), axis=0))
    ground_seconds = np.asarray([r[0] for r in stages], np.float64)
    aerial_seconds = np.asarray([r[1] for r in stages], np.float64)
    head_seconds = np.asarray([r[2] for r in stages], np.float64)
    ground_decision = [r[3][1] for r in stages]
    fused_decision = [r[3][2] for r in stages]
    gated_seconds = np.asarray([r[0] for r in gated_run], np.float64)
    fused = np.asarray([r[1] for r in gated_run], bool)
    decision = [r[2] for r in gated_run]
    confidence = np.asarray([r[3] for r in gated_run], np.float32)
    ungated_seconds = np.asarray(ungated_run, np.float64)
    if not np.array_equal(fused, np.asarray(gate.fuse_mask(confidence, gate_threshold))):
        raise RuntimeError("measure_latency: the host gate disagrees with jaxtrail.gate.fuse_mask")
    # One statistic, the mean over the same M decisions, for every Theorem 2 term (docs/METHOD.md).
    l_g = float(np.mean(ground_seconds))
    aerial_s, head_s = float(np.mean(aerial_seconds)), float(np.mean(head_seconds))
    l_extra = aerial_s + transfer_s + head_s
    mu = float(np.mean(fused))
    l_f = float(np.mean(ungated_seconds))  # the papers' l_f: the always-fusing system, measured
    return LatencyReport(
        input_kind=input_kind,
        threshold=float(threshold),
        link=link.to_dict(),
        payload_values=n_values,
        payload_bytes=link.payload_bytes(n_values),
        n_warmup=n_warmup,
        n_repeats=n_repeats,
        statistic=STATISTIC,
        timing=TIMING,
        l_g=l_g,
        aerial_s=aerial_s,
        transfer_s=transfer_s,
        head_s=head_s,
        l_extra=l_extra,
        l_f=l_f,
        mu=mu,
        gated_mean=float(np.mean(gated_seconds)),
        ungated_mean=l_f,
        theorem2_gated=float(theory.theorem2_latency(np.float64(l_g), np.float64(mu), np.float64(l_f))),
        reuse_gated=float(theory.theorem2_reuse_latency(np.float64(l_g), np.float64(mu), np.float64(l_extra))),
        max_fusion_rate=float(theory.theorem2_max_fusion_rate(np.float64(l_g), np.float64(l_f))),
        stage_medians={"l_g": median_g, "aerial_s": median_aerial, "head_s": median_head,
                       "l_extra": median_aerial + transfer_s + median_head},
        confidence=tuple(float(c) for c in confidence),
        fused=tuple(bool(f) for f in fused),
        ground_decision=tuple(ground_decision),
        fused_decision=tuple(fused_decision),
        decision=tuple(int(d) for d in decision),
        ground_seconds=tuple(float(s) for s in ground_seconds),
        aerial_seconds=tuple(float(s) for s in aerial_seconds),
        head_seconds=tuple(float(s) for s in head_seconds),
        gated_latency=tuple(float(s) for s in gated_seconds),
        ungated_latency=tuple(float(s) for s in ungated_seconds),
    )


# The latency stage of jaxtrail reproduce (jaxtrail.pipeline.STAGES). The heads' options reach
# its key through the fuse stage's.
INPUTS = ("data", "train_ground", "train_aerial", "extract", "threshold", "fuse")
SECTIONS = ("latency",)


def config_key(cfg) -> dict:
    """The latency section and the heads it times."""
    from jaxtrail import configs

    return {"latency": configs.section_key(cfg.latency), "heads": LATENCY_HEADS}


def run(cfg, inputs: dict, out, ctx) -> None:
    """Times l_g, l_extra, l_f and a gated run (Fig. 12): :func:`run_latency`."""
    run_latency(out, features_dir=inputs["extract"], predictions_dir=inputs["fuse"],
                threshold_dir=inputs["threshold"], data_dir=inputs["data"], ground_run=inputs["train_ground"],
                aerial_run=inputs["train_aerial"], latency_cfg=cfg.latency, fusion_cfg=cfg.fusion, log=ctx.log)


__all__ = ["LATENCY_HEADS", "measure_latency", "run_latency"]
