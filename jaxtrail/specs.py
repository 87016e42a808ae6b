"""The kernels' static choices as plain frozen dataclasses, importable without JAX.

:class:`ModelConfig` (which classifier), :class:`AugmentConfig` (which augmentations) and
:class:`TrainConfig` (epochs, batch, both of those) shape the compiled programs of
:mod:`jaxtrail.models`, :mod:`jaxtrail.augment` and :mod:`jaxtrail.train`, which re-export
them; the run config (:mod:`jaxtrail.configs`) nests them as sections. They live here, with
the names the drive stage's config checks (:data:`COURSES`, :data:`LATENCY_PROFILES`), the
dataset sources (:data:`DataSource`) and the fusion heads' defaults (:data:`SVM_DEFAULTS`,
...; the heads and the config's head sections both read them), so that reading or parsing a
config imports no kernel (no JAX, Flax or Optax).

Each field's docstring is its help text on the command line.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

from jaxtrail import labels, paper
from jaxtrail.checks import INT32_MAX, Range, as_image_size, check_range

#: The classifiers :mod:`jaxtrail.models` builds.
MODEL_NAMES = ("alexnet", "small", "tiny")
#: The small CNN family: name -> (conv widths, hidden width); each conv block halves the image.
SMALL_FAMILY = {"small": ((32, 64, 128, 256), 256), "tiny": ((16, 32, 64), 128)}
#: AlexNet's smallest input side (its strided convolutions and pools leave nothing below it).
ALEXNET_MIN_SIDE = 67
#: The named courses of the closed loop (:mod:`jaxtrail.drive.courses`), in key order.
COURSES = ("straight100", "zigzag300", "zigzag500")
#: Where the closed loop's policy latencies come from (:mod:`jaxtrail.drive.policies`).
LATENCY_PROFILES = ("measured", "papers")
#: The sources :func:`jaxtrail.data.build` builds a dataset from (docs/DATA.md).
DataSource = Literal["synthetic", "folder", "idsia"]

# The fusion heads' defaults, one home for each number: :mod:`jaxtrail.fusion.svm`,
# :mod:`~jaxtrail.fusion.softmax` and :mod:`~jaxtrail.fusion.dnn` (their ``DEFAULTS``, their
# static options) and the config's head sections (:mod:`jaxtrail.configs`) read them here.
#: The SVM's hyperparameters: the papers' C = 5e3 and gamma = 0.005 (docs/METHOD.md, the
#: fusion heads), libsvm's tol, the SMO step cap and the exact-gradient restarts.
SVM_DEFAULTS = {"C": paper.SVM_HPARAMS["C"], "gamma": paper.SVM_HPARAMS["gamma"], "tol": 1e-3,
                "max_iter": 1_000_000, "refreshes": 3}
#: The SVM's static options: the kernel matrix held or computed per step, libsvm-style shrinking.
SVM_STATIC_DEFAULTS = {"kernel": "auto", "shrinking": True}
#: SOFTMAX's hyperparameters (ours; the papers give none).
SOFTMAX_DEFAULTS = {"l2": 1e-4, "max_steps": 500, "tol": 1e-5, "init_scale": 0.01}
#: The DNN's hyperparameters (SF-Cooper's: docs/METHOD.md, the fusion heads).
DNN_DEFAULTS = {"learning_rate": paper.DNN_HPARAMS["learning_rate"], "l2": paper.DNN_HPARAMS["lambda"],
                "tol": paper.DNN_HPARAMS["tol"]}
#: The values each head's hyperparameters may take (a config section, a sweep's grid):
#: positive box constraint, width, step sizes and solver tolerances, non-negative penalties
#: and initial scale, the DNN's early-stop tolerance >= 0 (0: every epoch up to its cap),
#: iteration caps that an int32 holds.
HPARAM_RANGES = {
    "svm": {"C": Range(0.0, low_open=True), "gamma": Range(0.0, low_open=True), "tol": Range(0.0, low_open=True),
            "max_iter": Range(1, INT32_MAX, integer=True), "refreshes": Range(0, 1000, integer=True)},
    "softmax": {"l2": Range(0.0), "max_steps": Range(1, INT32_MAX, integer=True), "tol": Range(0.0, low_open=True),
                "init_scale": Range(0.0)},
    "dnn": {"learning_rate": Range(0.0, low_open=True), "l2": Range(0.0), "tol": Range(0.0)},
}


def check_hparams(head: str, values: dict, where: str) -> None:
    """Each of ``values`` (``{name: number}``) in :data:`HPARAM_RANGES` of ``head``, else a
    ValueError naming ``where.<name>``, the value and the range."""
    for name, value in values.items():
        check_range(value, HPARAM_RANGES[head][name], f"{where}.{name}")


#: The closed loop's defaults, read by both its kernels' NamedTuples (``jaxtrail.drive``:
#: ``Controller``, ``Rules``, ``Station``, ``Disturbances``) and the config's drive section, so
#: the two cannot drift apart (docs/METHOD.md, control and platform).
CONTROLLER_DEFAULTS = {"yaw_gain": 0.2, "speed_gain": 1.0, "min_speed": 0.4, "turn_slowdown": 0.75,
                       "max_cycle_s": 2.5}
RULES_DEFAULTS = {"margin_m": 0.5, "max_heading_error_deg": 60.0, "lookahead_m": 5.0, "heading_hold_s": 5.0,
                  "recovery_heading_deg": 15.0, "recovery_lateral_m": 1.0}
STATION_DEFAULTS = {"back_m": 0.25, "height_m": 4.0, "time_constant_s": 0.5, "same_command": False}
#: A disturbance's turn (degrees) and the least gap between two (metres of course); the
#: kernel's default rate is 0 (none), the drive section's 2 per 100 m.
DISTURBANCE_DEFAULTS = {"low_deg": 60.0, "high_deg": 90.0, "min_gap_m": 20.0}

#: The modelled ground-aerial link (:class:`jaxtrail.latency.WifiLink`, the config's latency
#: section): an assumption, not a paper number (docs/METHOD.md): about 20 Mbit/s of effective
#: throughput, 5 ms round trip, float32 values.
LINK_DEFAULTS = {"bandwidth_bps": 20e6, "round_trip_s": 5e-3, "value_bytes": 4}


def check_link(bandwidth_bps, round_trip_s, value_bytes, where: str) -> None:
    """Raises ValueError naming ``<where>.<field>`` unless the link's throughput is a finite
    number > 0, its round trip a finite number >= 0 and its value size a positive integer."""
    if not (math.isfinite(bandwidth_bps) and bandwidth_bps > 0):
        raise ValueError(f"{where}.bandwidth_bps: must be a finite number > 0, got {bandwidth_bps!r}")
    if not (math.isfinite(round_trip_s) and round_trip_s >= 0):
        raise ValueError(f"{where}.round_trip_s: must be a finite number >= 0, got {round_trip_s!r}")
    if int(value_bytes) != value_bytes or value_bytes < 1:
        raise ValueError(f"{where}.value_bytes: must be a positive integer, got {value_bytes!r}")


#: The DNN's static shape and loop choices (:class:`jaxtrail.fusion.dnn.DNNConfig`).
DNN_STATIC_DEFAULTS = {"transform_units": 256, "fusion_units": 256, "max_epochs": 300, "window": 10,
                       "batch_size": 128, "standardize": True}


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """Everything needed to rebuild a model (recorded in each training run)."""

    name: str = "tiny"
    """The classifier: alexnet, small or tiny."""
    num_classes: int = labels.NUM_CLASSES
    """Outputs of the last layer (3: ML, GS, MR)."""
    image_size: tuple[int, int] = (48, 48)
    """(H, W) of the input images (images are resized to it)."""
    dtype: str = "float32"
    """Compute dtype: float32 or bfloat16 (parameters stay float32)."""
    lrn: bool = True
    """AlexNet only: local response normalisation (Caffe: on)."""

    def __post_init__(self):
        if self.name not in MODEL_NAMES:
            raise ValueError(f"model name {self.name!r} is not one of {MODEL_NAMES}")
        if self.num_classes < 2:
            raise ValueError(f"num_classes must be >= 2, got {self.num_classes}")
        size = as_image_size(self.image_size)
        object.__setattr__(self, "image_size", size)
        if self.dtype not in ("float32", "bfloat16"):
            raise ValueError(f"dtype must be 'float32' or 'bfloat16', got {self.dtype!r}")
        minimum = ALEXNET_MIN_SIDE if self.name == "alexnet" else 2 ** (len(SMALL_FAMILY[self.name][0]))
        if min(size) < minimum:
            raise ValueError(f"image_size {size} is too small for {self.name!r} (minimum side {minimum})")

    def to_dict(self) -> dict:
        return {**dataclasses.asdict(self), "image_size": list(self.image_size)}

    @classmethod
    def from_dict(cls, values: dict) -> "ModelConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"model config has unknown fields {sorted(unknown)}")
        values = dict(values)
        if "image_size" in values:
            values["image_size"] = tuple(values["image_size"])
        return cls(**values)


@dataclasses.dataclass(frozen=True)
class AugmentConfig:
    """Which augmentations to apply and how strong (defaults: docs/METHOD.md, data)."""

    mirror_prob: float = 0.5
    """Probability of the label-swapping left/right mirror."""
    affine: bool = True
    """Apply the random affine distortion."""
    max_translate: float = 0.1
    """Largest affine shift, a fraction of the image width/height."""
    max_rotate_deg: float = 15.0
    """Largest affine rotation in degrees (either direction)."""
    max_scale: float = 0.1
    """Largest relative affine zoom in or out (0.1: scale in [0.9, 1.1])."""
    noise_variance: float = 0.01
    """Variance of the additive Gaussian noise (0 disables it)."""

    def __post_init__(self):
        if not 0.0 <= self.mirror_prob <= 1.0:
            raise ValueError(f"AugmentConfig.mirror_prob must be in [0, 1], got {self.mirror_prob}")
        for field in ("max_translate", "max_rotate_deg", "noise_variance"):
            value = getattr(self, field)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"AugmentConfig.{field} must be finite and >= 0, got {value}")
        if not 0.0 <= self.max_scale < 1.0:
            raise ValueError(f"AugmentConfig.max_scale must be in [0, 1), got {self.max_scale}")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Static training choices (they shape the compiled program)."""

    model: ModelConfig = ModelConfig()
    """The classifier to train."""
    epochs: int = 5
    """Passes over the training set."""
    batch_size: int = 64
    """Examples per SGD step."""
    augment: AugmentConfig = AugmentConfig()
    """Augmentation settings (docs/METHOD.md, data)."""
    chunk_steps: int = 0
    """Steps per jitted call of the resumable trainer (0: a whole epoch); only moves the progress bar."""

    def __post_init__(self):
        for field in ("epochs", "batch_size"):
            if int(getattr(self, field)) < 1:
                raise ValueError(f"TrainConfig.{field} must be >= 1, got {getattr(self, field)}")
        if self.chunk_steps < 0:
            raise ValueError(f"TrainConfig.chunk_steps must be >= 0, got {self.chunk_steps}")

    def to_dict(self) -> dict:
        return {
            "model": self.model.to_dict(),
            "epochs": self.epochs,
            "batch_size": self.batch_size,
            "augment": dataclasses.asdict(self.augment),
            "chunk_steps": self.chunk_steps,
        }

    @classmethod
    def from_dict(cls, values: dict) -> "TrainConfig":
        values = dict(values)
        return cls(
            model=ModelConfig.from_dict(values.pop("model")),
            augment=AugmentConfig(**values.pop("augment")),
            **values,
        )


__all__ = ["ALEXNET_MIN_SIDE", "AugmentConfig", "COURSES", "DNN_DEFAULTS", "DNN_STATIC_DEFAULTS", "DataSource",
           "LATENCY_PROFILES", "LINK_DEFAULTS", "MODEL_NAMES", "ModelConfig", "SMALL_FAMILY", "SOFTMAX_DEFAULTS",
           "SVM_DEFAULTS", "SVM_STATIC_DEFAULTS", "TrainConfig", "check_link"]
