"""``jaxtrail reproduce``: every stage of the papers' experiments, cached and resumable.

dataset -> ground and aerial classifiers (and, with ``classifier.seeds`` > 1, more seeds of
both, for the spread of their accuracies) -> extraction -> the gate threshold (eq. 7) ->
fusion heads (SVM, SOFTMAX, DNN x decision, feature x seeds) -> latency -> surface and
theorems -> the closed loop on the papers' courses (drive) -> report: the table
:data:`STAGES`, one module of :mod:`jaxtrail.stages` per stage, which declares the stages it
reads, the config sections it hashes and its ``run``; :func:`reproduce` is a loop over it.

Each stage writes into ``<out>/<stage>-<key>/`` where ``key`` hashes the stage's config,
the keys of the stages it reads and the package's source (:func:`code_fingerprint`), and
marks completion with ``DONE.json`` (written
last, atomically). A completed stage is skipped; a stage interrupted midway is rerun in
its folder (training resumes from its last orbax checkpoint), so an interrupted
reproduction, rerun, continues where it stopped and gives the same numbers.

A run folder may be copied or moved: ``stages.json`` and every file a stage writes name the
other stages (and a dataset built in the run) relative to the run folder, and ``jaxtrail
reproduce --config RUN/config.json`` writes into ``RUN`` unless ``--out`` names another folder.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib
import json
import logging
import os
import time
from pathlib import Path
from types import ModuleType
from typing import Any, Callable, Mapping, NamedTuple


from jaxtrail import configs, contracts, io
from jaxtrail.configs import RunConfig

DONE = contracts.DONE_FILE
CONFIG_FILE = "config.json"
#: The file that marks a folder as a jaxtrail run folder (written before anything else of the run).
RUN_MARKER = ".jaxtrail-run"
RUN_FORMAT = {"format": "jaxtrail-run", "version": 1}
_log = logging.getLogger("jaxtrail.pipeline")


class Stage(NamedTuple):
    """One row of the stage table: a stage module (:mod:`jaxtrail.stages`) and its options."""

    name: str
    #: Declares ``INPUTS``, ``SECTIONS`` and ``run(cfg, inputs, out, ctx, **options)``; may
    #: declare ``OPTIONAL_INPUTS``, ``config_key(cfg, **options)``, ``enabled(cfg)``,
    #: ``stale(cfg, folder)`` and, for the data stage, ``existing(cfg)`` and ``output(folder)``.
    module: str
    options: Mapping[str, Any] = {}

    def load(self) -> ModuleType:
        return importlib.import_module(f"jaxtrail.stages.{self.module}")


#: The stages of a reproduction, in the order they run; each reads only stages above it.
STAGES = (
    Stage("data", "data"),
    Stage("train_ground", "classifier", {"view": "ground"}),
    Stage("train_aerial", "classifier", {"view": "aerial"}),
    Stage("seeds", "seeds"),
    Stage("extract", "extract"),
    Stage("threshold", "threshold"),
    Stage("fuse", "fuse"),
    Stage("latency", "latency"),
    Stage("analyze", "analyze"),
    Stage("drive", "drive"),
    Stage("report", "report"),
)
#: The stages' names, in the order they run.
STAGE_NAMES = tuple(stage.name for stage in STAGES)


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


#: Hex digits of a stage's key (its folder is ``<stage>-<key>``).
KEY_DIGITS = 12


def _key(payload: dict) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[:KEY_DIGITS]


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
            try:
                contracts.verify_stage(folder)  # every file as the stage wrote it
                self.log(f"[{name}] cached: {folder}")
                self.skipped.append(name)
                return folder
            except ValueError as err:
                self.log(f"[{name}] {err}; running the stage again")
                (folder / DONE).unlink()
        if folder.is_dir() and any(folder.iterdir()):
            self.log(f"[{name}] running again in {folder} (an earlier run stopped before it finished)")
        else:
            self.log(f"[{name}] running -> {folder}")
        folder.mkdir(parents=True, exist_ok=True)
        start = time.perf_counter()
        fn(folder)
        seconds = time.perf_counter() - start
        # The inputs by their folders' names (``<stage>-<key>``, siblings in the run folder): the
        # record holds for a copied or moved run.
        io.write_json(folder / DONE, {"stage": name, "config": config, "inputs": [p.name for p in inputs],
                                      "seconds": seconds, "files": contracts.stage_manifest(folder)})
        self.log(f"[{name}] done in {seconds:.1f} s")
        self.ran.append(name)
        return folder


def stage_config(cfg: RunConfig, name: str) -> dict:
    """What stage ``name``'s cache key hashes of the config: its own sections only (its
    module's ``config_key``, else its ``SECTIONS``), with the keys of the stages it reads and
    the code's hash (:meth:`Stages.folder`).

    The data stage's also hashes the content of the files it reads
    (:func:`jaxtrail.stages.data.config_key`).
    """
    stage = next((s for s in STAGES if s.name == name), None)
    if stage is None:
        raise ValueError(f"stage: unknown stage {name!r}; known: {list(STAGE_NAMES)}")
    module = stage.load()
    if hasattr(module, "config_key"):
        return module.config_key(cfg, **stage.options)
    return {section: (getattr(cfg, section) if section == "seed" else configs.section_key(getattr(cfg, section)))
            for section in module.SECTIONS}


def _enabled(stage: Stage, cfg: RunConfig) -> bool:
    module = stage.load()
    return module.enabled(cfg) if hasattr(module, "enabled") else True


_CACHE_OPTIONS = ("jax_compilation_cache_dir", "jax_persistent_cache_min_compile_time_secs")


@contextlib.contextmanager
def _compilation_cache(folder: Path):
    """A persistent XLA cache under the run folder while the reproduction runs: a rerun skips
    recompiling.

    A process that has its own persistent cache already (``jax_compilation_cache_dir`` set:
    a user's, a test suite's) keeps it: the run's programs go there, where other runs and
    scripts of that process find them too, and the run folder gets no cache.

    Otherwise the process's own settings come back afterwards, so a reproduction called from
    a notebook, a script or a test leaves no cache switched on behind it (JAX opens its
    cache once per process at the first compilation: it is reset on the way in, for this
    run's folder, and on the way out).
    """
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    if jax.config.jax_compilation_cache_dir:
        yield
        return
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

    Checks first, then writes: ``OUT`` must be new, empty or a run folder
    (:func:`check_run_folder`), and every stage's key is computed (the data stage's checks
    the dataset it reads) before anything is written. Then the run folder's marker
    (:data:`RUN_MARKER`), the resolved config as ``OUT/config.json`` (``jaxtrail reproduce
    --config OUT/config.json`` runs it again, into the folder that holds it), the stages, and
    ``OUT/stages.json`` (:func:`jaxtrail.contracts.write_stages`: every stage folder, and a
    dataset built in the run, relative to the run folder, so that a copied or moved run reads
    its own files).

    Raises:
      ValueError, FileNotFoundError: an ``OUT`` that is no run folder, or a stage's input
        that fails its check (e.g. a ``data.data_dir`` that holds no dataset), naming it;
        nothing is written.

    Returns:
      ``{"out": ..., "stages": {name: folder}, "data_dir": ..., "ran": [...], "skipped": [...],
      "config": {...}}``, the folders as paths to open from here (``OUT/<stage>-<key>``; the
      file records them relative to ``OUT``).
    """
    if not isinstance(cfg, RunConfig):
        raise ValueError(f"cfg: expected a jaxtrail.configs.RunConfig, got {type(cfg).__name__}")
    log = log or _log.info
    out = check_run_folder(cfg.out)
    # Check first, then write: every stage's key is computed (the data stage's reads and
    # checks the dataset it is given) before a byte of the run is written.
    table = [stage for stage in STAGES if _enabled(stage, cfg)]
    confs = {stage.name: stage_config(cfg, stage.name) for stage in table}
    out.mkdir(parents=True, exist_ok=True)
    if not (out / RUN_MARKER).is_file():
        io.write_json(out / RUN_MARKER, RUN_FORMAT)
    configs.save(cfg, out / CONFIG_FILE)
    with _compilation_cache(out / ".xla-cache"):
        return _reproduce(cfg, out, table, confs, log)


def is_run_folder(folder: str | Path) -> bool:
    """Whether ``folder`` is a jaxtrail run folder: it holds :data:`RUN_MARKER`, or (a run
    written before the marker) ``stages.json`` or a finished stage folder (``<stage>-<key>/DONE.json``)."""
    folder = Path(folder)
    try:
        if (folder / RUN_MARKER).is_file() or (folder / contracts.STAGES_FILE).is_file():
            return True
        return any(_is_stage_folder(child.name) and (child / DONE).is_file() for child in folder.iterdir())
    except OSError:  # a folder one may enter but not list (a shared parent): no run folder
        return False


def _is_stage_folder(name: str) -> bool:
    """``<stage>-<key>``: a stage's name and its :data:`KEY_DIGITS` hex digits (:meth:`Stages.folder`)."""
    stage, _, key = name.rpartition("-")
    return stage in STAGE_NAMES and len(key) == KEY_DIGITS and all(c in "0123456789abcdef" for c in key)


def check_run_folder(out: str | Path) -> Path:
    """``out`` as the folder a reproduction may write: one that does not exist yet, an empty
    one, or a run folder (:func:`is_run_folder`). Anything else is refused before a byte is
    written, so a reproduction never overwrites a user's own ``config.json``.

    Raises:
      ValueError: ``out`` empty, naming a file, or a folder holding files that is no run
        folder; the message names the folder (``out`` normalised: ``a/b/..`` is ``a``).
    """
    if not str(out).strip():
        raise ValueError("out: empty; name the run folder to write")
    folder = Path(os.path.normpath(os.fspath(out)))
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"out: {folder} is a file, not a folder; name a new or empty folder, or a run folder")
    if folder.is_dir() and any(folder.iterdir()) and not is_run_folder(folder):
        raise ValueError(f"out: {folder} holds files and is not a jaxtrail run folder (no {RUN_MARKER}, "
                         f"{contracts.STAGES_FILE} or finished stage folder); name a new or empty folder")
    return folder


