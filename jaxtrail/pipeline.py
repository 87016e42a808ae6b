"""``jaxtrail reproduce``: every stage of the papers' experiments, cached and resumable.

dataset -> ground and aerial classifiers (and, with ``classifier.seeds`` > 1, more seeds of
both, for the spread of their accuracies) -> extraction -> fusion heads (SVM, SOFTMAX,
DNN x decision, feature x seeds) -> latency -> surface and theorems -> the closed loop on the
papers' courses (drive) -> report.

Each stage writes into ``<out>/<stage>-<key>/`` where ``key`` hashes the stage's config,
the keys of the stages it reads and the package's source (:func:`code_fingerprint`), and
marks completion with ``DONE.json`` (written
last, atomically). A completed stage is skipped; a stage interrupted midway is rerun in
its folder (training resumes from its last orbax checkpoint), so an interrupted
reproduction, rerun, continues where it stopped and gives the same numbers.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import json
import logging
import os
import time
from pathlib import Path
from typing import Callable


from jaxtrail import configs, contracts, io
from jaxtrail.configs import RunConfig

DONE = "DONE.json"
CONFIG_FILE = "config.json"
#: The stages of a reproduction, in the order they run.
STAGE_NAMES = ("data", "train_ground", "train_aerial", "seeds", "extract", "fuse", "latency", "analyze", "drive", "report")
_log = logging.getLogger("jaxtrail.pipeline")


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """A hash of the package's own source (every ``.py`` file under ``jaxtrail/``).

    Part of every stage's cache key: a changed line of code reruns the stages, where a
    constant version string would serve stale results computed by older code.
    """
    root = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def _key(payload: dict) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[:12]


class Stages:
    """Runs named stages under ``root``, each cached by a key of its config and inputs."""

    def __init__(self, root: Path, log: Callable[[str], None] = _log.info):
        self.root = root
        self.log = log
        self.ran: list[str] = []
        self.skipped: list[str] = []

    def folder(self, name: str, config: dict, inputs: list[Path]) -> Path:
        """The folder of a stage: ``<root>/<name>-<key>``."""
        key = _key({"stage": name, "config": config, "inputs": [p.name for p in inputs],
                    "code": code_fingerprint()})
        return self.root / f"{name}-{key}"

    def run(self, name: str, config: dict, inputs: list[Path], fn: Callable[[Path], None]) -> Path:
        folder = self.folder(name, config, inputs)
        if (folder / DONE).is_file():
            self.log(f"[{name}] cached: {folder}")
            self.skipped.append(name)
            return folder
        if folder.is_dir() and any(folder.iterdir()):
            self.log(f"[{name}] running again in {folder} (an earlier run stopped before it finished)")
        else:
            self.log(f"[{name}] running -> {folder}")
        folder.mkdir(parents=True, exist_ok=True)
        start = time.perf_counter()
        fn(folder)
        seconds = time.perf_counter() - start
        io.write_json(folder / DONE, {"stage": name, "config": config, "inputs": [str(p) for p in inputs],
                                      "seconds": seconds})
        self.log(f"[{name}] done in {seconds:.1f} s")
        self.ran.append(name)
        return folder


def content_fingerprint(root: str | os.PathLike) -> dict:
    """Names, sizes and content hashes of every file under ``root`` (hidden files and
    folders, such as a build's lock or an unfinished build's scratch, left out), as
    ``{"files", "bytes", "sha256"}``.

    Part of the data stage's key: an edited image, a changed label, an added location or
    a rebuilt dataset is never served from the cache. Reads every byte once per run.
    """
    root = Path(root)
    digest, count, total = hashlib.sha256(), 0, 0
    for folder, dirs, files in os.walk(root):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        for name in sorted(f for f in files if not f.startswith(".")):
            path = Path(folder) / name
            payload = path.read_bytes()
            relative = path.relative_to(root).as_posix()
            digest.update(f"{relative}\0{len(payload)}\0".encode() + hashlib.sha256(payload).digest())
            count, total = count + 1, total + len(payload)
    return {"files": count, "bytes": total, "sha256": digest.hexdigest()[:16]}


def data_stage_config(cfg: RunConfig) -> dict:
    """What the data stage's cache key hashes: the source, its settings and its content."""
    data_cfg = cfg.data
    if data_cfg.data_dir:
        from jaxtrail import data

        summary = data.info(data_cfg.data_dir)  # raises a clear error for a bad or unfinished dataset
        return {"source": "data_dir", "summary": summary, "content": content_fingerprint(data_cfg.data_dir)}
    if data_cfg.manual_dir:
        return {"source": "folder", "manual_dir": os.path.abspath(data_cfg.manual_dir),
                "image_size": list(data_cfg.image_size or cfg.classifier.train.model.image_size),
                "content": content_fingerprint(data_cfg.manual_dir)}
    from jaxtrail import world

    preset = world.get_preset(data_cfg.preset)
    # The world's knobs and splits are part of the key: a changed world is rebuilt.
    return {"source": "synthetic", "preset": data_cfg.preset, "seed": data_cfg.seed,
            "world": dataclasses.asdict(cfg.world),
            "splits": {k: dataclasses.asdict(v) for k, v in preset.splits.items()}}


