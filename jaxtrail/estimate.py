"""How long a profile would take here: ``jaxtrail reproduce --config paper --estimate``.

Measures a few calls of the expensive stages at the config's own shapes, then projects the
full run from the counts the config implies, without training it:

* **train_ground**, **train_aerial**: SGD steps of the classifier at the profile's batch
  size and image sizes (stored images resized inside the step, augmentation included, as
  :func:`jaxtrail.stages.classifier.fit` runs them); projected as epochs x steps per epoch x the
  median step. The two views share one classifier config (its network, shapes and
  solver), so one measurement serves both.
* **extract**: batches of the eval-mode forward pass (probabilities and features) at the
  extraction's batch size; projected as batches per split x 2 views x the median batch.
* **data**: the synthetic world's renderer on a few pairs; projected as the splits' pairs
  / the measured rate. Rough: the data stage also draws candidate poses, redraws
  limited-view poses and writes the dataset. Absent for a dataset given as ``data_dir``.

The fusion heads, latency, analysis and report stages are not projected (the heads'
solvers stop on convergence, which random inputs do not predict); on the papers' sizes the
classifiers are nearly all of the time. Compilation is excluded from every measurement
(each function is compiled, then called once untimed, then timed). Random images stand
in for the data: the time of a step does not depend on its pixels.

:func:`estimate` returns an :class:`Estimate` (one :class:`DeviceEstimate` per platform:
the CPU, and the GPU where ``jax.devices()`` has one); :func:`format_estimate` renders
it beside the papers' quoted training time (:data:`jaxtrail.paper.TRAINING_TIME`).
:func:`time_epoch` times one whole epoch of one classifier through :func:`jaxtrail.stages.classifier.fit`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import statistics
import tempfile
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from jaxtrail import paper
from jaxtrail.configs import RunConfig

#: Batch size of the extraction stage (``jaxtrail.stages.extract.extract``'s default).
EXTRACT_BATCH = 64
#: Pairs per render call of the data-stage measurement.
RENDER_PAIRS = 16


@dataclass(frozen=True)
class StageEstimate:
    """One stage's projection: ``seconds = calls * call_seconds``."""

    name: str  # the pipeline stage (jaxtrail.pipeline.STAGE_NAMES)
    calls: int  # calls of the measured function the full stage makes
    call_seconds: float  # measured seconds per call (median of the timed calls)
    seconds: float  # projected seconds of the stage
    how: str  # the projection in words, e.g. "90 epochs x 236 steps x 7.1 s"


@dataclass(frozen=True)
class DeviceEstimate:
    """The projection on one device; ``total_seconds`` is the sum of the stages'."""

    platform: str  # "cpu" or "gpu"
    device: str  # the device in words (kind, core count)
    stages: tuple[StageEstimate, ...]
    train_images_per_second: float  # classifier training throughput (batch / median step)
    measure_seconds: float  # wall seconds the measurement took, compilation included

    @property
    def total_seconds(self) -> float:
        return float(sum(s.seconds for s in self.stages))

    def stage(self, name: str) -> StageEstimate:
        for s in self.stages:
            if s.name == name:
                return s
        raise KeyError(f"no stage {name!r} in the estimate; it has {[s.name for s in self.stages]}")


@dataclass(frozen=True)
class Estimate:
    """What ``--estimate`` prints: the config's counts and one projection per device."""

    config: dict  # the sizes it projects: model, image sizes, batch, epochs, split sizes
    devices: tuple[DeviceEstimate, ...]
    paper_time: dict  # the papers' quoted training time (jaxtrail.paper.TRAINING_TIME)
    not_projected: tuple[str, ...]  # stages left out of the totals

    def to_dict(self) -> dict:
        out = dataclasses.asdict(self)
        for device, values in zip(self.devices, out["devices"]):
            values["total_seconds"] = device.total_seconds
        return out