def check_outside_runs(out: str | Path, what: str) -> Path:
    """``out`` as the folder of a command's own output (``jaxtrail drive``, ``sweep``,
    ``analyze``): not a run folder, nor its ``figures/`` or one of its stage folders, whose
    files the run's REPORT.md and stages.json stand for. A new folder beside or inside a run
    folder (``RUN/drives/zigzag``) is fine.

    Raises:
      ValueError: ``out`` would write over a run folder's own files, naming both.
    """
    folder = Path(os.path.realpath(os.fspath(out)))  # symlinks followed: where the files would land
    for candidate in (folder, *folder.parents):
        if candidate.is_dir() and is_run_folder(candidate):
            first = None if candidate == folder else folder.relative_to(candidate).parts[0]
            if first is None or first == "figures" or _is_stage_folder(first):
                where = "is" if first is None else f"is inside {first}/ of"
                raise ValueError(f"{what}: {folder} {where} the jaxtrail run folder {candidate}, whose own files "
                                 "it would overwrite; name a folder of its own (e.g. a new one inside the run)")
            break
    return folder


def _reproduce(cfg: RunConfig, out: Path, table: list, confs: dict, log: Callable[[str], None]) -> dict:
    from tqdm.auto import tqdm

    from jaxtrail.stages import Context

    stages = Stages(out, log=log)
    bar = tqdm(total=len(table), desc="reproduce", unit="stage", disable=not cfg.progress, position=0)
    keys: dict[str, Path] = {}  # each stage's folder, whose name is its key
    paths: dict[str, Path] = {}  # what the stages after it read (the data stage: the dataset)
    ctx = Context(log=log, cache={})
    try:
        for stage in table:
            module = stage.load()
            names = [*module.INPUTS, *(n for n in getattr(module, "OPTIONAL_INPUTS", ()) if n in keys)]
            missing = [n for n in module.INPUTS if n not in keys]
            if missing:
                raise ValueError(f"stage {stage.name}: reads {missing}, which this run does not have")
            conf = confs[stage.name]
            existing = module.existing(cfg) if hasattr(module, "existing") else None
            if existing is not None:  # a dataset read where it is: nothing to run
                keys[stage.name] = Path(f"{stage.name}-{_key(conf)}")
                paths[stage.name] = existing
                log(f"[{stage.name}] using {existing} (content {conf['content']['sha256']})")
            else:
                inputs = [keys[n] for n in names]
                folder = stages.folder(stage.name, conf, inputs)
                if hasattr(module, "stale") and (folder / DONE).is_file() and module.stale(cfg, folder):
                    (folder / DONE).unlink()
                given = {n: paths[n] for n in names}  # a stage reads only what it declares
                run = functools.partial(module.run, cfg, given, ctx=ctx, **stage.options)
                keys[stage.name] = stages.run(stage.name, conf, inputs, lambda f, run=run: run(f))
                paths[stage.name] = module.output(keys[stage.name]) if hasattr(module, "output") else keys[stage.name]
            bar.set_postfix_str(stage.name)
            bar.update(1)
    finally:
        bar.close()
        ctx.cache.clear()
    data_dir = paths["data"]
    summary = {"out": str(out), "stages": {k: str(v) for k, v in keys.items()}, "data_dir": str(data_dir),
               "ran": stages.ran, "skipped": stages.skipped, "config": cfg.to_dict()}
    # The file records the folders relative to the run folder (the dataset, where it lies outside
    # the run, absolute): a copied or moved run reads its own stages (contracts.run_stages).
    contracts.write_stages(out, {k: out / v.name for k, v in keys.items()}, data_dir, ran=stages.ran,
                           skipped=stages.skipped, config=cfg.to_dict())
    log(f"reproduce: {len(stages.ran)} stage(s) ran, {len(stages.skipped)} cached; report: {out / 'REPORT.md'}")
    return summary