def world_overrides(cfg: RunConfig) -> dict:
    """The world section's fields that differ from the data preset's world."""
    from jaxtrail import world

    base = world.get_preset(cfg.data.preset).world
    return {f.name: getattr(cfg.world, f.name) for f in dataclasses.fields(cfg.world)
            if getattr(cfg.world, f.name) != getattr(base, f.name)}


def _data_stage(stages: Stages, cfg: RunConfig) -> tuple[Path, Path]:
    """Returns (data_dir, key_path): an existing dataset, or one built here."""
    from jaxtrail import data

    conf = data_stage_config(cfg)
    data_cfg = cfg.data
    if data_cfg.data_dir:
        key_path = Path(f"data-{_key(conf)}")
        stages.log(f"[data] using {data_cfg.data_dir} (content {conf['content']['sha256']})")
        return Path(data_cfg.data_dir), key_path
    if data_cfg.manual_dir:
        build = lambda d: data.build("folder", d, manual_dir=data_cfg.manual_dir, image_size=tuple(conf["image_size"]))
    else:
        overrides = world_overrides(cfg)
        extra = {"world": overrides} if overrides else {}
        build = lambda d: data.build("synthetic", d, preset=data_cfg.preset, seed=data_cfg.seed, **extra)

    def fn(folder: Path):
        target = folder / "data"
        if target.exists():  # an earlier attempt may have finished the build but not the stage
            try:
                data.info(target)
                return
            except (ValueError, FileNotFoundError):
                pass
        build(target)

    folder = stages.run("data", conf, [], fn)
    return folder / "data", folder


def stage_config(cfg: RunConfig, name: str) -> dict:
    """What stage ``name``'s cache key hashes of the config: its own sections only
    (with the keys of the stages it reads and the code's hash, :meth:`Stages.folder`).

    ``data`` is :func:`data_stage_config` (it also reads the input's content).
    """
    from jaxtrail.stages.latency import LATENCY_HEADS

    if name in ("train_ground", "train_aerial"):
        # The count of seeds is the seeds stage's: a run's own classifiers stay cached.
        return {"view": name.removeprefix("train_"),
                "classifier": configs.section_key(dataclasses.replace(cfg.classifier, seeds=1)), "seed": cfg.seed}
    if name == "seeds":
        return {"classifier": configs.section_key(cfg.classifier), "seed": cfg.seed}
    if name == "fuse":
        return {"fusion": configs.section_key(cfg.fusion), "analysis": configs.section_key(cfg.analysis),
                "seed": cfg.seed}
    if name == "latency":
        timed = [cfg.fusion.section(head) for head in LATENCY_HEADS.values()]
        return {"latency": configs.section_key(cfg.latency), "heads": LATENCY_HEADS,
                "head_options": configs.section_key(*timed), "seed": cfg.seed}
    if name == "analyze":
        return {"analysis": configs.section_key(cfg.analysis)}
    if name == "drive":
        # The heads' and the link's options reach it through the fuse and latency stages' keys.
        return {"drive": configs.section_key(cfg.drive), "world": configs.section_key(cfg.world), "seed": cfg.seed}
    if name in ("extract", "report"):
        return {}
    raise ValueError(f"stage: unknown stage {name!r}; known: {list(STAGE_NAMES)}")


def _train_arrays(arrays_cache: dict, data_dir: Path) -> dict:
    """The ``train`` split, read once for the classifier stages that run (the two robots' and
    the seeds')."""
    from jaxtrail import data

    if "train" not in arrays_cache:
        arrays_cache["train"] = data.load_arrays(str(data_dir), "train")
    return arrays_cache["train"]


def _train_stage(stages: Stages, cfg: RunConfig, data_dir: Path, data_key: Path, view: str,
                 arrays_cache: dict) -> Path:
    from jaxtrail.stages.classifier import train_classifier

    def fn(folder: Path):
        train_classifier(data_dir, folder, view, cfg.classifier, seed=cfg.seed, progress=cfg.progress,
                         arrays=_train_arrays(arrays_cache, data_dir), log=stages.log)

    return stages.run(f"train_{view}", stage_config(cfg, f"train_{view}"), [data_key], fn)


