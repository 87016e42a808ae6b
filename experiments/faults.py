"""python experiments/faults.py --trials 10 [--kills-per-trial 1] [--seed 0] [--reference DIR] [--work DIR] [--keep] [-- REPRODUCE ARGS]
   python experiments/faults.py --command sweep|drive --run RUN [--trials 10] [--previous "ARGS"] [-- COMMAND ARGS]

A fault benchmark of ``jaxtrail reproduce`` (jaxtrail/pipeline.py: cached, resumable
stages that write ``<out>/<stage>-<key>/`` and ``DONE.json`` last). With no arguments after
``--`` it benchmarks the default, quick profile (CPU minutes a run); ``-- --train-epochs 1
--fusion-seeds 1`` (any ``jaxtrail reproduce`` options but ``--out``) gives a small run for
development.

1. A reference: one uninterrupted ``jaxtrail reproduce --out WORK/reference ARGS``, or an
   existing run folder reused with ``--reference DIR`` (made with the same ARGS and code:
   the stage folders' keys must match, which the comparison checks).
2. ``--trials`` times: a fresh reproduction in ``WORK/trial-NN`` as a subprocess in its
   own process group, killed with SIGKILL (``os.killpg``) ``--kills-per-trial`` times,
   each time rerun with the same command; the last run goes to completion. Each kill
   targets a stage, round-robin over the reference's stages (from a seeded start), so
   that kills land in every stage across trials: the run is killed at a uniform random
   instant inside that stage's span, i.e. when its ``[stage] running`` line appears plus
   ``U(0, 1)`` times the stage's ``seconds`` in the reference's ``DONE.json``. Where the
   kill really landed is read from the run's own log (and its folder), and printed.
3. The trial's ``results.json`` against the reference's, timings removed
   (:data:`TIMING_KEYS`, an exact list of key paths, made from a run's results.json and
   stage files: measured latencies and what is computed from them alone, stage and fit
   seconds), run folders written as ``<out>``; then every stage folder's outputs: JSON
   files with the same treatment, ``.npz`` arrays bitwise (features, predictions), the
   dataset and the final parameters bitwise as the arrays they decode to (their files'
   bytes differ between two uninterrupted runs: array_record shards, orbax metadata),
   other files bytewise, and the report's figures but the latency one bytewise. Not
   compared: the per-epoch training checkpoints (the final parameters are), hidden files
   (locks, build scratch) and REPORT.md (it prints timings).

``--command sweep`` or ``--command drive`` benchmarks those commands instead, which read a
finished reproduce folder (``--run``; default: a quick reproduction into ``WORK/run``) and
write their ``--out`` as a unit (``jaxtrail.io.output_unit``). A reference output (the
command's arguments after ``--``, default :data:`UNIT_COMMANDS`) and a different previous one
(``--previous``, default :data:`UNIT_PREVIOUS`) are made uninterrupted; then each trial runs
the reference command into a fresh folder (odd trials) or into a copy of the previous output
(even trials), SIGKILLs it at a uniform random instant of the reference's wall time, and
reads what the folder holds: the complete new output (identical to the reference, timings
aside: :func:`compare_unit`), the previous output intact (or moved aside, killed between the
two renames), nothing, or a mix; and the hidden scratch left beside it. A rerun must then
give the reference's output and leave no scratch. Prints the table and "N killed runs: ...
mixed: M"; exit status 0 when nothing was mixed and every rerun was identical.

Prints a table (trial; the stage each kill landed in, with seconds into it, and the
stage it aimed at where they differ; the kill time since that run started; the last
run's status and the stages each rerun ran, the rest being cached; identical yes/no and
the first difference: a key path of results.json, or ``outputs: <file>: <what>``) and
the line "N/M runs ended with results identical to the uninterrupted run (everything but
timings)"; a run counts as identical when its results.json and its stage outputs both
match. Exit status 0 when all are identical, 1 otherwise.

The reproductions run ``sys.executable -m jaxtrail`` with this checkout first on
PYTHONPATH (the code under test is the code next to this script). Everything lives under
``--work`` (default a temporary folder): a trial's folder is removed once it compared
identical, the rest at the end, unless ``--keep`` (a ``--reference`` given is never
touched). A trial costs about one reproduction plus the interrupted stage again, so the
default benchmark is about eleven quick reproductions.
"""

from __future__ import annotations

import argparse
import dataclasses
import fnmatch
import hashlib
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import zipfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]

