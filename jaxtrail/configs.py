"""Nested, frozen run configs: what ``jaxtrail reproduce`` runs, every field settable.

A run is one :class:`RunConfig` made of sections, one per part of the method::

    RunConfig(out, seed, progress,
              data=DataConfig(...),              where the pairs come from
              world=world.WorldConfig(...),      the synthetic world's knobs
              classifier=ClassifierConfig(...),  the per-robot CNNs and their solver
              fusion=FusionConfig(...),          heads, inputs, seeds, each head's options
              analysis=AnalysisConfig(...),      threshold grid, eq. 7's smoothing
              latency=LatencyConfig(...),        the timed gated run and the link model
              drive=DriveConfig(...))            the closed loop: courses, policies, robots

``RunConfig()`` is the quick profile (:func:`quick`); the other profiles are documented
changes to it (:func:`paper_profile`, :func:`paper_smoke`; :data:`PROFILES` by name). The
command line sets any field by its dotted path (``jaxtrail reproduce --config quick --fusion.svm.C 100 --classifier.train.epochs 3``);
the resolved config is written as ``config.json`` into the run folder, and
``jaxtrail reproduce --config RUN/config.json`` restarts from it (:func:`load`).
Each stage's cache key hashes only its own sections (:mod:`jaxtrail.pipeline`).

The command line is made by tyro from these dataclasses (each field's docstring is its
help text): typed, nested, frozen dataclasses stay the one source of truth, and tyro
needs no global flag registry (ml_collections' config flags live in absl's).
"""

from __future__ import annotations

import dataclasses
import json
import os
import types
import typing
from dataclasses import dataclass, field
from typing import Literal

from jaxtrail import io, paper, specs, world  # world: its package loads jaxtrail.world.config only here
from jaxtrail.checks import INT32_MAX, Range, check_range

#: The largest root seed (seeds are checked in [0, 2^32 - 1], the uint32 range every
#: platform's ``jax.random.key`` holds without wrapping or overflow).
MAX_SEED = 2**32 - 1

HeadName = Literal["svm", "softmax", "dnn"]
InputKind = Literal["decision", "feature"]


@dataclass(frozen=True)
class DataConfig:
    """Where the pairs come from: the synthetic world (default), real pairs, or a built dataset."""

    preset: str = "quick"
    """Synthetic world preset: its splits' sizes (its world is the world section)."""
    seed: int = 0
    """Synthetic world seed."""
    data_dir: str | None = None
    """An existing dataset (any source: jaxtrail data build); no data stage."""
    manual_dir: str | None = None
    """Real pairs in the paired folder layout (docs/DATA.md), built here."""
    image_size: tuple[int, int] | None = None
    """(H, W) stored for real images; None: the classifier's."""

    def __post_init__(self):
        check_range(self.seed, Range(0, MAX_SEED, integer=True), "data.seed")
        if self.data_dir and self.manual_dir:
            raise ValueError("data: give data_dir or manual_dir, not both")
        if self.preset not in world.PRESETS:
            raise ValueError(f"data.preset: unknown world preset {self.preset!r}; choose one of "
                             f"{sorted(world.PRESETS)}")
        if self.image_size is not None:
            size = tuple(int(v) for v in self.image_size)
            if len(size) != 2 or min(size) < 1:
                raise ValueError(f"data.image_size: expected two positive ints (H, W), got {self.image_size!r}")
            object.__setattr__(self, "image_size", size)