def _seeds_stage(stages: Stages, cfg: RunConfig, data_dir: Path, data_key: Path, ground_run: Path, aerial_run: Path,
                 arrays_cache: dict) -> Path:
    """The classifiers' other seeds (``classifier.seeds`` > 1): :func:`jaxtrail.stages.seeds.run_seeds`."""
    from jaxtrail.stages.seeds import run_seeds

    def fn(folder: Path):
        run_seeds(folder, data_dir=data_dir, ground_run=ground_run, aerial_run=aerial_run,
                  classifier_cfg=cfg.classifier, seed=cfg.seed, progress=cfg.progress,
                  arrays=_train_arrays(arrays_cache, data_dir), log=stages.log)

    return stages.run("seeds", stage_config(cfg, "seeds"), [data_key, ground_run, aerial_run], fn)


def _extract_stage(stages, cfg, data_dir, data_key, ground_run, aerial_run) -> Path:
    from jaxtrail import data
    from jaxtrail.stages import extract

    def fn(folder: Path):
        sources = {}
        for split in extract.SPLITS:
            try:
                sources[split] = data.load(str(data_dir), split)
            except ValueError:
                continue  # optional split (fusion) absent
        extract.extract(str(ground_run), str(aerial_run), sources, str(folder), data_dir=str(data_dir),
                        progress=cfg.progress)

    return stages.run("extract", stage_config(cfg, "extract"), [data_key, ground_run, aerial_run], fn)


def _fuse_stage(stages, cfg: RunConfig, features) -> Path:
    from jaxtrail.stages.fuse import fuse_features

    conf = stage_config(cfg, "fuse")
    fn = lambda folder: fuse_features(str(features), str(folder), cfg.fusion, cfg.analysis, seed=cfg.seed,
                                      log=stages.log)
    return stages.run("fuse", conf, [features], fn)


def _analyze_stage(stages, cfg: RunConfig, predictions, latency) -> Path:
    from jaxtrail.stages.analyze import analyze_dir

    def fn(folder: Path):
        analyze_dir(str(predictions), str(folder), thresholds=cfg.analysis.thresholds(),
                    latency_summary=str(latency / "summary.json"), log=stages.log, analysis_cfg=cfg.analysis)

    return stages.run("analyze", stage_config(cfg, "analyze"), [predictions, latency], fn)


def _latency_stage(stages, cfg: RunConfig, data_dir, data_key, ground_run, aerial_run, features, predictions) -> Path:
    """Times l_g, l_extra, l_f and a gated run (Fig. 12): :func:`jaxtrail.stages.latency.run_latency`.

    The gate threshold is the run's one eq. 7 threshold, which the fuse stage chose on
    the heads' training split (``threshold.json``), unless ``latency.threshold`` is given.
    """
    from jaxtrail.stages.latency import run_latency

    conf = stage_config(cfg, "latency")
    fn = lambda folder: run_latency(folder, features_dir=features, predictions_dir=predictions, data_dir=data_dir,
                                    ground_run=ground_run, aerial_run=aerial_run, latency_cfg=cfg.latency,
                                    fusion_cfg=cfg.fusion, seed=cfg.seed, log=stages.log)
    return stages.run("latency", conf, [data_key, ground_run, aerial_run, features, predictions], fn)


def _drive_stage(stages, cfg: RunConfig, ground_run, aerial_run, features, predictions, latency) -> Path:
    """The closed loop on the papers' courses: :func:`jaxtrail.stages.drive.run_drive`."""
    from jaxtrail.stages.drive import run_drive

    fn = lambda folder: run_drive(str(folder), features_dir=str(features), predictions_dir=str(predictions),
                                  latency_dir=str(latency), ground_run=str(ground_run), aerial_run=str(aerial_run),
                                  fusion_cfg=cfg.fusion, world_cfg=cfg.world, drive_cfg=cfg.drive,
                                  latency_cfg=cfg.latency, seed=cfg.seed, log=stages.log)
    return stages.run("drive", stage_config(cfg, "drive"), [ground_run, aerial_run, features, predictions, latency],
                      fn)