# Key paths left out of the comparison, per file (a glob on the file's path relative to the
# run folder). A path is dotted keys with ``[]`` for any list element; ``*`` matches within
# a key. Every entry is a measured time (seconds unless said), a rate of one, or a value
# computed from measured times alone; accuracies, fusion rates, decisions and thresholds
# are all compared. Kept on purpose although their names say seconds: the modelled link's
# ``round_trip_s`` and ``transfer_s`` and the papers' published ``*_latency_s``: they do not
# depend on the clock, so they must match.
_THEOREM2_TIMING = [
    "l_g", "l_f", "l_extra",                     # measured ground / always-fusing / extra latency
    "papers_s", "reuse_s", "measured_s",         # Theorem 2's, the reuse decomposition's, the gated run's mean
    "papers_error_s", "reuse_error_s", "double_counted_s",
    "bound",                                     # 1 - l_g / l_f
    "condition_holds", "predicted_faster",       # mu < bound: a comparison of measured latencies
    "measured_faster", "follows",                # gated mean vs l_f; which prediction is nearer the mean
]
TIMING_KEYS: dict[str, list[str]] = {
    "results.json": [
        *(f"theorem2.rows[].{k}" for k in _THEOREM2_TIMING),
        "latency.series[].latency_s",            # the Fig. 12 run, per decision
        "latency.series[].mean_s", "latency.series[].median_s", "latency.series[].max_s",
        "latency.summary.feature_over_decision", "latency.summary.link_share_of_gap",
        "latency.summary.gated_over_always_decision", "latency.summary.gated_over_always_feature",
    ],
    "*/DONE.json": ["seconds"],                  # every stage's wall time
    "train_*/metrics.json": ["epochs[].seconds", "epochs[].images_per_second"],
    "fuse-*/manifest.json": ["combos[].fit_seconds", "combos[].fit_seconds_total", "combos[].compile_seconds"],
    "analyze-*/surface.json": ["combos[].fit_seconds", "combos[].fit_seconds_total", "combos[].compile_seconds"],
    "analyze-*/theorems.json": [f"theorem2.rows[].{k}" for k in _THEOREM2_TIMING],
    "latency-*/latency.json": ["ground_latency_s", "fusion_latency_s.*", "extra_latency_s.*", "runs[].latency_s"],
    "latency-*/latency_*.json": [
        "l_g", "aerial_s", "head_s", "l_extra", "l_f",
        "gated_mean", "ungated_mean", "theorem2_gated", "reuse_gated", "max_fusion_rate",
        "ground_seconds", "aerial_seconds", "head_seconds", "gated_latency", "ungated_latency",
    ],
    "latency-*/summary.json": [f"kinds.*.{k}" for k in ("l_g", "l_f", "l_extra", "gated_mean",
                                                       "theorem2_gated", "reuse_gated")],
}
# Names that look like timings, left in on purpose (see above).
KEPT_TIMING_NAMES = ("round_trip_s", "transfer_s", "ground_latency_s", "fusion_latency_s")
_TIMING_NAME = re.compile(r"time|second|latency|_s$|_ms$|_ms_", re.IGNORECASE)
# Files of the run folder compared bytewise besides the stage folders (fig12 plots timings).
FIGURES_SKIPPED = ("fig12_latency.png",)
# Parts of a stage folder not compared: orbax's per-epoch checkpoints (wall-clock metadata;
# the final parameters are compared) and hidden files (locks, an unfinished build's scratch).
SKIPPED_PARTS = ("checkpoints",)
_STAGE_LINE = re.compile(r"^\[(\w+)\] (running|done|cached)\b")


# --------------------------------------------------------------------------------------
# Comparison


def _path_matches(path: str, patterns) -> bool:
    return any(fnmatch.fnmatchcase(path, p) for p in patterns)


def timing_patterns(relative: str) -> list[str]:
    """The excluded key paths of the file at ``relative`` (a path under the run folder)."""
    return [p for glob, paths in TIMING_KEYS.items() if fnmatch.fnmatchcase(relative, glob) for p in paths]


def scrub(value, patterns, out_dir: str | None = None, path: str = ""):
    """``value`` with the keys at ``patterns`` removed and ``out_dir`` written ``<out>``."""
    if isinstance(value, dict):
        kept = {}
        for key, item in value.items():
            child = f"{path}.{key}" if path else str(key)
            if not _path_matches(child, patterns):
                kept[key] = scrub(item, patterns, out_dir, child)
        return kept
    if isinstance(value, list):
        return [scrub(item, patterns, out_dir, f"{path}[]") for item in value]
    if isinstance(value, str) and out_dir:
        return value.replace(out_dir, "<out>")
    return value


def first_difference(a, b, path: str = "") -> str | None:
    """The first key path (with list indices) where ``a`` and ``b`` differ, or ``None``."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in list(a) + [k for k in b if k not in a]:
            child = f"{path}.{key}" if path else str(key)
            if key not in a or key not in b:
                return f"{child} (only in {'reference' if key in a else 'trial'})"
            found = first_difference(a[key], b[key], child)
            if found:
                return found
        return None
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return f"{path} (length {len(a)} vs {len(b)})"
        for i, (x, y) in enumerate(zip(a, b)):
            found = first_difference(x, y, f"{path}[{i}]")
            if found:
                return found
        return None
    if type(a) is not type(b) or a != b:
        if isinstance(a, float) and isinstance(b, float) and a != a and b != b:
            return None  # NaN in both
        return f"{path} ({_short(a)} vs {_short(b)})"
    return None


def _short(value) -> str:
    text = json.dumps(value, default=str)
    return text if len(text) <= 40 else text[:37] + "..."


def unlisted_timing_keys(value, patterns, path: str = "") -> list[str]:
    """Key paths in ``value`` whose names look like timings but are neither excluded nor
    kept on purpose: a new timing field (compared, so it shows as a difference)."""
    found: list[str] = []
    if isinstance(value, dict):
        for key, item in value.items():
            child = f"{path}.{key}" if path else str(key)
            if _path_matches(child, patterns):
                continue
            if _TIMING_NAME.search(str(key)) and str(key) not in KEPT_TIMING_NAMES \
                    and not isinstance(item, (dict, list, str, bool)) and item is not None:
                found.append(child)
            found += unlisted_timing_keys(item, patterns, child)
    elif isinstance(value, list):
        for item in value:
            for p in unlisted_timing_keys(item, patterns, f"{path}[]"):
                if p not in found:
                    found.append(p)
    return found


def compare_json(reference: Path, trial: Path, relative: str) -> str | None:
    """First difference of two JSON files (timings removed, run folders as ``<out>``)."""
    patterns = timing_patterns(relative)
    ref_root, trial_root = _run_root(reference, relative), _run_root(trial, relative)
    a = scrub(json.loads(reference.read_text()), patterns, ref_root)
    b = scrub(json.loads(trial.read_text()), patterns, trial_root)
    return first_difference(a, b)


def _run_root(path: Path, relative: str) -> str:
    return str(path)[: -len(relative) - 1]


def compare_results(reference: Path, trial: Path) -> str | None:
    """First difference of two run folders' results.json (``None``: identical)."""
    if not (trial / "results.json").is_file():
        return "results.json missing"
    return compare_json(reference / "results.json", trial / "results.json", "results.json")