@dataclass(frozen=True)
class ClassifierConfig:
    """The per-robot CNNs (docs/METHOD.md, per-robot classifiers): network, epochs, augmentation, solver."""

    train: specs.TrainConfig = specs.TrainConfig()
    """Network, epochs, batch and augmentation (the static choices of the compiled training program)."""
    learning_rate: float = 0.02
    """SGD step size in the first epoch (the papers' 0.005 in the paper profile; the tiny CNN has no pretrained scale)."""
    lr_decay: float = paper.SOLVER["lr_decay"]
    """Learning rate factor per epoch."""
    momentum: float = paper.SOLVER["momentum"]
    """SGD momentum."""
    weight_decay: float = paper.SOLVER["weight_decay"]
    """L2 weight decay on the weights (not the biases)."""
    seeds: int = 1
    """Classifiers trained per robot (seeds seed, seed + 1, ...): the first feeds every stage, the others only measure the spread of the robots' accuracies over classifier seeds."""

    def __post_init__(self):
        for name, allowed in (("learning_rate", Range(0.0, low_open=True)), ("lr_decay", Range(0.0, 1.0, low_open=True)),
                              ("momentum", Range(0.0, 1.0, high_open=True)), ("weight_decay", Range(0.0))):
            check_range(getattr(self, name), allowed, f"classifier.{name}")
        if isinstance(self.seeds, bool) or int(self.seeds) != self.seeds or int(self.seeds) < 1:
            raise ValueError(f"classifier.seeds: expected an int >= 1, got {self.seeds!r}")

    def hparams(self):
        """The solver's values as :class:`jaxtrail.train.HParams` arrays."""
        from jaxtrail import train

        return train.default_hparams(learning_rate=self.learning_rate, lr_decay=self.lr_decay,
                                     momentum=self.momentum, weight_decay=self.weight_decay)


@dataclass(frozen=True)
class SVMConfig:
    """The RBF SVM head (docs/METHOD.md, the fusion heads)."""

    C: float = specs.SVM_DEFAULTS["C"]
    """Box constraint."""
    gamma: float = specs.SVM_DEFAULTS["gamma"]
    """RBF width."""
    tol: float = specs.SVM_DEFAULTS["tol"]
    """Stop when the largest KKT violation is below this."""
    max_iter: int = specs.SVM_DEFAULTS["max_iter"]
    """SMO steps allowed per binary problem and round."""
    refreshes: int = specs.SVM_DEFAULTS["refreshes"]
    """Exact-gradient restarts after the first SMO run."""
    kernel: Literal["auto", "precomputed", "columns"] = specs.SVM_STATIC_DEFAULTS["kernel"]
    """Kernel matrix held or computed per step."""
    shrinking: bool = specs.SVM_STATIC_DEFAULTS["shrinking"]
    """Libsvm-style shrinking of bound variables."""

    def __post_init__(self):
        specs.check_hparams("svm", {n: getattr(self, n) for n in specs.SVM_DEFAULTS}, "fusion.svm")

    def head(self):
        """The SVM :class:`jaxtrail.fusion.head.Head`, its static options bound."""
        from jaxtrail.fusion import svm

        return svm.head(kernel=self.kernel, shrinking=self.shrinking)

    def hparams(self):
        """The :class:`jaxtrail.fusion.svm.SVMHParams` of these values."""
        from jaxtrail.fusion import svm

        return svm.SVMHParams(C=self.C, gamma=self.gamma, tol=self.tol, max_iter=self.max_iter,
                              refreshes=self.refreshes)


@dataclass(frozen=True)
class SoftmaxConfig:
    """The SOFTMAX head: multinomial logistic regression fitted by Newton (decision inputs) or L-BFGS."""

    l2: float = specs.SOFTMAX_DEFAULTS["l2"]
    """Weight penalty lambda of lambda/2 |W|^2."""
    max_steps: int = specs.SOFTMAX_DEFAULTS["max_steps"]
    """Solver iterations allowed (Newton or L-BFGS)."""
    tol: float = specs.SOFTMAX_DEFAULTS["tol"]
    """Stop when the gradient norm is below this."""
    init_scale: float = specs.SOFTMAX_DEFAULTS["init_scale"]
    """Std of the random initial weights."""

    def __post_init__(self):
        specs.check_hparams("softmax", {n: getattr(self, n) for n in specs.SOFTMAX_DEFAULTS}, "fusion.softmax")

    def head(self):
        """The SOFTMAX :class:`jaxtrail.fusion.head.Head`."""
        from jaxtrail.fusion import softmax

        return softmax.head()

    def hparams(self):
        """The :class:`jaxtrail.fusion.softmax.SoftmaxHParams` of these values."""
        from jaxtrail.fusion import softmax

        return softmax.SoftmaxHParams(l2=self.l2, max_steps=self.max_steps, tol=self.tol,
                                      init_scale=self.init_scale)


