"""Per-decision latency of the ground classifier, the fusion path and the gated pipeline.

What the papers measure (docs/METHOD.md, Theorem 2; SF-Cooper section 4.3 and
Fig. 12; DL-Cooper section IV.D and Fig. 7):

* ``l_g``: the ground classifier alone, one frame (batch 1).
* ``l_f``: the latency per decision of the system that always fuses ("without
  threshold" in Fig. 12), the mean of the ungated run. This is the papers' ``l_f``:
  Theorem 2 predicts ``l_g + mu l_f`` for the gated run.
* ``l_extra``: the fusion path a decision adds on top of the ground classifier when
  the gate sends it to fusion: the aerial classifier on the partner frame, the
  transfer of its output to the fusing side, and the fusion head. The ground output
  is reused, not recomputed, so a fused decision costs ``l_g + l_extra`` and a
  confident one ``l_g``; the gated run's mean is then expected at ``l_g + mu
  l_extra``, less than the papers' prediction by ``mu l_g``
  (:func:`jaxtrail.theory.theorem2_reuse_latency`).
* The gated run: one decision per frame pair (the papers' "one metre = one
  decision"); a decision is fused where the gate says (:func:`jaxtrail.gate.fuse_mask`:
  ``psi < threshold``, every decision at ``threshold >= 1``).

One statistic (docs/METHOD.md, Theorem 2): every term of Theorem 2 (``l_g``,
``l_extra``, ``l_f`` and the gated run's ``l_s``) is the **mean** over the same M
timed decisions (one per frame pair). Theorem 2 is a statement about expected
latency per decision, and only the mean is linear: the mean of a run that pays
``l_g`` always and the fusion path on a fraction ``mu`` of its decisions is ``mean
ground + mu mean fusion`` (up to which decisions are fused), while a median of such
a two-valued mixture is either the ground or the fused latency, never the formula.
The medians of ``n_repeats`` extra stage calls are kept as a diagnostic
(``stage_medians``: how far outliers on a shared machine pull the means); they are
no term of Theorem 2.

Timing is the latency stage's: :func:`jaxtrail.stages.latency.measure_latency` runs the two
classifiers and a head on real frames and returns a :class:`LatencyReport` (its docstring says
how each decision is timed). This module holds what needs no model: the link, the gate's
latency curves and the report's maths and files.

The link is not measured; its cost is modelled (:class:`WifiLink`):
``round_trip_s + 8 * payload_bytes / bandwidth_bps``, the request from the fusing
side plus the reply that carries the payload: 3 float32 values for decision fusion,
the feature vector (4,096 float32 for AlexNet) for feature fusion (SF-Cooper section
5.3: feature fusion is slower because 4,096 values cross the link instead of 3). So
the gap between feature and decision fusion comes mostly from this model.
The payload size is configurable.

Everything but the timing is pure: :func:`transfer_seconds`, :func:`gated_latency`
and :func:`latency_curve` are array functions (jittable, vmappable), and a
:class:`LatencyReport` can recompose its staged times at any other threshold (a
model assembled from the stage times, unlike the end-to-end series). Reports are
saved as JSON (:func:`save_report`); :func:`fig12_summary` / :func:`save_fig12`
join the decision and feature reports into the Fig. 12 file ``jaxtrail.report``
reads.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np

from jaxtrail import gate, io, theory
from jaxtrail.specs import LINK_DEFAULTS, check_link

__all__ = [
    "DEFAULT_LINK",
    "INPUT_KINDS",
    "STATISTIC",
    "TIMING",
    "LatencyReport",
    "WifiLink",
    "fig12_summary",
    "gated_latency",
    "latency_curve",
    "load_report",
    "save_fig12",
    "save_report",
    "transfer_seconds",
]

# Which classifier output crosses the link for each kind of fusion (docs/METHOD.md).
INPUT_KINDS = {"decision": "probs", "feature": "features"}
REPORT_FORMAT = "jaxtrail.latency/3"
#: The statistic of every Theorem 2 term (docs/METHOD.md, Theorem 2).
STATISTIC = "mean"
#: How the gated and ungated series are timed: each decision as a whole.
TIMING = "end_to_end"


def transfer_seconds(payload_bytes, bandwidth_bps, round_trip_s):
    """Modelled time to fetch a payload over the link: ``bytes / bandwidth + RTT``.

    Args:
      payload_bytes: ``Float[Array, "..."]`` bytes of the reply.
      bandwidth_bps: ``Float[Array, "..."]`` effective throughput, bits per second.
      round_trip_s: ``Float[Array, "..."]`` request + reply round trip, seconds.

    Returns:
      ``Float[Array, "..."]`` seconds (NumPy or JAX, as the inputs; elementwise).
    """
    return 8.0 * payload_bytes / bandwidth_bps + round_trip_s


@dataclasses.dataclass(frozen=True)
class WifiLink:
    """The ground <-> aerial (or cloud) link, as throughput plus round trip.

    The defaults are an assumption, not a paper number (the papers give none): an
    802.11n link at a few tens of metres (SF-Cooper's Bebops reach 250 m over
    Wi-Fi) delivers about 20 Mbit/s of effective application throughput, with
    about 5 ms for the request to reach the aerial robot and the reply to start.

    Attributes:
      bandwidth_bps: effective throughput, bits per second (> 0).
      round_trip_s: request + reply round-trip time, seconds (>= 0).
      value_bytes: bytes per transmitted value (4: float32; 2 models float16).
    """

    bandwidth_bps: float = LINK_DEFAULTS["bandwidth_bps"]
    round_trip_s: float = LINK_DEFAULTS["round_trip_s"]
    value_bytes: int = LINK_DEFAULTS["value_bytes"]

    def __post_init__(self):
        check_link(self.bandwidth_bps, self.round_trip_s, self.value_bytes, "WifiLink")

    def payload_bytes(self, n_values: int) -> int:
        """Bytes of a reply carrying ``n_values`` values."""
        return int(n_values) * int(self.value_bytes)

    def transfer_seconds(self, n_values: int) -> float:
        """Modelled seconds to fetch ``n_values`` values (see :func:`transfer_seconds`)."""
        return float(transfer_seconds(self.payload_bytes(n_values), float(self.bandwidth_bps),
                                      float(self.round_trip_s)))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


DEFAULT_LINK = WifiLink()


def gated_latency(ground_seconds, fusion_seconds, confidence, thresholds):
    """Per-decision latency of the gated pipeline at one or many thresholds (Theorem 2).

    A decision always pays the ground classifier; it also pays the fusion path
    where ``psi < threshold`` (:func:`jaxtrail.gate.fuse_mask`, strict).

    Args:
      ground_seconds: ``Float[Array, "M"]`` ground stage time of each decision.
      fusion_seconds: ``Float[Array, "M"]`` aerial + transfer + head time of each.
      confidence: ``Float[Array, "M"]`` ground confidence psi of each decision.
      thresholds: a scalar or ``Float[Array, "T"]``.

    Returns:
      ``(latency, fused)``: ``Float[Array, "M"]`` and ``Bool[Array, "M"]`` for a
      scalar threshold, ``[T, M]`` for a vector.
    """
    ground_seconds = jnp.asarray(ground_seconds, jnp.float32)
    fusion_seconds = jnp.asarray(fusion_seconds, jnp.float32)
    confidence = jnp.asarray(confidence, jnp.float32)
    if ground_seconds.ndim != 1 or fusion_seconds.shape != ground_seconds.shape \
            or confidence.shape != ground_seconds.shape:
        raise ValueError(
            f"ground_seconds, fusion_seconds and confidence must all be [M]; got {ground_seconds.shape}, "
            f"{fusion_seconds.shape} and {confidence.shape}"
        )
    fused = gate.fuse_mask(confidence, thresholds)
    if fused.ndim == 2:
        ground_seconds, fusion_seconds = ground_seconds[None, :], fusion_seconds[None, :]
    return ground_seconds + jnp.where(fused, fusion_seconds, 0.0), fused


def latency_curve(ground_seconds, fusion_seconds, confidence, thresholds):
    """Mean gated latency and fusion rate over a threshold grid, measured vs Theorem 2.

    Args:
      ground_seconds: ``Float[Array, "M"]`` per-decision ground stage times.
      fusion_seconds: ``Float[Array, "M"]`` per-decision fusion path times.
      confidence: ``Float[Array, "M"]`` per-decision psi.
      thresholds: ``Float[Array, "T"]``.

    Returns:
      dict of ``Float[Array, "T"]``: ``mean_latency`` (the mean at each threshold of
      the gated latency assembled from the stage times, :func:`gated_latency`: a
      model, not an end-to-end measurement), ``mu`` (fraction fused), ``theorem2``
      (the papers' ``l_g + mu l_f`` with ``l_f = l_g + l_extra`` the assembled
      always-fusing mean) and ``reuse`` (``l_g + mu l_extra``), ``l_g`` and
      ``l_extra`` being means over all M decisions (docs/METHOD.md, Theorem 2: one
      statistic). ``reuse`` differs from ``mean_latency`` only by how much the fused
      decisions' fusion times differ from the average one (an identity up to which
      decisions are fused); ``theorem2`` also counts ``l_g`` twice for each fused
      decision.
    """
    thresholds = jnp.atleast_1d(jnp.asarray(thresholds, jnp.float32))
    latency, fused = gated_latency(ground_seconds, fusion_seconds, confidence, thresholds)
    mu = jnp.mean(fused.astype(jnp.float32), axis=-1)
    l_g = jnp.broadcast_to(jnp.mean(jnp.asarray(ground_seconds, jnp.float32)), mu.shape)
    l_extra = jnp.broadcast_to(jnp.mean(jnp.asarray(fusion_seconds, jnp.float32)), mu.shape)
    return {
        "mean_latency": jnp.mean(latency, axis=-1),
        "mu": mu,
        "theorem2": theory.theorem2_latency(l_g, mu, l_g + l_extra),
        "reuse": theory.theorem2_reuse_latency(l_g, mu, l_extra),
    }


@dataclasses.dataclass(frozen=True)
class LatencyReport:
    """Latencies of one input kind (decision or feature fusion), in seconds.

    Per-decision sequences are tuples of length M (one entry per frame pair, the
    papers' one decision per metre), so reports compare with ``==`` and survive a
    JSON round trip exactly. Every Theorem 2 term (``l_g``, ``l_extra``, ``l_f``,
    ``gated_mean``) is the ``statistic`` (the mean) over these M decisions
    (docs/METHOD.md, Theorem 2).

    Attributes:
      input_kind: ``"decision"`` or ``"feature"``.
      threshold: the gate's threshold (fuse where ``psi < threshold``).
      link: the :class:`WifiLink` fields.
      payload_values: values the aerial robot sends per fused decision.
      payload_bytes: their size on the link.
      n_warmup: untimed calls of every timed path before timing (compilation excluded).
      n_repeats: extra staged calls behind ``stage_medians``.
      statistic: the statistic of every Theorem 2 term, :data:`STATISTIC` (``"mean"``).
      timing: how ``gated_latency`` and ``ungated_latency`` were timed, :data:`TIMING`
        (``"end_to_end"``: each decision as one timed call, not assembled from the stages).
      l_g: mean ground stage time of the run's staged decisions (Theorem 2's ``l_g``).
      aerial_s: mean aerial stage time.
      transfer_s: modelled transfer time of one payload.
      head_s: mean fusion head time.
      l_extra: ``aerial_s + transfer_s + head_s``, the mean fusion path alone.
      l_f: ``ungated_mean``, the papers' ``l_f`` (latency of always fusing).
      mu: fraction of the gated run's decisions the gate sent to fusion.
      gated_mean: mean of ``gated_latency``, the measured ``l_s``.
      ungated_mean: mean of ``ungated_latency``.
      theorem2_gated: ``l_g + mu l_f``, Theorem 2 as the papers state it
        (:func:`jaxtrail.theory.theorem2_latency`).
      reuse_gated: ``l_g + mu l_extra``, the reuse decomposition
        (:func:`jaxtrail.theory.theorem2_reuse_latency`).
      max_fusion_rate: Theorem 2's bound ``1 - l_g / l_f`` on ``mu`` for ``l_s < l_f``.
      stage_medians: a diagnostic, no Theorem 2 term: ``{"l_g", "aerial_s", "head_s",
        "l_extra"}``, medians over ``n_repeats`` extra staged calls (the statistic
        before format 3; a mean far above its median means outliers).
      confidence: per-decision ground confidence psi (gated run).
      fused: per-decision gate outcome in the gated run (``psi < threshold``).
      ground_decision: per-decision ground class id (first argmax).
      fused_decision: per-decision fused class id (computed for every decision).
      decision: the gated run's final class id.
      ground_seconds: per-decision staged ground stage time.
      aerial_seconds: per-decision staged aerial stage time.
      head_seconds: per-decision staged head stage time.
      gated_latency: per-decision latency with the gate, end to end (Fig. 12, "with threshold").
      ungated_latency: per-decision latency fusing always, end to end (Fig. 12, "without").
    """

    input_kind: str
    threshold: float
    link: dict
    payload_values: int
    payload_bytes: int
    n_warmup: int
    n_repeats: int
    statistic: str
    timing: str
    l_g: float
    aerial_s: float
    transfer_s: float
    head_s: float
    l_extra: float
    l_f: float
    mu: float
    gated_mean: float
    ungated_mean: float
    theorem2_gated: float
    reuse_gated: float
    max_fusion_rate: float
    stage_medians: dict
    confidence: tuple[float, ...]
    fused: tuple[bool, ...]
    ground_decision: tuple[int, ...]
    fused_decision: tuple[int, ...]
    decision: tuple[int, ...]
    ground_seconds: tuple[float, ...]
    aerial_seconds: tuple[float, ...]
    head_seconds: tuple[float, ...]
    gated_latency: tuple[float, ...]
    ungated_latency: tuple[float, ...]

    @property
    def fusion_seconds(self) -> np.ndarray:
        """``float64 [M]``: the fusion path of each decision (aerial + transfer + head)."""
        return np.asarray(self.aerial_seconds) + self.transfer_s + np.asarray(self.head_seconds)

    def curve(self, thresholds) -> dict:
        """:func:`latency_curve` of this run's staged times at other thresholds (assembled, a model)."""
        return latency_curve(np.asarray(self.ground_seconds), self.fusion_seconds,
                             np.asarray(self.confidence), thresholds)

    def to_dict(self) -> dict:
        out = {"format": REPORT_FORMAT}
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            out[field.name] = list(value) if isinstance(value, tuple) else value
        return out

    def to_json(self, indent: int | None = None) -> str:
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    @classmethod
    def from_dict(cls, values: dict, where: str = "latency report") -> "LatencyReport":
        """Rebuilds a report from :meth:`to_dict` output (checks every field)."""
        if not isinstance(values, dict):
            raise ValueError(f"{where}: expected a JSON object, got {type(values).__name__}")
        if values.get("format") != REPORT_FORMAT:
            raise ValueError(f"{where}: format {values.get('format')!r} is not {REPORT_FORMAT!r}")
        fields = {f.name: f for f in dataclasses.fields(cls)}
        given = set(values) - {"format"}
        if given != set(fields):
            missing, unknown = sorted(set(fields) - given), sorted(given - set(fields))
            raise ValueError(f"{where}: missing fields {missing}, unknown fields {unknown}")
        kwargs = {}
        for name, field in fields.items():
            value = values[name]
            if str(field.type).startswith("tuple"):
                if not isinstance(value, list):
                    raise ValueError(f"{where}: field {name!r} must be a list, got {type(value).__name__}")
                value = tuple(value)
            kwargs[name] = value
        lengths = {name: len(kwargs[name]) for name, f in fields.items() if str(f.type).startswith("tuple")}
        if len(set(lengths.values())) != 1:
            raise ValueError(f"{where}: per-decision sequences differ in length: {lengths}")
        return cls(**kwargs)

    @classmethod
    def from_json(cls, text: str, where: str = "latency report") -> "LatencyReport":
        try:
            values = json.loads(text)
        except json.JSONDecodeError as err:
            raise ValueError(f"{where}: not valid JSON ({err})") from err
        return cls.from_dict(values, where)