def compare_npz(reference: Path, trial: Path) -> str | None:
    """First array (name, shape, dtype or bits) where two ``.npz`` files differ."""
    try:
        with np.load(reference) as a, np.load(trial) as b:
            names = sorted(a.files)
            if names != sorted(b.files):
                return f"arrays {names} vs {sorted(b.files)}"
            for name in names:
                x, y = a[name], b[name]
                if x.shape != y.shape or x.dtype != y.dtype:
                    return f"{name} ({x.dtype}{list(x.shape)} vs {y.dtype}{list(y.shape)})"
                if x.dtype.hasobject:
                    if x.tolist() != y.tolist():
                        return f"{name} (values)"
                elif x.tobytes() != y.tobytes():
                    changed = int(np.sum(x.view(np.uint8).reshape(x.shape + (-1,)) !=
                                         y.view(np.uint8).reshape(y.shape + (-1,)))) if x.ndim else 1
                    return f"{name} (bits differ, {changed} byte(s))"
    except (OSError, ValueError, zipfile.BadZipFile) as err:
        return f"unreadable ({err})"
    return None


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _files(folder: Path) -> list[str]:
    """Relative paths of the compared files under ``folder`` (all but hidden ones and
    :data:`SKIPPED_PARTS`)."""
    found = []
    for root, dirs, files in os.walk(folder):
        dirs[:] = sorted(d for d in dirs if not d.startswith(".") and d not in SKIPPED_PARTS)
        found += [(Path(root) / f).relative_to(folder).as_posix() for f in sorted(files) if not f.startswith(".")]
    return sorted(found)


def _decoded(relative: str) -> tuple[str, str] | None:
    """``(kind, part)`` for a file compared by what it decodes to, not its bytes: a
    dataset's array_record shards (their bytes differ between two builds of the same
    examples) and orbax's final parameters (random file names, wall-clock metadata)."""
    parts = relative.split("/")
    if ".array_record-" in parts[-1] and len(parts) >= 4:
        return "data", "/".join(parts[:-1])  # <root>/<builder>/<config>/<version>/<shard>
    if "params" in parts[:-1]:
        return "params", "/".join(parts[: parts.index("params") + 1])
    return None


# Run with the code under test (see _child_env): for each (kind, folder) argument pair, the
# digests of what a dataset or a parameter checkpoint decodes to, {name: "dtype[shape]:sha256"}.
_DIGEST_CODE = r"""
import hashlib, json, sys
from pathlib import Path
import numpy as np
def digest(a):
    a = np.ascontiguousarray(a)
    return f"{a.dtype.str}{list(a.shape)}:" + hashlib.sha256(a.tobytes()).hexdigest()[:16]
found = {}
for kind, folder in zip(sys.argv[1::2], map(Path, sys.argv[2::2])):
    out = found[str(folder)] = {}
    if kind == "data":
        from jaxtrail import data
        root, config = folder.parents[2], folder.parent.name
        for split in sorted(data.info(root, config)["splits"]):
            for key, value in sorted(data.load_arrays(root, split, config=config).items()):
                out[f"{split}/{key}"] = digest(value)
    else:
        import jax
        from jaxtrail import contracts
        _, params = contracts.load_classifier(str(folder.parent))
        for path, leaf in jax.tree_util.tree_leaves_with_path(params):
            out[jax.tree_util.keystr(path)] = digest(leaf)
print(json.dumps(found))
"""
_DIGESTS: dict = {}  # folder -> digests (a reference's are read once)


def decoded_digests(parts: list[tuple[str, Path]]) -> dict:
    """``{folder: {name: digest}}`` of the arrays that datasets (kind "data", a version
    folder) and training runs' final parameters ("params", a ``params`` folder) hold; one
    subprocess for those not read before. Raises RuntimeError when one cannot be read."""
    todo = [(kind, str(folder)) for kind, folder in parts if str(folder) not in _DIGESTS]
    if todo:
        command = [sys.executable, "-c", _DIGEST_CODE, *(x for pair in todo for x in pair)]
        done = subprocess.run(command, env=_child_env(), capture_output=True, text=True)
        if done.returncode != 0:
            last = (done.stderr.strip().splitlines() or ["?"])[-1]
            raise RuntimeError(f"cannot decode {', '.join(f for _, f in todo)}: {last}")
        _DIGESTS.update(json.loads(done.stdout.strip().splitlines()[-1]))
    return {str(folder): _DIGESTS[str(folder)] for _, folder in parts}