@dataclass(frozen=True)
class DNNSection:
    """The four-layer DNN head: its hyperparameters and its static shape and loop choices."""

    learning_rate: float = specs.DNN_DEFAULTS["learning_rate"]
    """SGD step size."""
    l2: float = specs.DNN_DEFAULTS["l2"]
    """Lambda of the weight penalty."""
    tol: float = specs.DNN_DEFAULTS["tol"]
    """Early stop when the training error changes less than this."""
    transform_units: int = specs.DNN_STATIC_DEFAULTS["transform_units"]
    """Units of each view's transformation layer."""
    fusion_units: int = specs.DNN_STATIC_DEFAULTS["fusion_units"]
    """Units of the fusion layer."""
    max_epochs: int = specs.DNN_STATIC_DEFAULTS["max_epochs"]
    """Epochs allowed."""
    window: int = specs.DNN_STATIC_DEFAULTS["window"]
    """Epochs over which the change of the error is measured."""
    batch_size: int = specs.DNN_STATIC_DEFAULTS["batch_size"]
    """SGD mini-batch size (clipped to n)."""
    standardize: bool = specs.DNN_STATIC_DEFAULTS["standardize"]
    """Standardise inputs with the training statistics."""

    def __post_init__(self):
        specs.check_hparams("dnn", {n: getattr(self, n) for n in specs.DNN_DEFAULTS}, "fusion.dnn")
        for name in ("transform_units", "fusion_units", "max_epochs", "window", "batch_size"):
            check_range(getattr(self, name), Range(1, INT32_MAX, integer=True), f"fusion.dnn.{name}")

    def config(self):
        """The static :class:`jaxtrail.fusion.dnn.DNNConfig` of these values."""
        from jaxtrail.fusion import dnn

        return dnn.DNNConfig(**{f.name: getattr(self, f.name) for f in dataclasses.fields(dnn.DNNConfig)})

    def head(self):
        """The DNN :class:`jaxtrail.fusion.head.Head`, its static shape bound."""
        from jaxtrail.fusion import dnn

        return dnn.head(self.config())

    def hparams(self):
        """The :class:`jaxtrail.fusion.dnn.DNNHParams` of these values."""
        from jaxtrail.fusion import dnn

        return dnn.DNNHParams(learning_rate=self.learning_rate, l2=self.l2, tol=self.tol)


@dataclass(frozen=True)
class FusionConfig:
    """The fusion heads: which are fitted, on which inputs, with how many seeds, and each head's options."""

    heads: tuple[HeadName, ...] = ("svm", "softmax", "dnn")
    """Fusion heads to fit."""
    inputs: tuple[InputKind, ...] = ("decision", "feature")
    """Decision: 3+3 probabilities; feature: both vectors."""
    seeds: int = 5
    """Seeds per (head, input); the SVM, whose fit ignores the seed, is fitted once."""
    out_of_fold_folds: int = 5
    """Location folds of the out-of-fold predictions (Theorem 1's prediction)."""
    svm: SVMConfig = SVMConfig()
    """The SVM head's options."""
    softmax: SoftmaxConfig = SoftmaxConfig()
    """The SOFTMAX head's options."""
    dnn: DNNSection = DNNSection()
    """The DNN head's options."""

    def __post_init__(self):
        for name in ("heads", "inputs"):
            values = tuple(getattr(self, name))
            if not values:
                raise ValueError(f"fusion.{name}: needs at least one value")
            if len(set(values)) != len(values):
                raise ValueError(f"fusion.{name}: repeated value in {list(values)}")
            object.__setattr__(self, name, values)
        bad = [h for h in self.heads if h not in typing.get_args(HeadName)]
        if bad:
            raise ValueError(f"fusion.heads: unknown head(s) {bad}; choose from {list(typing.get_args(HeadName))}")
        bad = [k for k in self.inputs if k not in typing.get_args(InputKind)]
        if bad:
            raise ValueError(f"fusion.inputs: unknown input(s) {bad}; choose from {list(typing.get_args(InputKind))}")
        if int(self.seeds) < 1:
            raise ValueError(f"fusion.seeds: must be >= 1, got {self.seeds}")
        if int(self.out_of_fold_folds) < 2:
            raise ValueError(f"fusion.out_of_fold_folds: must be >= 2, got {self.out_of_fold_folds}")

    def section(self, name: str):
        """The options of head ``name`` (``svm``, ``softmax`` or ``dnn``)."""
        return {"svm": self.svm, "softmax": self.softmax, "dnn": self.dnn}[name]

    def make_heads(self) -> dict:
        """``{name: Head}`` for every head name, static options bound."""
        return {name: self.section(name).head() for name in typing.get_args(HeadName)}

    def hparams(self) -> dict:
        """``{name: hparams}`` for every head name."""
        return {name: self.section(name).hparams() for name in typing.get_args(HeadName)}