def split_sizes(cfg: RunConfig) -> dict:
    """Pairs per split of the run's data: the synthetic preset's, or a built dataset's.

    Raises:
      ValueError: real pairs given as ``data.manual_dir`` (their sizes are known once
        built: ``jaxtrail data build``, then ``--data.data-dir``), or no ``train`` split.
    """
    if cfg.data.manual_dir:
        raise ValueError("data.manual_dir: --estimate needs the split sizes; build the pairs first "
                         "(jaxtrail data build --source folder) and pass --data.data-dir")
    if cfg.data.data_dir:
        from jaxtrail import data

        sizes = {name: int(split["num_examples"]) for name, split in data.info(cfg.data.data_dir)["splits"].items()}
    else:
        from jaxtrail import world

        preset = world.get_preset(cfg.data.preset)
        sizes = {name: world.split_size(preset, name) for name in preset.splits}
    if not sizes.get("train"):
        raise ValueError(f"data: the run's data has no train split to train the classifiers on (splits: {sizes})")
    return sizes


def stored_image_size(cfg: RunConfig) -> tuple[int, int]:
    """(H, W) of the images the data stage stores (the classifier resizes them)."""
    if cfg.data.data_dir:
        from jaxtrail import data

        return tuple(int(v) for v in data.info(cfg.data.data_dir)["image_size"])
    return tuple(cfg.world.image_size)


def _timed(fn: Callable[[], object], calls: int, clock) -> float:
    """Median seconds of ``calls`` timed calls of ``fn`` (which blocks until done), after one untimed."""
    import jax

    jax.block_until_ready(fn())  # warm-up (after compilation)
    times = []
    for _ in range(calls):
        start = clock()
        jax.block_until_ready(fn())
        times.append(clock() - start)
    return float(statistics.median(times))


def _describe(device) -> str:
    if device.platform == "cpu":
        return f"cpu ({os.cpu_count()} cores seen by the process)"
    return f"{device.platform} ({getattr(device, 'device_kind', str(device))})"


def measure_train_step(cfg: RunConfig, *, steps: int = 3, clock=time.perf_counter) -> float:
    """Median seconds of one SGD step of the run's classifier (compilation and a warm-up excluded).

    Args:
      cfg: the run (its classifier section and stored image size).
      steps: timed steps (>= 1).
      clock: timer.
    """
    import jax
    import jax.numpy as jnp

    from jaxtrail import train

    tcfg = dataclasses.replace(cfg.classifier.train, chunk_steps=1)
    hparams = cfg.classifier.hparams()
    batch = tcfg.batch_size
    rng = np.random.default_rng(0)
    data = {"image": jnp.asarray(rng.integers(0, 256, (batch, *stored_image_size(cfg), 3), dtype=np.uint8)),
            "label": jnp.asarray(rng.integers(0, 3, batch), jnp.int32)}
    trainer = train.make_trainer(tcfg, batch)
    state = jax.jit(trainer.init)(jax.random.key(cfg.seed), hparams)
    step = jax.jit(trainer.run_chunk).lower(state, data, hparams).compile()
    holder = [state]

    def call():
        holder[0], metrics = step(holder[0], data, hparams)
        return metrics

    return _timed(call, steps, clock)


def measure_extract_batch(cfg: RunConfig, *, batches: int = 2, clock=time.perf_counter) -> float:
    """Median seconds of one extraction batch (one view) of the run's classifier."""
    import jax
    import jax.numpy as jnp

    from jaxtrail import models
    from jaxtrail.stages import extract

    model = models.from_config(cfg.classifier.train.model)
    params = jax.jit(model.init)(jax.random.key(cfg.seed))
    rng = np.random.default_rng(1)
    images = jnp.asarray(rng.integers(0, 256, (EXTRACT_BATCH, *stored_image_size(cfg), 3), dtype=np.uint8))
    predict = extract.make_predict(model)
    predict.lower(params, images).compile()
    return _timed(lambda: predict(params, images), batches, clock)


def measure_render(cfg: RunConfig, *, calls: int = 1, clock=time.perf_counter) -> float:
    """Median seconds to render :data:`RENDER_PAIRS` pairs of the run's world (first call untimed)."""
    import jax

    from jaxtrail import world

    key = jax.random.key(cfg.data.seed)
    return _timed(lambda: world.sample_pairs(key, RENDER_PAIRS, cfg.world)["ground"], calls, clock)