def compare_file(reference: Path, trial: Path, relative: str) -> str | None:
    """First difference of one file: JSON as :func:`compare_json`, ``.npz`` arrays bitwise,
    anything else bytewise."""
    if relative.endswith(".json"):
        try:
            return compare_json(reference, trial, relative)
        except ValueError as err:
            return f"unreadable JSON ({err})"
    if relative.endswith(".npz"):
        return compare_npz(reference, trial)
    return None if _sha256(reference) == _sha256(trial) else "bytes differ"


def stage_folders(run: Path) -> list[str]:
    """The run's completed stage folders (``<stage>-<key>``), in the order they finished."""
    done = [p.parent for p in run.glob("*-*/DONE.json")]
    return [p.name for p in sorted(done, key=lambda p: (p / "DONE.json").stat().st_mtime)]


def compare_outputs(reference: Path, trial: Path) -> str | None:
    """First difference in the stage folders' outputs and the figures (``None``: identical)."""
    decoded = []  # (stage folder, part, kind): compared by what they decode to, last
    for name in stage_folders(reference):
        if not (trial / name / "DONE.json").is_file():
            stage = name.rsplit("-", 1)[0]
            others = [p.name for p in trial.glob(f"{stage}-*") if p.name != name]
            hint = f" (the trial has {', '.join(others)}: other config or code?)" if others else ""
            return f"{name} missing or unfinished{hint}"
        ref_files, trial_files = _files(reference / name), _files(trial / name)
        decoded += sorted({(name, d[1], d[0]) for d in map(_decoded, ref_files + trial_files) if d})
        ref_files, trial_files = ([f for f in files if not _decoded(f)] for files in (ref_files, trial_files))
        if ref_files != trial_files:
            extra = sorted(set(ref_files) ^ set(trial_files))
            return f"{name}: files differ ({', '.join(extra[:3])})"
        for relative in ref_files:
            found = compare_file(reference / name / relative, trial / name / relative, f"{name}/{relative}")
            if found:
                return f"{name}/{relative}: {found}"
    figures = reference / "figures"
    for relative in _files(figures) if figures.is_dir() else []:
        if Path(relative).name in FIGURES_SKIPPED:
            continue
        if not (trial / "figures" / relative).is_file():
            return f"figures/{relative} missing"
        if _sha256(figures / relative) != _sha256(trial / "figures" / relative):
            return f"figures/{relative}: bytes differ"
    if decoded:
        try:
            a = decoded_digests([(kind, reference / name / part) for name, part, kind in decoded])
            b = decoded_digests([(kind, trial / name / part) for name, part, kind in decoded])
        except RuntimeError as err:
            return str(err)
        for name, part, kind in decoded:
            found = first_difference(a[str(reference / name / part)], b[str(trial / name / part)])
            if found:
                return f"{name}/{part}: {found}"
    return None


# --------------------------------------------------------------------------------------
# Running and killing reproductions


def reproduce_command(out: Path, extra: list[str]) -> list[str]:
    return [sys.executable, "-m", "jaxtrail", "reproduce", "--out", str(out), *extra]


def _child_env() -> dict:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    if (REPO / "jaxtrail" / "__init__.py").is_file():
        env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    return env


@dataclasses.dataclass
class Attempt:
    """One run of the command: what it printed (with times since its start) and how it ended."""

    rc: int | None = None
    events: list = dataclasses.field(default_factory=list)  # (seconds, stage, "running"|"done"|"cached")
    target: str | None = None  # the stage a kill aimed at
    killed_at: float | None = None  # seconds since start
    landed: str | None = None  # where the kill landed
    into: float | None = None  # seconds into the landed stage
    timed_out: bool = False

    def ran(self) -> list[str]:
        return [s for _, s, what in self.events if what == "running"]


