"""The classifier stage: one robot's CNN trained on a dataset's ``train`` split.

Run by ``jaxtrail train`` (:mod:`jaxtrail.cli.train`) and ``jaxtrail reproduce``. Reads the
dataset (docs/DATA.md), writes the classifier run folder (``run.json``, ``checkpoints/``,
``metrics.json``, ``params/``, and the training curve as TensorBoard event files in ``tb/``:
docs/CONTRACTS.md; read back by
:func:`jaxtrail.contracts.load_classifier`), resuming from its last checkpoint. :func:`fit` is
the resumable loop around the pure trainer of :mod:`jaxtrail.train`.
"""

from __future__ import annotations

import logging
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxtrail import checkpoint, contracts, io, tracking, train
from jaxtrail.configs import ClassifierConfig
from jaxtrail.specs import TrainConfig

_log = logging.getLogger(__name__)


def fit(cfg: TrainConfig, data: dict, out_dir: str | os.PathLike, *, seed: int = 0,
        hparams: train.HParams | None = None,
        view: str = "", max_epochs_this_call: int | None = None, progress: bool = True, log=None):
    """Trains with per-epoch orbax checkpoints, resuming from the latest one.

    Writes into ``out_dir``: ``run.json`` (model and training config, seed, view),
    ``checkpoints/<epoch>``, ``metrics.json`` (one entry per epoch) and ``tb/`` (its curve,
    :func:`write_curves`), and when all
    epochs are done ``params/`` (the final parameters).

    Args:
      cfg: static configuration.
      data: ``{"image": uint8 [N,H,W,3], "label": int [N]}`` (:func:`jaxtrail.train.view_data`).
      out_dir: the run folder (created; an existing run must have the same config).
      seed: root seed of the run.
      hparams: defaults to :func:`jaxtrail.train.default_hparams`.
      view: recorded in ``run.json`` ("ground" or "aerial").
      max_epochs_this_call: stop after this many new epochs (a planned interruption).
      progress: show a tqdm bar per epoch.
      log: ``str -> None`` for "resumed from epoch k" (default: this module's logger).

    Returns:
      ``(params, metrics)`` where ``metrics`` is the list of per-epoch dicts.
    """
    hparams = train.default_hparams() if hparams is None else hparams
    num_examples = train.check_data(data)
    trainer = train.make_trainer(cfg, num_examples)
    run = {
        "view": view,
        "seed": int(seed),
        "model": cfg.model.to_dict(),
        "train": cfg.to_dict(),
        "hparams": {k: float(v) for k, v in hparams._asdict().items()},
        "num_examples": num_examples,
        "steps_per_epoch": trainer.steps_per_epoch,
    }
    os.makedirs(out_dir, exist_ok=True)
    run_path = os.path.join(out_dir, contracts.CLASSIFIER_RUN_FILE)
    if os.path.exists(run_path):
        previous = contracts.read_classifier_run(out_dir)
        if previous != run:
            changed = sorted(k for k in run if previous.get(k) != run[k])
            raise ValueError(f"{out_dir} holds a run with a different setup ({', '.join(changed)}); use a new --out")
    else:
        io.write_json(run_path, run)

    device_data = {"image": jnp.asarray(data["image"]), "label": jnp.asarray(data["label"], jnp.int32)}
    init, run_chunk = train.jitted_trainer(cfg, num_examples)
    state = init(jax.random.key(seed), hparams)
    metrics: list[dict] = []
    done = 0
    with checkpoint.CheckpointDir(os.path.join(out_dir, contracts.CLASSIFIER_CHECKPOINT_DIR)) as ckpt:
        latest = ckpt.latest_step()
        if latest is not None:
            state = ckpt.restore(latest, jax.device_get(state))
            done = latest
            (log or _log.info)(f"[train_{view or 'run'}] resumed from epoch {done} of {cfg.epochs} ({out_dir})")
            metrics_path = os.path.join(out_dir, contracts.CLASSIFIER_METRICS_FILE)
            if os.path.exists(metrics_path):
                metrics = io.read_json(metrics_path, "classifier metrics")["epochs"][:done]
        chunks = trainer.steps_per_epoch // trainer.chunk_steps
        images_per_chunk = trainer.chunk_steps * cfg.batch_size
        stop = cfg.epochs if max_epochs_this_call is None else min(cfg.epochs, done + max_epochs_this_call)
        for epoch in range(done, stop):
            bar = _progress(chunks, f"{view or 'train'} epoch {epoch + 1}/{cfg.epochs}", progress)
            losses, corrects, seconds = [], [], 0.0
            for _ in range(chunks):
                start = time.perf_counter()
                state, chunk_metrics = run_chunk(state, device_data, hparams)
                chunk_metrics = jax.device_get(chunk_metrics)
                seconds += time.perf_counter() - start
                losses.append(chunk_metrics["loss"])
                corrects.append(chunk_metrics["correct"])
                done_images = len(losses) * images_per_chunk
                bar.set_postfix(loss=f"{np.mean(np.concatenate(losses)):.3f}",
                                acc=f"{np.sum(np.concatenate(corrects)) / done_images:.3f}",
                                img_s=f"{done_images / seconds:.0f}")
                bar.update(1)
            bar.close()
            entry = {
                "epoch": epoch + 1,
                "loss": float(np.mean(np.concatenate(losses))),
                "accuracy": float(np.sum(np.concatenate(corrects)) / (chunks * images_per_chunk)),
                "learning_rate": float(train.learning_rate(epoch, hparams)),
                "seconds": seconds,
                "images_per_second": chunks * images_per_chunk / seconds,
            }
            metrics.append(entry)
            ckpt.save(epoch + 1, jax.device_get(state))
            io.write_json(os.path.join(out_dir, contracts.CLASSIFIER_METRICS_FILE), {"epochs": metrics})
            write_curves(out_dir, metrics)
        finished = stop == cfg.epochs
    if finished:
        checkpoint.save_pytree(os.path.join(out_dir, contracts.CLASSIFIER_PARAMS_DIR), jax.device_get(state.params))
    return state.params, metrics