def _estimate_on(cfg: RunConfig, sizes: dict, device, *, steps: int, clock) -> DeviceEstimate:
    import jax

    from jaxtrail import train

    start = clock()
    tcfg = cfg.classifier.train
    with jax.default_device(device):
        step_s = measure_train_step(cfg, steps=steps, clock=clock)
        batch_s = measure_extract_batch(cfg, clock=clock)
        render_s = None if cfg.data.data_dir else measure_render(cfg, clock=clock)
    steps_per_epoch = train.make_trainer(tcfg, sizes["train"]).steps_per_epoch
    train_calls = tcfg.epochs * steps_per_epoch
    stages = []
    if render_s is not None:
        pairs = sum(sizes.values())
        stages.append(StageEstimate("data", math.ceil(pairs / RENDER_PAIRS), render_s,
                                    math.ceil(pairs / RENDER_PAIRS) * render_s,
                                    f"{pairs:,} pairs at {RENDER_PAIRS / render_s:.1f} pairs/s (rendering only)"))
    for view in train.VIEWS:
        stages.append(StageEstimate(f"train_{view}", train_calls, step_s, train_calls * step_s,
                                    f"{tcfg.epochs} epochs x {steps_per_epoch} steps x {step_s:.3g} s"))
    batches = sum(math.ceil(n / EXTRACT_BATCH) for n in sizes.values()) * len(train.VIEWS)
    stages.append(StageEstimate("extract", batches, batch_s, batches * batch_s,
                                f"{batches} batches of {EXTRACT_BATCH} ({len(sizes)} splits x 2 views) x "
                                f"{batch_s:.3g} s"))
    return DeviceEstimate(device.platform, _describe(device), tuple(stages), tcfg.batch_size / step_s,
                          clock() - start)


def estimate(cfg: RunConfig, *, steps: int = 3, platforms: tuple[str, ...] | None = None,
             clock=time.perf_counter, log: Callable[[str], None] | None = None) -> Estimate:
    """Projects the run's expensive stages from a few measured calls (module docstring).

    Args:
      cfg: the run to project (``jaxtrail.configs.paper_profile()`` for the papers' sizes).
      steps: timed SGD steps per device (>= 1), after compilation and one warm-up step.
      platforms: where to measure; default the CPU, and the GPU where there is one.
      clock: timer (seconds).
      log: progress messages.

    Returns:
      An :class:`Estimate`.

    Raises:
      ValueError: ``steps < 1``, a platform with no device, or data whose sizes are unknown.
    """
    import jax

    if int(steps) < 1:
        raise ValueError(f"steps: must be >= 1, got {steps}")
    sizes = split_sizes(cfg)
    if platforms is None:
        platforms = ("cpu",) + (("gpu",) if any(d.platform == "gpu" for d in jax.devices()) else ())
    devices = []
    for platform in platforms:
        try:
            device = jax.devices(platform)[0]
        except RuntimeError:
            raise ValueError(f"platforms: no {platform!r} device here (devices: {jax.devices()})") from None
        if log:
            log(f"estimate: measuring on {_describe(device)} ...")
        devices.append(_estimate_on(cfg, sizes, device, steps=int(steps), clock=clock))
    model = cfg.classifier.train.model
    summary = {"model": model.name, "image_size": list(model.image_size), "stored_image_size":
               list(stored_image_size(cfg)), "batch_size": cfg.classifier.train.batch_size,
               "epochs": cfg.classifier.train.epochs, "splits": sizes, "timed_steps": int(steps)}
    return Estimate(summary, tuple(devices), dict(paper.TRAINING_TIME),
                    ("fuse", "latency", "analyze", "report"))


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.1f} s"
    if seconds < 2 * 3600:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def format_estimate(est: Estimate) -> str:
    """The estimate as text: per device, each stage's projection and the total."""
    c = est.config
    lines = [f"Projected time of the run: {c['model']} at {c['image_size'][0]}x{c['image_size'][1]} (stored "
             f"{c['stored_image_size'][0]}x{c['stored_image_size'][1]}), batch {c['batch_size']}, "
             f"{c['epochs']} epochs; splits " + ", ".join(f"{k} {v:,}" for k, v in c["splits"].items())
             + f"; medians of {c['timed_steps']} timed steps, compilation excluded."]
    for device in est.devices:
        lines.append("")
        lines.append(f"On {device.device}: training {device.train_images_per_second:.1f} images/s "
                     f"(measured in {device.measure_seconds:.0f} s)")
        for s in device.stages:
            lines.append(f"  {s.name:<13} {_duration(s.seconds):>10}   {s.how}")
        lines.append(f"  {'total':<13} {_duration(device.total_seconds):>10}")
    p = est.paper_time
    lines += ["", f"The papers: {p['hours']:g} h to train on one {p['gpu']} ({p['epochs']} epochs; {p['source']}).",
              "Not projected: " + ", ".join(est.not_projected) + " (the classifiers dominate at the papers' sizes)."]
    return "\n".join(lines)