def run_attempt(command, log_path: Path, *, target: str | None = None, delay: float = 0.0,
                kill_at: float | None = None, timeout: float = 3600.0, echo: bool = False) -> Attempt:
    """Runs ``command`` in a new process group; with ``target``, SIGKILLs the group
    ``delay`` seconds after the ``[target] running`` line, with ``kill_at``, that many
    seconds after its start (never, when the run ends first)."""
    attempt = Attempt(target=target)
    started = threading.Event()
    with open(log_path, "ab") as log:
        log.write(f"$ {' '.join(command)}\n".encode())
        log.flush()
        begin = time.monotonic()
        # The stage lines are log messages (stderr); progress bars share the stream.
        proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True,
                                env=_child_env())

        def read():
            for raw in proc.stdout:
                now = time.monotonic() - begin
                log.write(raw)
                log.flush()
                # A log message written above a progress bar follows the bar's carriage returns.
                line = raw.decode(errors="replace").rstrip("\n").split("\r")[-1]
                if echo:
                    print(f"    {line}", flush=True)
                match = _STAGE_LINE.match(line)
                if match:
                    attempt.events.append((now, match.group(1), match.group(2)))
                    if match.group(1) == target and match.group(2) == "running":
                        started.set()

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        try:
            if target is not None:
                while not started.wait(0.05):
                    if proc.poll() is not None or time.monotonic() - begin > timeout:
                        break
                if started.is_set():
                    stage_start = next(t for t, s, w in attempt.events if s == target and w == "running")
                    kill_at = begin + stage_start + delay
                    while proc.poll() is None and time.monotonic() < kill_at:
                        time.sleep(min(0.01, max(0.0, kill_at - time.monotonic())))
                    if proc.poll() is None:
                        _kill(proc)
                        attempt.killed_at = time.monotonic() - begin
            elif kill_at is not None:
                while proc.poll() is None and time.monotonic() < begin + kill_at:
                    time.sleep(min(0.01, max(0.0, begin + kill_at - time.monotonic())))
                if proc.poll() is None:
                    _kill(proc)
                    attempt.killed_at = time.monotonic() - begin
            proc.wait(timeout=max(1.0, timeout - (time.monotonic() - begin)))
        except subprocess.TimeoutExpired:
            _kill(proc)
            proc.wait()
            attempt.timed_out = True
        except BaseException:
            _kill(proc)
            proc.wait()
            raise
        reader.join(timeout=10)
        attempt.rc = proc.returncode
        log.write(f"\n# exit {proc.returncode}{' (killed by faults.py)' if attempt.killed_at else ''}\n".encode())
    if attempt.killed_at is not None and target is not None:
        attempt.landed, attempt.into = landed(attempt.events, attempt.killed_at)
    return attempt