#: What :func:`write_curves` draws of each epoch's entry in ``metrics.json``.
CURVES = ("loss", "accuracy", "learning_rate", "images_per_second")


def write_curves(out_dir: str | os.PathLike, metrics: list[dict]) -> str:
    """The training curve (``metrics.json``'s epochs) as TensorBoard scalars ``train/<name>``
    per epoch in ``out_dir/tb`` (:mod:`jaxtrail.tracking`), rewritten whole after each epoch."""
    return tracking.write_scalars(os.path.join(out_dir, tracking.EVENTS_DIR),
                                  {f"train/{name}": [m[name] for m in metrics] for name in CURVES},
                                  steps=[m["epoch"] for m in metrics])


class _NoBar:
    def set_postfix(self, **_):
        pass

    def update(self, _):
        pass

    def close(self):
        pass


def _progress(total: int, desc: str, enabled: bool):
    if not enabled:
        return _NoBar()
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="chunk", leave=True)


def train_classifier(data_dir: str | os.PathLike, out_dir: str | os.PathLike, view: str,
                     classifier_cfg: ClassifierConfig = ClassifierConfig(), *, seed: int = 0, progress: bool = True,
                     arrays: dict | None = None, log=_log.info):
    """Trains ``view``'s classifier (``"ground"`` or ``"aerial"``) into ``out_dir``.

    Args:
      data_dir: the dataset.
      out_dir: the run folder (an interrupted run there resumes).
      view: which robot's images.
      classifier_cfg: network, epochs, augmentation and solver.
      seed: the run's seed.
      progress: progress bars.
      arrays: the ``train`` split already loaded (``data.load_arrays``), to share it
        between the two views; ``None`` reads it.
      log: messages ("resumed from epoch k").

    Returns:
      ``(params, metrics)`` of :func:`fit`.
    """
    if view not in train.VIEWS:
        raise ValueError(f"view: expected one of {train.VIEWS}, got {view!r}")
    if arrays is None:
        from jaxtrail import data

        arrays = data.load_arrays(str(data_dir), "train")
    return fit(classifier_cfg.train, train.view_data(arrays, view), str(out_dir), seed=seed,
               hparams=classifier_cfg.hparams(), view=view, progress=progress, log=log)


# The train_ground and train_aerial stages of jaxtrail reproduce (jaxtrail.pipeline.STAGES).
INPUTS = ("data",)
#: The sections its key draws on; :func:`config_key` hashes the classifier with one seed.
SECTIONS = ("classifier", "seed")


def config_key(cfg, view: str) -> dict:
    """The key of ``view``'s stage: the classifier section with one seed (the count of seeds is
    the seeds stage's, so a run's own classifiers stay cached when it changes) and the seed."""
    import dataclasses

    from jaxtrail import configs

    return {"view": view, "classifier": configs.section_key(dataclasses.replace(cfg.classifier, seeds=1)),
            "seed": cfg.seed}


def train_split(ctx, data_dir) -> dict:
    """The dataset's ``train`` split, read once per reproduction for the classifier stages (``ctx.cache``)."""
    if "train" not in ctx.cache:
        from jaxtrail import data

        ctx.cache["train"] = data.load_arrays(str(data_dir), "train")
    return ctx.cache["train"]


def check_splits(summary: dict, where: str) -> None:
    """Refuses, before any classifier trains, a dataset whose splits the later stages cannot
    use: no ``train`` or ``test`` split, or a split the fusion heads train on (``fusion``
    where the dataset has one, else ``train``: docs/METHOD.md) of fewer than two locations
    (its out-of-fold predictions hold out whole locations). ``summary``: ``data.info``'s."""
    splits = summary.get("splits", {})
    missing = [s for s in ("train", "test") if s not in splits]
    if missing:
        raise ValueError(f"{where}: the dataset has no {' or '.join(missing)} split (it has {sorted(splits)}); "
                         "a run needs train and test (and optionally fusion)")
    fit = "fusion" if "fusion" in splits else "train"
    n = int(splits[fit].get("num_locations", 2))
    if n < 2:
        raise ValueError(f"{where}: the {fit} split, which the fusion heads train on, has {n} location; its "
                         "out-of-fold predictions hold out whole locations and need at least two (add locations "
                         "to it, or give the dataset a fusion split of two or more)")


def run(cfg, inputs: dict, out, ctx, view: str) -> None:
    """Trains ``view``'s classifier on ``inputs["data"]`` into ``out`` (resuming there), once
    the dataset's splits are known to suit every later stage (:func:`check_splits`)."""
    from jaxtrail import data

    check_splits(data.info(str(inputs["data"])), str(inputs["data"]))
    train_classifier(inputs["data"], out, view, cfg.classifier, seed=cfg.seed, progress=cfg.progress,
                     arrays=train_split(ctx, inputs["data"]), log=ctx.log)


__all__ = ["check_splits", "fit", "train_classifier"]