def format_epoch(epoch: dict) -> str:
    """:func:`time_epoch`'s result as one line."""
    return (f"One epoch of the {epoch['view']} classifier: {epoch['examples']:,} images in "
            f"{_duration(epoch['seconds'])} ({epoch['images_per_second']:.1f} images/s, compilation excluded); "
            f"{epoch['epochs']} epochs: {_duration(epoch['projected_seconds'])} per classifier, "
            f"{_duration(2 * epoch['projected_seconds'])} for both.")


def time_epoch(cfg: RunConfig, *, view: str = "ground", out_dir: str | None = None,
               progress: bool = True) -> dict:
    """Trains one whole epoch of one classifier through :func:`jaxtrail.stages.classifier.fit` on random
    images of the train split's size, on the default device.

    The fit's own compiled functions are compiled (and run once) first, so the epoch's
    seconds, as ``metrics.json`` records them, exclude compilation.

    Args:
      cfg: the run (its classifier section, train split size and stored image size).
      view: recorded in the run; both views train alike.
      out_dir: where the throwaway run folder (with its checkpoint) goes; default the
        system's temporary folder.
      progress: the epoch's progress bar (images per second).

    Returns:
      ``{"view", "examples", "seconds", "images_per_second", "epochs", "projected_seconds"}``:
      the epoch's seconds and the run's epochs x that.
    """
    import jax
    import jax.numpy as jnp

    from jaxtrail import train
    from jaxtrail.stages import classifier as classifier_stage

    if view not in train.VIEWS:
        raise ValueError(f"view: expected one of {train.VIEWS}, got {view!r}")
    n = split_sizes(cfg)["train"]
    rng = np.random.default_rng(0)
    data = {"image": rng.integers(0, 256, (n, *stored_image_size(cfg), 3), dtype=np.uint8),
            "label": rng.integers(0, 3, n).astype(np.int32)}
    hparams = cfg.classifier.hparams()
    # The classifier stage's fit calls these cached jitted functions with the same shapes: compiled here, not in the epoch.
    init, run_chunk = train.jitted_trainer(cfg.classifier.train, n)
    device_data = {"image": jnp.asarray(data["image"]), "label": jnp.asarray(data["label"], jnp.int32)}
    jax.block_until_ready(run_chunk(init(jax.random.key(cfg.seed), hparams), device_data, hparams))
    del device_data
    with tempfile.TemporaryDirectory(dir=out_dir) as folder:
        _, metrics = classifier_stage.fit(cfg.classifier.train, data, folder, seed=cfg.seed, hparams=hparams,
                                          view=view, max_epochs_this_call=1, progress=progress)
    epoch = metrics[-1]
    epochs = cfg.classifier.train.epochs
    return {"view": view, "examples": n, "seconds": epoch["seconds"],
            "images_per_second": epoch["images_per_second"], "epochs": epochs,
            "projected_seconds": epochs * epoch["seconds"]}


__all__ = [
    "DeviceEstimate",
    "Estimate",
    "StageEstimate",
    "estimate",
    "format_epoch",
    "format_estimate",
    "measure_extract_batch",
    "measure_render",
    "measure_train_step",
    "split_sizes",
    "stored_image_size",
    "time_epoch",
]