def save_report(report: LatencyReport, path: str | os.PathLike) -> None:
    """Writes ``report.to_json()`` atomically (temporary file, then ``os.replace``)."""
    io.write_json(path, report.to_dict())


def load_report(path: str | os.PathLike) -> LatencyReport:
    """Reads a report :func:`save_report` wrote."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"latency report {path} not found")
    with open(path) as handle:
        return LatencyReport.from_json(handle.read(), where=path)


def fig12_summary(reports: Sequence[LatencyReport]) -> dict:
    """The Fig. 12 / Theorem 2 JSON ``jaxtrail.report`` reads, from one report per input kind.

    Args:
      reports: :class:`LatencyReport` s with distinct ``input_kind`` (e.g. the
        decision and the feature run).

    Returns:
      ``{"ground_latency_s": l_g, "fusion_latency_s": {kind: l_f}, "extra_latency_s":
      {kind: l_extra}, "transfer_s": {kind: modelled link time}, "payload_bytes":
      {kind: bytes}, "link": the link model, "threshold": t, "statistic": the statistic
      of every Theorem 2 term ("mean"), "timing": how the runs were timed
      ("end_to_end"), "runs": [{"name", "input", "gated", "latency_s", "fusion_rate"},
      ...]}``: two runs per kind (with and without the gate). ``l_g`` is the mean of
      the reports' ``l_g`` (the same ground classifier, timed once per report); ``l_f``
      is each kind's always-fusing mean.

    Raises:
      ValueError: no reports, a repeated input kind, or differing thresholds,
        statistics or timings.
    """
    reports = list(reports)
    if not reports:
        raise ValueError("fig12_summary: needs at least one LatencyReport")
    kinds = [r.input_kind for r in reports]
    if len(set(kinds)) != len(kinds):
        raise ValueError(f"fig12_summary: one report per input kind, got kinds {kinds}")
    thresholds = {r.threshold for r in reports}
    if len(thresholds) != 1:
        raise ValueError(f"fig12_summary: the reports use different thresholds {sorted(thresholds)}")
    for name in ("statistic", "timing"):
        values = {getattr(r, name) for r in reports}
        if len(values) != 1:
            raise ValueError(f"fig12_summary: the reports use different {name}s {sorted(map(str, values))}")
    runs = []
    for r in reports:
        runs.append({"name": f"{r.input_kind}_gated", "input": r.input_kind, "gated": True,
                     "latency_s": list(r.gated_latency), "fusion_rate": r.mu})
        runs.append({"name": f"{r.input_kind}_always", "input": r.input_kind, "gated": False,
                     "latency_s": list(r.ungated_latency), "fusion_rate": 1.0})
    return {
        "format": REPORT_FORMAT + "/fig12",
        "ground_latency_s": float(np.mean([r.l_g for r in reports])),
        "fusion_latency_s": {r.input_kind: r.l_f for r in reports},
        "extra_latency_s": {r.input_kind: r.l_extra for r in reports},
        "transfer_s": {r.input_kind: r.transfer_s for r in reports},
        "payload_bytes": {r.input_kind: r.payload_bytes for r in reports},
        "link": reports[0].link,
        "threshold": reports[0].threshold,
        "statistic": reports[0].statistic,
        "timing": reports[0].timing,
        "runs": runs,
    }


def save_fig12(reports: Sequence[LatencyReport], path: str | os.PathLike) -> None:
    """Writes :func:`fig12_summary` of ``reports`` to ``path`` atomically."""
    io.write_json(path, fig12_summary(reports))