@dataclass(frozen=True)
class AnalysisConfig:
    """The accuracy/threshold surface, the run's one threshold choice (eq. 7) and Theorem 1's extra rows."""

    threshold_steps: int = 101
    """Thresholds 0..1 in this many even steps (101: a step of 0.01)."""
    eq7_smoothing: float = 0.5
    """Pseudo-count added to eq. 7's counts (docs/METHOD.md, threshold choice)."""
    eq7_min_count: int = 5
    """Eq. 7 candidates: correct/wrong sent/kept each >= this (0 or 1: interior only)."""
    theorem1_thresholds: tuple[float, ...] = (0.75, 0.85)
    """Theorem 1 rows beside eq. 7's and 1 (nearest grid value)."""

    def __post_init__(self):
        if int(self.threshold_steps) != self.threshold_steps or self.threshold_steps < 2:
            raise ValueError(f"analysis.threshold_steps: must be an integer >= 2, got {self.threshold_steps!r}")
        if not self.eq7_smoothing >= 0:
            raise ValueError(f"analysis.eq7_smoothing: must be >= 0, got {self.eq7_smoothing!r}")
        if isinstance(self.eq7_min_count, bool) or int(self.eq7_min_count) != self.eq7_min_count \
                or self.eq7_min_count < 0:
            raise ValueError(f"analysis.eq7_min_count: must be an integer >= 0, got {self.eq7_min_count!r}")
        values = (self.theorem1_thresholds,) if isinstance(self.theorem1_thresholds, (int, float)) \
            else tuple(self.theorem1_thresholds)
        bad = [t for t in values if not 0.0 <= t <= 1.0]
        if bad:
            raise ValueError(f"analysis.theorem1_thresholds: thresholds must be in [0, 1], got {bad}")
        object.__setattr__(self, "theorem1_thresholds", tuple(float(t) for t in values))

    def thresholds(self):
        """The threshold grid (:func:`jaxtrail.analysis.threshold_grid`)."""
        from jaxtrail import analysis

        return analysis.threshold_grid(self.threshold_steps)


@dataclass(frozen=True)
class LatencyConfig:
    """The timed gated run (Fig. 12, Theorem 2) and the modelled ground-aerial link."""

    threshold: float | None = None
    """Gate threshold; None: the run's eq. 7 threshold."""
    decisions: int = 300
    """Decisions in the timed run (one per metre)."""
    repeats: int = 50
    """Extra timed calls of each stage behind the diagnostic stage medians (Theorem 2 uses means)."""
    bandwidth_bps: float = specs.LINK_DEFAULTS["bandwidth_bps"]
    """Link throughput, bits per second (an assumption; docs/METHOD.md)."""
    round_trip_s: float = specs.LINK_DEFAULTS["round_trip_s"]
    """Link round trip, seconds."""
    value_bytes: int = specs.LINK_DEFAULTS["value_bytes"]
    """Bytes per transmitted value."""

    def __post_init__(self):
        for name in ("decisions", "repeats"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"latency.{name}: must be >= 1, got {getattr(self, name)}")
        if self.threshold is not None and not 0.0 <= self.threshold <= 1.0:
            raise ValueError(f"latency.threshold: must be in [0, 1], got {self.threshold}")
        # The link's checks (jaxtrail.specs, JAX-free: a config needs no kernel).
        specs.check_link(self.bandwidth_bps, self.round_trip_s, self.value_bytes, "latency")

    def link(self):
        """The :class:`jaxtrail.latency.WifiLink` of these settings."""
        from jaxtrail import latency

        return latency.WifiLink(bandwidth_bps=self.bandwidth_bps, round_trip_s=self.round_trip_s,
                                value_bytes=self.value_bytes)