def _kill(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def landed(events, at: float) -> tuple[str, float]:
    """The stage running at ``at`` (seconds), from a run's stage lines, and seconds into it."""
    current, since, last_done = None, 0.0, None
    for t, stage, what in events:
        if t > at:
            break
        if what == "running":
            current, since = stage, t
        elif what in ("done", "cached"):
            current, last_done, since = None, stage, t
    if current:
        return current, at - since
    return (f"after {last_done}" if last_done else "startup"), at - since


def stage_spans(reference: Path) -> list[tuple[str, float]]:
    """``(stage, seconds)`` of the reference's stages, in the order they ran."""
    spans = []
    for name in stage_folders(reference):
        done = json.loads((reference / name / "DONE.json").read_text())
        spans.append((done.get("stage", name.rsplit("-", 1)[0]), float(done["seconds"])))
    return spans


def stage_done(run: Path, stage: str) -> bool:
    return any(run.glob(f"{stage}-*/DONE.json"))


@dataclasses.dataclass
class Trial:
    number: int
    attempts: list
    results: str | None = None  # first difference of results.json, None: identical
    outputs: str | None = None  # first difference of the stage outputs, None: identical

    @property
    def final(self) -> Attempt:
        return self.attempts[-1]

    @property
    def identical(self) -> bool:
        return self.final.rc == 0 and self.results is None and self.outputs is None


def run_trial(number: int, folder: Path, extra, spans, kills: int, rng: random.Random, counter: list,
              timeout: float, echo: bool) -> Trial:
    """A fresh reproduction into ``folder``, killed ``kills`` times, then rerun to the end."""
    command, log = reproduce_command(folder, extra), folder.with_suffix(".log")
    names = [s for s, _ in spans]
    attempts = []
    for _ in range(kills):
        pending = [i for i in range(len(names)) if not stage_done(folder, names[i])]
        if not pending:
            break
        # Round-robin over the stages; one already finished in this folder passes its turn on.
        index = next((counter[0] + k) % len(names) for k in range(len(names))
                     if (counter[0] + k) % len(names) in pending)
        counter[0] = index + 1
        stage, seconds = spans[index]
        attempt = run_attempt(command, log, target=stage, delay=rng.uniform(0.0, seconds), timeout=timeout,
                              echo=echo)
        if attempt.killed_at is not None and attempt.landed in names and stage_done(folder, attempt.landed):
            attempt.landed += " (DONE.json written)"  # killed between DONE.json and its log line
        attempts.append(attempt)
        if attempt.killed_at is None:
            break  # ended (or timed out) before the kill: nothing to rerun
    if not attempts or attempts[-1].killed_at is not None:
        attempts.append(run_attempt(command, log, timeout=timeout, echo=echo))
    return Trial(number, attempts)


# --------------------------------------------------------------------------------------
# Report


def _kill_cell(a: Attempt) -> str:
    if a.killed_at is None:
        return f"{a.target}: not killed (run ended first)" if a.target else "-"
    where = a.landed if a.landed.split(" ")[0] == a.target else f"{a.landed} (aimed {a.target})"
    return f"{where} +{a.into:.1f}s"


def _rerun_cell(trial: Trial) -> str:
    """The last run's status and, per rerun, the stages it ran (the others were cached)."""
    final = trial.final
    status = "timed out" if final.timed_out else "ok" if final.rc == 0 else f"exit {final.rc}"
    reruns = [",".join(_abbrev(s) for s in a.ran()) or "-" for a in trial.attempts[1:]]
    return f"{status}; reran {' / '.join(reruns)}" if reruns else f"{status}; no rerun"


def _abbrev(stage: str) -> str:
    return {"train_ground": "tg", "train_aerial": "ta"}.get(stage, stage[:3])


def _render_rows(rows: list[tuple]) -> str:
    """``rows`` (a header first) as a plain-text table: columns padded, a rule under the header."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = [" | ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    lines.insert(1, "-+-".join("-" * w for w in widths))
    return "\n".join(lines)


def _claim(folder: Path, created: list) -> Path:
    """``folder``, new, recorded in ``created`` (removed at the end unless --keep)."""
    if folder.exists():
        raise SystemExit(f"faults: {folder} exists; use a fresh --work")
    created.append(folder)
    return folder


def table(trials: list[Trial]) -> str:
    rows = [("trial", "stage killed", "kill time", "rerun", "identical", "first difference")]
    for t in trials:
        kills = [a for a in t.attempts if a.target]
        diff = t.results if t.results else (f"outputs: {t.outputs}" if t.outputs else "")
        if t.final.rc != 0 and not diff:
            diff = f"final run exit {t.final.rc}"
        rows.append((str(t.number), "; ".join(_kill_cell(a) for a in kills) or "-",
                     "; ".join(f"{a.killed_at:.1f}s" for a in kills if a.killed_at is not None) or "-",
                     _rerun_cell(t), "yes" if t.identical else "no", diff or "-"))
    return _render_rows(rows)


# --------------------------------------------------------------------------------------
# sweep and drive: each writes its --out as a unit (jaxtrail.io.output_unit)

#: The folder each command writes (its ``OUTPUT_FILES``: jaxtrail/stages/sweep.py and
#: jaxtrail/stages/drive.py), and the default arguments the benchmark gives it.
UNIT_COMMANDS = {
    "sweep": ["--head", "svm", "--input", "decision", "--grid", "C=1,10,100", "gamma=0.05,0.5", "--seeds", "2"],
    "drive": ["--drive.episodes", "1"],
}
#: The arguments of the previous output that every other trial starts over: another output
#: of the same command, which must differ from the reference's.
UNIT_PREVIOUS = {
    "sweep": ["--head", "svm", "--input", "decision", "--grid", "C=1,10", "gamma=0.05", "--seeds", "1"],
    "drive": ["--drive.episodes", "1", "--seed", "1"],
}
#: Key paths left out of the unit outputs' JSON (measured seconds only) and the timed
#: phrases of SWEEP.md (``... in one compiled call of 1.23 s (compile 4.5 s)``).
TIMING_KEYS.update({"summary.json": ["seconds", "compile_seconds"], "drive.json": ["*seconds"]})
_TIMED_TEXT = re.compile(rb"\d+(?:\.\d+)? s\b")


def unit_command(command: str, run: Path, out: Path, extra: list[str]) -> list[str]:
    return [sys.executable, "-m", "jaxtrail", command, "--run", str(run), "--out", str(out), *extra]


def compare_unit(reference: Path, trial: Path) -> str | None:
    """First difference of two output folders of one command (``None``: identical): the same
    files, JSON without its timings, ``.npz`` arrays bitwise, SWEEP.md without its timed
    phrases, anything else bytewise."""
    if not trial.is_dir():
        return "absent"
    ref_files, trial_files = _files(reference), _files(trial)
    if ref_files != trial_files:
        extra = sorted(set(ref_files) ^ set(trial_files))
        return f"files differ ({', '.join(extra[:3])})"
    for relative in ref_files:
        if relative.endswith(".md"):
            a, b = (_TIMED_TEXT.sub(b"<t> s", (root / relative).read_bytes()) for root in (reference, trial))
            found = None if a == b else "text differs (timings aside)"
        else:
            found = compare_file(reference / relative, trial / relative, relative)
        if found:
            return f"{relative}: {found}"
    return None


def leftovers(folder: Path) -> list[str]:
    """Hidden scratch or moved-aside folders of ``folder``'s output unit beside it."""
    return sorted(p.name for p in folder.parent.glob(f".{folder.name}-*"))


@dataclasses.dataclass
class UnitTrial:
    number: int
    seeded: bool  # the folder held a previous (different) output when the command started
    kill: Attempt
    state: str  # after the kill: "new" (identical to the reference), "previous", "absent" or "mixed"
    difference: str | None  # the first difference from the reference, for "mixed"
    left: list  # hidden scratch beside the folder after the kill
    rerun: Attempt
    rerun_difference: str | None  # None: the rerun's output is identical to the reference
    rerun_left: list

    @property
    def ok(self) -> bool:
        return self.state != "mixed" and self.rerun.rc == 0 and self.rerun_difference is None and not self.rerun_left


def unit_state(folder: Path, reference: Path, previous: Path | None) -> tuple[str, str | None]:
    """What a killed command left in ``folder``: its complete new output, the previous one
    intact, nothing (a fresh folder) or a mix (with the first difference from the reference)."""
    if not folder.exists():
        aside = [p / "previous" for p in folder.parent.glob(f".{folder.name}-old-*") if (p / "previous").is_dir()]
        if previous is not None and any(compare_unit(previous, p) is None for p in aside):
            return "previous (moved aside)", None  # killed between the two renames: the next run moves it back
        return "absent", None
    difference = compare_unit(reference, folder)
    if difference is None:
        return "new", None
    if previous is not None and compare_unit(previous, folder) is None:
        return "previous", None
    return "mixed", difference


def unit_table(trials: list[UnitTrial], span: float) -> str:
    rows = [("trial", "folder before", "kill at", "exit", "after the kill", "scratch left", "rerun", "first difference")]
    for t in trials:
        at = f"{t.kill.killed_at:.1f}s ({t.kill.killed_at / span:.0%})" if t.kill.killed_at is not None else "ended first"
        rerun = "identical" if t.rerun.rc == 0 and t.rerun_difference is None else \
            f"exit {t.rerun.rc}" if t.rerun.rc else "differs"
        if t.rerun_left:
            rerun += f" (left {len(t.rerun_left)})"
        rows.append((str(t.number), "previous output" if t.seeded else "none", at,
                     "killed" if t.kill.killed_at is not None else str(t.kill.rc), t.state, str(len(t.left)), rerun,
                     t.difference or t.rerun_difference or "-"))
    return _render_rows(rows)


def _unit_benchmark(args, extra, work: Path, created: list) -> int:
    """``--command sweep|drive``: kill the command at uniform random instants of its
    uninterrupted span, into fresh folders and into folders holding a previous output; the
    folder must then hold the complete new output, the previous one, or nothing; a rerun
    must give the uninterrupted output and leave no scratch behind."""
    command, extra = args.command, extra or UNIT_COMMANDS[args.command]
    if args.run:
        run = Path(args.run).resolve()
    else:
        run = work / "run"
        if not (run / "results.json").is_file():
            created.append(run)
            print(f"faults: no --run; a quick reproduction -> {run}", flush=True)
            attempt = run_attempt(reproduce_command(run, []), run.with_suffix(".log"), timeout=24 * 3600,
                                  echo=args.verbose)
            if attempt.rc != 0:
                raise SystemExit(f"faults: the reproduction failed (exit {attempt.rc}); see {run}.log")
    if not (run / "results.json").is_file():
        raise SystemExit(f"faults: {run} has no results.json (not a finished reproduce folder)")
    print(f"faults: {command} on {run}; arguments: {' '.join(extra)}")
    outputs = {}
    previous_args = args.previous.split() if args.previous else UNIT_PREVIOUS[command]
    for name, more in (("reference", extra), ("previous", previous_args)):
        folder = _claim(work / f"{command}-{name}", created)
        begin = time.monotonic()
        attempt = run_attempt(unit_command(command, run, folder, more), folder.with_suffix(".log"),
                              timeout=args.timeout or 24 * 3600, echo=args.verbose)
        if attempt.rc != 0:
            raise SystemExit(f"faults: the {name} {command} failed (exit {attempt.rc}); see {folder}.log")
        outputs[name] = (folder, time.monotonic() - begin)
    reference, span = outputs["reference"]
    previous = outputs["previous"][0]
    if compare_unit(reference, previous) is None:
        raise SystemExit(f"faults: the previous output ({' '.join(previous_args)}) equals the reference: "
                         "nothing to tell them apart by; give other --previous arguments")
    print(f"faults: uninterrupted {command}: {span:.1f} s (kills land uniformly in it)", flush=True)
    timeout = args.timeout or 3 * span + 300
    rng = random.Random(args.seed)
    trials = []
    for number in range(1, args.trials + 1):
        folder = _claim(work / f"{command}-trial-{number:02d}", created)
        seeded = number % 2 == 0  # every other trial starts over a previous output
        if seeded:
            shutil.copytree(previous, folder)
        line, log = unit_command(command, run, folder, extra), folder.with_suffix(".log")
        kill = run_attempt(line, log, kill_at=rng.uniform(0.0, span), timeout=timeout, echo=args.verbose)
        state, difference = unit_state(folder, reference, previous if seeded else None)
        left = leftovers(folder)
        rerun = run_attempt(line, log, timeout=timeout, echo=args.verbose)
        trial = UnitTrial(number, seeded, kill, state, difference, left, rerun,
                          compare_unit(reference, folder) if rerun.rc == 0 else f"rerun exit {rerun.rc}",
                          leftovers(folder))
        trials.append(trial)
        print(f"trial {number}: {'over a previous output' if seeded else 'fresh'}; "
              f"killed at {kill.killed_at if kill.killed_at is None else round(kill.killed_at, 1)} s; "
              f"after the kill: {state}{f' ({difference})' if difference else ''}, {len(left)} scratch; "
              f"rerun {'identical' if trial.rerun_difference is None else trial.rerun_difference}", flush=True)
        if not args.keep and trial.ok:
            shutil.rmtree(folder, ignore_errors=True)
    print()
    print(unit_table(trials, span))
    counts = {s: sum(t.state.split(" ")[0] == s for t in trials) for s in ("new", "previous", "absent", "mixed")}
    reruns = sum(t.rerun.rc == 0 and t.rerun_difference is None and not t.rerun_left for t in trials)
    killed = sum(t.kill.killed_at is not None for t in trials)
    print(f"{len(trials)} {command} runs ({killed} killed, the rest ended before their kill): {counts['new']} left the complete new output (identical to the "
          f"uninterrupted run, timings aside), {counts['previous']} the previous output intact, {counts['absent']} "
          f"nothing; mixed: {counts['mixed']}. Reruns identical to the uninterrupted run with no scratch left: "
          f"{reruns}/{len(trials)}")
    return 0 if counts["mixed"] == 0 and reruns == len(trials) else 1


# --------------------------------------------------------------------------------------


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra: list[str] = []
    if "--" in argv:
        cut = argv.index("--")
        argv, extra = argv[:cut], argv[cut + 1:]
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[1],
                                     usage="%(prog)s [options] [-- REPRODUCE ARGS]")
    parser.add_argument("--trials", type=int, default=10, help="interrupted reproductions (default 10)")
    parser.add_argument("--kills-per-trial", type=int, default=1, help="SIGKILLs before the run that finishes")
    parser.add_argument("--seed", type=int, default=0, help="kill stages' start and instants")
    parser.add_argument("--reference", default=None, help="an existing uninterrupted run folder (same ARGS)")
    parser.add_argument("--work", default=None, help="folder for the reference and trials (default: temporary)")
    parser.add_argument("--keep", action="store_true", help="keep the work folder, trials included")
    parser.add_argument("--timeout", type=float, default=None,
                        help="seconds a run may take (default 3 x the reference's stages + 300)")
    parser.add_argument("--verbose", action="store_true", help="echo the reproductions' output")
    parser.add_argument("--command", choices=("reproduce", *UNIT_COMMANDS), default="reproduce",
                        help="the command to kill (default reproduce); sweep and drive read --run and write "
                             "their --out as a unit: see the module docstring")
    parser.add_argument("--run", default=None,
                        help="sweep/drive: a finished reproduce folder to read (default: a quick one in WORK/run)")
    parser.add_argument("--previous", default=None,
                        help="sweep/drive: the arguments (one string) of the previous output that every other "
                             "trial starts over (default: UNIT_PREVIOUS)")
    args = parser.parse_args(argv)
    if any(a in ("--out", "--run") or a.startswith(("--out=", "--run=")) for a in extra):
        parser.error("--out (and --run) are set by faults.py; leave them out of the command's arguments")
    if args.trials < 1 or args.kills_per_trial < 1:
        parser.error("--trials and --kills-per-trial must be at least 1")

    temporary = args.work is None
    work = Path(tempfile.mkdtemp(prefix="jaxtrail-faults-") if temporary else args.work).resolve()
    work.mkdir(parents=True, exist_ok=True)
    created: list[Path] = []
    try:
        if args.command != "reproduce":
            return _unit_benchmark(args, extra, work, created)
        return _benchmark(args, extra, work, created)
    finally:
        if not args.keep:
            for path in created:
                shutil.rmtree(path, ignore_errors=True)
                path.with_suffix(".log").unlink(missing_ok=True)
            if temporary:
                shutil.rmtree(work, ignore_errors=True)
        else:
            print(f"kept {work}")