def _report_stage(stages, cfg, out: Path, data_dir, features, predictions, analysis, latency, drive=None,
                  seeds=None) -> Path:
    from jaxtrail.stages.report import outputs_missing, write_run_report

    inputs = [features, predictions, analysis, latency] + [p for p in (drive, seeds) if p is not None]
    fn = lambda folder: write_run_report(folder, out, data_dir=data_dir, features=features, predictions=predictions,
                                         analysis=analysis, latency=latency, drive=drive, seeds=seeds)
    # A deleted output (the report, results.json or a figure it links) is written again.
    folder = stages.folder("report", stage_config(cfg, "report"), inputs)
    if (folder / DONE).is_file() and outputs_missing(folder, out):
        (folder / DONE).unlink()
    return stages.run("report", stage_config(cfg, "report"), inputs, fn)


_CACHE_OPTIONS = ("jax_compilation_cache_dir", "jax_persistent_cache_min_compile_time_secs")


@contextlib.contextmanager
def _compilation_cache(folder: Path):
    """A persistent XLA cache under the run folder while the reproduction runs: a rerun skips
    recompiling.

    The process's own settings come back afterwards, so a reproduction called from a notebook,
    a script or a test leaves no cache switched on behind it (JAX opens its cache once per
    process at the first compilation: it is reset on the way in, for this run's folder, and on
    the way out).
    """
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    folder.mkdir(parents=True, exist_ok=True)
    saved = {name: getattr(jax.config, name) for name in _CACHE_OPTIONS}
    compilation_cache.reset_cache()
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    try:
        yield
    finally:
        compilation_cache.reset_cache()
        for name, value in saved.items():
            jax.config.update(name, value)


def reproduce(cfg: RunConfig, log: Callable[[str], None] | None = None) -> dict:
    """Runs (or reuses) every stage; returns the stage folders and what ran.

    Writes the resolved config as ``OUT/config.json`` first (``jaxtrail reproduce
    --config OUT/config.json`` runs it again), then the stages, then ``OUT/stages.json``.

    Returns:
      ``{"out": ..., "stages": {name: folder}, "ran": [...], "skipped": [...], "config": {...}}``.
    """
    if not isinstance(cfg, RunConfig):
        raise ValueError(f"cfg: expected a jaxtrail.configs.RunConfig, got {type(cfg).__name__}")
    log = log or _log.info
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    configs.save(cfg, out / CONFIG_FILE)
    with _compilation_cache(out / ".xla-cache"):
        return _reproduce(cfg, out, log)


def _reproduce(cfg: RunConfig, out: Path, log: Callable[[str], None]) -> dict:
    from tqdm.auto import tqdm

    stages = Stages(out, log=log)
    skipped_stages = (not cfg.drive.enabled) + (cfg.classifier.seeds == 1)
    bar = tqdm(total=len(STAGE_NAMES) - skipped_stages, desc="reproduce", unit="stage", disable=not cfg.progress, position=0)
    folders: dict[str, Path] = {}

    def step(name, value):
        folders[name] = value
        bar.set_postfix_str(name)
        bar.update(1)
        return value

    try:
        data_dir, data_key = _data_stage(stages, cfg)
        step("data", data_key)
        arrays_cache: dict = {}
        ground = step("train_ground", _train_stage(stages, cfg, data_dir, data_key, "ground", arrays_cache))
        aerial = step("train_aerial", _train_stage(stages, cfg, data_dir, data_key, "aerial", arrays_cache))
        seeds = None
        if cfg.classifier.seeds > 1:
            seeds = step("seeds", _seeds_stage(stages, cfg, data_dir, data_key, ground, aerial, arrays_cache))
        arrays_cache.clear()
        features = step("extract", _extract_stage(stages, cfg, data_dir, data_key, ground, aerial))
        predictions = step("fuse", _fuse_stage(stages, cfg, features))
        latency = step("latency", _latency_stage(stages, cfg, data_dir, data_key, ground, aerial, features,
                                                 predictions))
        analysis = step("analyze", _analyze_stage(stages, cfg, predictions, latency))
        driven = None
        if cfg.drive.enabled:
            driven = step("drive", _drive_stage(stages, cfg, ground, aerial, features, predictions, latency))
        step("report", _report_stage(stages, cfg, out, data_dir, features, predictions, analysis, latency, driven,
                                     seeds))
    finally:
        bar.close()
    summary = {"out": str(out), "stages": {k: str(v) for k, v in folders.items()}, "data_dir": str(data_dir),
               "ran": stages.ran, "skipped": stages.skipped, "config": cfg.to_dict()}
    io.write_json(out / contracts.STAGES_FILE, summary)
    log(f"reproduce: {len(stages.ran)} stage(s) ran, {len(stages.skipped)} cached; report: {out / 'REPORT.md'}")
    return summary