@dataclass(frozen=True)
class DriveConfig:
    """The closed loop (docs/METHOD.md, closed loop): courses, episodes, policies and robots."""

    enabled: bool = True
    """Run the drive stage in jaxtrail reproduce."""
    courses: tuple[str, ...] = ("straight100", "zigzag300", "zigzag500")
    """Named courses to drive."""
    episodes: int = 16
    """Episodes per course and policy (mean +- std over them; paired over policies)."""
    policies: tuple[str, ...] = ("ground", "aerial", "always", "gated")
    """Policy rows: grid = the trade-off curve."""
    combos: tuple[str, ...] = ("svm_decision",)
    """Head_input combos driven gated and always-fused (empty: all the run fitted)."""
    latency: str = "measured"
    """Latencies of the policies: measured (the latency stage) or papers (0.18 s, 1.92 s)."""
    threshold_grid: tuple[float, ...] = (0.7, 0.9)
    """Extra gate thresholds driven for grid_combos."""
    grid_combos: tuple[str, ...] = ("svm_decision",)
    """Combos driven over the threshold grid."""
    grid_latency: str = "papers"
    """Latencies of the threshold grid's rows: measured or papers."""
    width_m: float = 2.0
    """Trail width of the courses, metres."""
    yaw_gain: float = specs.CONTROLLER_DEFAULTS["yaw_gain"]
    """Controller: rad/s of turn per unit of P(MR) - P(ML)."""
    speed_gain: float = specs.CONTROLLER_DEFAULTS["speed_gain"]
    """Controller: m/s per unit of P(GS)."""
    min_speed: float = specs.CONTROLLER_DEFAULTS["min_speed"]
    """Controller: speed floor of a command that is not a turn, m/s."""
    turn_slowdown: float = specs.CONTROLLER_DEFAULTS["turn_slowdown"]
    """Controller: the floor falls by this x |P(MR) - P(ML)| (0: a fixed floor; 1: clear turns on the spot)."""
    max_cycle_s: float = specs.CONTROLLER_DEFAULTS["max_cycle_s"]
    """A decision drives a metre or this many seconds under its own command, whichever first."""
    margin_m: float = specs.RULES_DEFAULTS["margin_m"]
    """A departure: beyond half the width plus this margin, metres."""
    max_heading_error_deg: float = specs.RULES_DEFAULTS["max_heading_error_deg"]
    """A departure: heading error beyond this, degrees, held for heading_hold_s."""
    heading_hold_s: float = specs.RULES_DEFAULTS["heading_hold_s"]
    """A departure: seconds the heading error stays beyond that angle (0: at once)."""
    disturbance_rate: float = 2.0
    """Disturbances per 100 m of course (0: none), seeded from each episode's key."""
    disturbance_deg: tuple[float, float] = (specs.DISTURBANCE_DEFAULTS["low_deg"], specs.DISTURBANCE_DEFAULTS["high_deg"])
    """A disturbance turns the ground robot this far from the trail."""
    disturbance_min_gap_m: float = specs.DISTURBANCE_DEFAULTS["min_gap_m"]
    """No two disturbances closer than this, metres of course."""
    recovery_heading_deg: float = specs.RULES_DEFAULTS["recovery_heading_deg"]
    """Recovered: heading error back within this, degrees."""
    recovery_lateral_m: float = specs.RULES_DEFAULTS["recovery_lateral_m"]
    """Recovered: lateral offset back within this, metres."""
    drone_back_m: float = specs.STATION_DEFAULTS["back_m"]
    """The aerial robot's station behind its partner, metres."""
    drone_height_m: float = specs.STATION_DEFAULTS["height_m"]
    """Its height above the ground, metres."""
    drone_time_constant_s: float = specs.STATION_DEFAULTS["time_constant_s"]
    """Its station keeping's first-order time constant, seconds."""
    same_command: bool = specs.STATION_DEFAULTS["same_command"]
    """The drone flies the ground robot's commands instead of keeping station."""
    video: bool = True
    """Write a GIF of one gated episode."""

    def __post_init__(self):
        COURSES, LATENCY_PROFILES = specs.COURSES, specs.LATENCY_PROFILES  # noqa: N806
        for name in ("courses", "policies", "combos", "threshold_grid", "grid_combos", "disturbance_deg"):
            value = getattr(self, name)
            if isinstance(value, str):
                value = (value,)
            object.__setattr__(self, name, tuple(value))
        bad = [c for c in self.courses if c not in COURSES]
        if bad or not self.courses:
            raise ValueError(f"drive.courses: unknown or no course(s) {bad}; choose from {list(COURSES)}")
        known = ("ground", "aerial", "always", "gated", "grid")
        bad = [p for p in self.policies if p not in known]
        if bad or not self.policies:
            raise ValueError(f"drive.policies: unknown or no policy(ies) {bad}; choose from {list(known)}")
        if isinstance(self.episodes, bool) or int(self.episodes) != self.episodes or self.episodes < 1:
            raise ValueError(f"drive.episodes: must be an integer >= 1, got {self.episodes!r}")
        for name in ("latency", "grid_latency"):
            if getattr(self, name) not in LATENCY_PROFILES:
                raise ValueError(f"drive.{name}: {getattr(self, name)!r} is not one of {list(LATENCY_PROFILES)}")
        bad = [t for t in self.threshold_grid if not 0.0 <= t <= 1.0]
        if bad:
            raise ValueError(f"drive.threshold_grid: thresholds must be in [0, 1], got {bad}")
        if not 0.0 <= self.turn_slowdown <= 1.0:
            raise ValueError(f"drive.turn_slowdown: must be in [0, 1], got {self.turn_slowdown!r}")
        for name in ("width_m", "yaw_gain", "speed_gain", "min_speed", "drone_height_m", "max_cycle_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"drive.{name}: must be > 0, got {getattr(self, name)!r}")
        for name in ("margin_m", "drone_back_m", "drone_time_constant_s", "heading_hold_s", "disturbance_rate",
                     "disturbance_min_gap_m"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"drive.{name}: must be >= 0, got {getattr(self, name)!r}")
        for name in ("max_heading_error_deg", "recovery_heading_deg", "recovery_lateral_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"drive.{name}: must be > 0, got {getattr(self, name)!r}")
        low_high = self.disturbance_deg
        if len(low_high) != 2 or not 0 < low_high[0] <= low_high[1] <= 180:
            raise ValueError(f"drive.disturbance_deg: expected two angles 0 < low <= high <= 180, got {list(low_high)}")
        if self.disturbance_rate > 0 and not 100.0 / self.disturbance_rate > self.disturbance_min_gap_m:
            raise ValueError(f"drive.disturbance_rate: {self.disturbance_rate!r} per 100 m leaves a mean gap of "
                             f"{100.0 / self.disturbance_rate:g} m, not more than drive.disturbance_min_gap_m "
                             f"{self.disturbance_min_gap_m!r}")

    def disturbances(self):
        """The :class:`jaxtrail.drive.disturbances.Disturbances` of these settings."""
        from jaxtrail.drive.disturbances import Disturbances

        return Disturbances(float(self.disturbance_rate), float(self.disturbance_deg[0]),
                            float(self.disturbance_deg[1]), float(self.disturbance_min_gap_m))

    def rules(self):
        """The :class:`jaxtrail.drive.env.Rules` of these settings."""
        from jaxtrail.drive.env import Rules

        return Rules(margin_m=self.margin_m, max_heading_error_deg=self.max_heading_error_deg,
                     heading_hold_s=self.heading_hold_s, recovery_heading_deg=self.recovery_heading_deg,
                     recovery_lateral_m=self.recovery_lateral_m)


@dataclass(frozen=True)
class RunConfig:
    """What ``jaxtrail reproduce`` runs: every stage's settings, in sections.

    The defaults are the quick profile (:func:`quick`); the other profiles are documented
    changes to them (:func:`paper_profile`, :func:`paper_smoke`).
    """

    out: str = "runs/quick"
    """Run folder: stage folders, REPORT.md, results.json, figures/, config.json."""
    seed: int = 0
    """Root seed of the classifiers and the fusion heads."""
    progress: bool = True
    """Progress bars."""
    data: DataConfig = DataConfig()
    """Where the pairs come from."""
    world: world.WorldConfig = field(default_factory=lambda: world.PRESETS["quick"].world)
    """The synthetic world's knobs (those of data.preset's world by default)."""
    classifier: ClassifierConfig = ClassifierConfig()
    """The per-robot CNNs and their solver."""
    fusion: FusionConfig = FusionConfig()
    """The fusion heads, their inputs, seeds and options."""
    analysis: AnalysisConfig = AnalysisConfig()
    """The threshold grid and eq. 7's choice."""
    latency: LatencyConfig = LatencyConfig()
    """The timed gated run and the link model."""
    drive: DriveConfig = DriveConfig()
    """The closed loop: courses, policies, robots."""

    def __post_init__(self):
        check_range(self.seed, Range(0, MAX_SEED, integer=True), "seed")

    def to_dict(self) -> dict:
        """JSON-ready nested dict (tuples become lists); :func:`from_dict` inverts it."""
        return json.loads(json.dumps(dataclasses.asdict(self)))


def quick() -> RunConfig:
    """The quick profile: ``RunConfig()``, every default. CPU minutes: the quick world (48 x 48),
    the tiny CNN for 5 epochs (learning rate 0.02: the tiny CNN has no pretrained scale), every
    head and input with 5 seeds; the closed loop on all three courses with 16 paired episodes
    per course and policy (enough for the paired comparisons' intervals), for four rows only:
    ground alone, aerial alone, and one head, ``svm_decision``, always fused and gated. The
    other heads' rows and the threshold grid (``drive.combos``, ``"grid"`` in
    ``drive.policies``) are off here, to keep the drive stage within about 3 minutes on 2
    cores; ``jaxtrail drive --run RUN --combos ... --policies ...`` drives them on a finished
    run."""
    return RunConfig()


def paper_profile() -> RunConfig:
    """The papers' sizes and recipe, as changes to :func:`quick`: the paper preset and world
    (224 x 224); AlexNet at 224 x 224 for the papers' 90 epochs at their learning rate 0.005
    (batch 64: the papers give none; 16 steps per jitted call, so the progress bar moves
    within an epoch); a GPU. The closed loop drives every row the run fits: all fitted
    combos (``drive.combos`` empty), the threshold grid (``"grid"`` in ``drive.policies``),
    with 2 episodes per course and policy (AlexNet at every metre is what costs here)."""
    return replace(RunConfig(), {
        "out": "runs/paper", "data.preset": "paper", "world": world.PRESETS["paper"].world,
        "classifier.train.model": specs.ModelConfig("alexnet", image_size=(224, 224)),
        "classifier.train.epochs": paper.SOLVER["epochs"], "classifier.train.chunk_steps": 16,
        "classifier.learning_rate": paper.SOLVER["learning_rate"],
        "drive.policies": ("ground", "aerial", "always", "gated", "grid"), "drive.combos": (),
        "drive.episodes": 2})


def paper_smoke() -> RunConfig:
    """The paper profile end to end in CPU minutes, a smoke check of its configuration: its
    world (224 x 224), AlexNet (batch, solver), FC7 features (feature fusion on the 8,192
    joined values) for every head and input, the latency stage's 16 KB feature payload.
    Changes to :func:`paper_profile`: only sizes and counts shrink: the paper-smoke preset
    (64 pairs a split), one epoch, 2 seeds, 100 DNN epochs at most, 8 timed decisions and 5
    timed repeats. The closed loop is off (224 x 224 views and AlexNet at every metre are GPU
    work; ``--drive.enabled`` turns it on)."""
    return replace(paper_profile(), {
        "out": "runs/paper-smoke", "data.preset": "paper-smoke", "world": world.PRESETS["paper-smoke"].world,
        "classifier.train.epochs": 1, "fusion.seeds": 2, "fusion.dnn.max_epochs": 100,
        "latency.decisions": 8, "latency.repeats": 5, "drive.enabled": False})


#: Profile name -> function returning its config.
PROFILES = {"quick": quick, "paper": paper_profile, "paper-smoke": paper_smoke}


def profile(name: str) -> RunConfig:
    """The config of a profile by name."""
    if name not in PROFILES:
        raise ValueError(f"--config: unknown profile {name!r}; choose one of {sorted(PROFILES)} or a config.json")
    return PROFILES[name]()


def _build(cls, values, where: str):
    """``cls`` from a nested dict, naming the path of an unknown or bad field."""
    if not isinstance(values, dict):
        raise ValueError(f"{where}: expected an object, got {type(values).__name__}")
    hints = typing.get_type_hints(cls)
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"{where or 'config'}: unknown field(s) {unknown}; known: {sorted(known)}")
    missing = [name for name in (f.name for f in dataclasses.fields(cls)) if name not in values]
    if missing:  # a config file is a whole resolved config (as reproduce writes it), never a partial one
        paths = [f"{where}.{name}" if where else name for name in missing]
        raise ValueError(f"{where or 'config'}: missing field(s) {paths}: a config file holds every field, as "
                         "`jaxtrail reproduce` writes config.json; to change a few fields of a profile, give them "
                         "as flags (`--config quick --fusion.svm.C 100`)")
    kwargs = {}
    for name, value in values.items():
        kwargs[name] = _value(hints[name], value, f"{where}.{name}" if where else name)
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{where or 'config'}: {err}") from None


def _value(hint, value, where: str):
    if dataclasses.is_dataclass(hint):
        return _build(hint, value, where)
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None:
            return None
        options = [a for a in typing.get_args(hint) if a is not type(None)]
        return _value(options[0], value, where) if len(options) == 1 else value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{where}: expected a list, got {value!r}")
        return tuple(value)
    if hint is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if hint in (int, float, str, bool) and not isinstance(value, hint):
        raise ValueError(f"{where}: expected {hint.__name__}, got {value!r}")
    return value


def from_dict(values: dict) -> RunConfig:
    """The :class:`RunConfig` of a nested dict (as :meth:`RunConfig.to_dict` writes): every
    section and field present, none unknown, each of its type (ValueError naming the key path)."""
    return _build(RunConfig, values, "")


def load(path: str | os.PathLike) -> RunConfig:
    """Reads a ``config.json`` (a run's resolved config), naming the file on any error."""
    try:
        values = io.read_json(path)
    except FileNotFoundError:
        raise FileNotFoundError(f"--config: {path} does not exist") from None
    except ValueError as err:
        raise ValueError(f"--config {path}: {err}") from None
    try:
        return from_dict(values)
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None


def save(cfg: RunConfig, path: str | os.PathLike) -> None:
    """Writes ``cfg`` as JSON, atomically."""
    io.write_json(path, cfg.to_dict())


def replace(cfg, changes: dict | None = None, *, _prefix: str = "", **fields):
    """``cfg`` with fields changed by dotted path: ``replace(quick(), {"fusion.svm.C": 100.0})``.

    Top-level fields may also be given as keywords (``replace(cfg, out="runs/x")``).

    Raises:
      ValueError: a path that names no field, naming it.
    """
    changes = {**dict(changes or {}), **fields}
    nested: dict[str, dict] = {}
    direct = {}
    for path, value in changes.items():
        head, _, rest = path.partition(".")
        known = {f.name for f in dataclasses.fields(cfg)}
        if head not in known:
            raise ValueError(f"{_prefix}{path}: {type(cfg).__name__} has no field {head!r}; known: {sorted(known)}")
        if rest:
            nested.setdefault(head, {})[rest] = value
        else:
            direct[head] = value
    for head, sub in nested.items():
        direct[head] = replace(direct.get(head, getattr(cfg, head)), sub, _prefix=f"{_prefix}{head}.")
    try:
        return dataclasses.replace(cfg, **direct)
    except TypeError as err:
        raise ValueError(f"{_prefix or 'config'}: {err}") from None


def section_key(*sections) -> list:
    """JSON-ready dicts of config sections, for stage cache keys."""
    return [json.loads(json.dumps(dataclasses.asdict(s))) for s in sections]


__all__ = [
    "AnalysisConfig",
    "ClassifierConfig",
    "DNNSection",
    "DataConfig",
    "FusionConfig",
    "DriveConfig",
    "LatencyConfig",
    "PROFILES",
    "RunConfig",
    "SVMConfig",
    "SoftmaxConfig",
    "from_dict",
    "load",
    "paper_profile",
    "paper_smoke",
    "profile",
    "quick",
    "replace",
    "save",
    "section_key",
]