def _benchmark(args, extra, work: Path, created: list) -> int:
    print(f"faults: work folder {work}; reproduce arguments: {' '.join(extra) or '(quick profile defaults)'}")
    if args.reference:
        reference = Path(args.reference).resolve()
        if not (reference / "results.json").is_file():
            raise SystemExit(f"faults: {reference} has no results.json (not a finished run)")
        print(f"faults: reference {reference} (reused)")
    else:
        reference = work / "reference"
        if reference.exists():
            raise SystemExit(f"faults: {reference} exists; remove it or pass --reference {reference}")
        created.append(reference)
        print(f"faults: reference run -> {reference}", flush=True)
        begin = time.monotonic()
        attempt = run_attempt(reproduce_command(reference, extra), reference.with_suffix(".log"),
                              timeout=args.timeout or 24 * 3600, echo=args.verbose)
        if attempt.rc != 0 or not (reference / "results.json").is_file():
            raise SystemExit(f"faults: the reference run failed (exit {attempt.rc}); see {reference}.log")
        print(f"faults: reference done in {time.monotonic() - begin:.0f} s")
    spans = stage_spans(reference)
    if not spans:
        raise SystemExit(f"faults: no finished stage folders under {reference}")
    print("faults: stage spans in the reference: " + ", ".join(f"{s} {sec:.1f}s" for s, sec in spans))
    unlisted = unlisted_timing_keys(json.loads((reference / "results.json").read_text()),
                                    timing_patterns("results.json"))
    if unlisted:
        print(f"faults: warning: results.json keys named like timings but compared: {', '.join(unlisted)}")
    timeout = args.timeout or 3 * sum(sec for _, sec in spans) + 300
    rng = random.Random(args.seed)
    counter = [rng.randrange(len(spans))]
    trials = []
    for number in range(1, args.trials + 1):
        folder = _claim(work / f"trial-{number:02d}", created)
        trial = run_trial(number, folder, extra, spans, args.kills_per_trial, rng, counter, timeout, args.verbose)
        if trial.final.rc == 0:
            trial.results = compare_results(reference, folder)
            trial.outputs = compare_outputs(reference, folder)
        trials.append(trial)
        print(f"trial {number}: killed {'; '.join(_kill_cell(a) for a in trial.attempts if a.target)}; "
              f"{_rerun_cell(trial)}; identical {'yes' if trial.identical else 'no'}"
              f"{'' if trial.identical else ' (' + (trial.results or trial.outputs or 'run failed') + ')'}",
              flush=True)
        if not args.keep and trial.identical:
            shutil.rmtree(folder, ignore_errors=True)
    print()
    print(table(trials))
    same = sum(t.identical for t in trials)
    print(f"{same}/{len(trials)} runs ended with results identical to the uninterrupted run "
          f"(everything but timings)")
    return 0 if same == len(trials) else 1


if __name__ == "__main__":
    sys.exit(main())
