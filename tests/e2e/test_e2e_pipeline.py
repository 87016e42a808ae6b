"""Smoke run of `jaxtrail reproduce` on a tiny world: every stage, caching, resume."""

import json
import os
import shutil
import stat

import pytest

from jaxtrail import configs, pipeline, world
from jaxtrail.report import inputs as report_inputs
from jaxtrail.stages.drive import fit_combos
from jaxtrail.stages import fuse as fuse_stage
from jaxtrail.stages.robustness import run_robustness

#: Compile- or render-bound: in the whole suite, not in the fast tier (pytest -m "not slow").
pytestmark = pytest.mark.slow

SMOKE = world.Preset(
    name="smoke",
    world=world.WorldConfig(image_size=(48, 48)),
    splits={"train": world.SplitSpec(6, 9, 2, 6), "fusion": world.SplitSpec(4, 9, 2, 6),
            "test": world.SplitSpec(3, 9, 2, 6)},
)


@pytest.fixture()
def smoke_preset(monkeypatch):
    monkeypatch.setitem(world.PRESETS, "smoke", SMOKE)


def _config(out):
    return configs.replace(configs.quick(), {
        "out": str(out), "progress": False, "data.preset": "smoke", "classifier.train.epochs": 1,
        "fusion.seeds": 2, "fusion.heads": ("svm", "dnn"), "fusion.dnn.max_epochs": 4, "latency.decisions": 6,
        "drive.courses": ("straight100",), "drive.episodes": 1, "drive.combos": ("svm_decision",),
        "drive.policies": ("ground", "gated", "grid"), "drive.threshold_grid": (0.5,)})


def test_reproduce_runs_caches_and_resumes(tmp_path, smoke_preset, monkeypatch):
    previous_umask = os.umask(0o022)  # outputs must be readable by others (0644 files, 0755 folders)
    try:
        _reproduce_runs_caches_and_resumes(tmp_path, monkeypatch)
    finally:
        os.umask(previous_umask)


def _unreadable(root) -> list[str]:
    bad = []
    for folder, dirs, files in os.walk(root):
        for name in files:
            mode = stat.S_IMODE(os.stat(os.path.join(folder, name)).st_mode)
            if mode & 0o044 != 0o044:
                bad.append(f"{os.path.join(folder, name)} {oct(mode)}")
        for name in dirs:
            mode = stat.S_IMODE(os.stat(os.path.join(folder, name)).st_mode)
            if mode & 0o055 != 0o055:
                bad.append(f"{os.path.join(folder, name)}/ {oct(mode)}")
    return bad


def _reproduce_runs_caches_and_resumes(tmp_path, monkeypatch):
    cfg = _config(tmp_path / "run")
    real_fuse = fuse_stage.run

    def crash(*args, **kwargs):
        raise KeyboardInterrupt("simulated interruption during the fuse stage")

    monkeypatch.setattr(fuse_stage, "run", crash)
    with pytest.raises(KeyboardInterrupt):
        pipeline.reproduce(cfg, log=lambda m: None)
    monkeypatch.setattr(fuse_stage, "run", real_fuse)

    resumed = pipeline.reproduce(cfg, log=lambda m: None)
    assert resumed["skipped"] == ["data", "train_ground", "train_aerial", "extract", "threshold"]
    assert resumed["ran"] == ["fuse", "latency", "analyze", "drive", "report"]

    out = tmp_path / "run"
    report = (out / "REPORT.md").read_text()
    results = json.loads((out / "results.json").read_text())
    assert "Table 3" in report and results
    for name in ("fig5_limited_view", "fig7_threshold_surface", "fig12_latency", "eq7_threshold_choice",
                 "samples_mosaic"):
        png = out / "figures" / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name

    # One eq. 7 threshold, chosen on the fusion split, everywhere: the latency run, the analysis, the report.
    stages = json.loads((out / "stages.json").read_text())["stages"]
    chosen = json.loads((out / stages["threshold"] / "threshold.json").read_text())
    assert not (out / stages["fuse"] / "threshold.json").exists()  # one writer: the threshold stage
    assert chosen["split"] == "fusion"
    assert json.loads((out / stages["latency"] / "summary.json").read_text())["threshold"] == chosen["threshold"]
    assert json.loads((out / stages["analyze"] / "threshold.json").read_text())["threshold"] == chosen["threshold"]
    assert results["threshold_choice"]["chosen"] == pytest.approx(chosen["threshold"])
    assert results["theorem2"]["source"] == "measured"
    latency_summary = json.loads((out / stages["latency"] / "summary.json").read_text())
    fig12 = json.loads((out / stages["latency"] / "latency.json").read_text())
    for kind, row in latency_summary["kinds"].items():
        always = next(r for r in fig12["runs"] if r["input"] == kind and not r["gated"])["latency_s"]
        assert row["l_f"] == pytest.approx(sum(always) / len(always))  # Theorem 2's l_f: the ungated mean
    assert results["theorem1"]["prediction"]  # Theorem 1 predicted from the fusion split

    # The closed loop: the run's own heads (the fuse stage's first seed) drive, and the report says so.
    drive = json.loads((out / stages["drive"] / "drive.json").read_text())
    assert drive["head_agreement"] == {"svm_decision": 1.0}
    course = drive["courses"]["straight100"]
    assert course["oracle"]["interventions"] == [0]
    assert [(r["policy"], r["latency"]) for r in course["rows"]] == [
        ("ground", "measured"), ("gated", "measured"), ("ground", "papers"), ("grid", "papers"), ("gated", "papers"),
        ("always", "papers")]
    assert [r["paired"]["reference"] for r in course["rows"]] == ["ground (measured)"] * 2 + ["ground (papers)"] * 4
    assert results["closed_loop"]["available"] and "## Closed loop" in report and "**What this shows.**" in report
    for name in ("trajectories_straight100.png", "drive_tradeoff.png", "episode.gif"):
        assert (out / "figures" / name).stat().st_size > 1000, name
    with pytest.raises(ValueError, match=r"has no head\(s\) \['softmax_decision'\]; it fitted"):
        fit_combos(str(out / stages["extract"]), str(out / stages["fuse"]), ["softmax_decision"], cfg.fusion, 0)

    # The resolved config is in the run folder, and the run restarts from it.
    assert configs.load(out / "config.json") == cfg
    # The report's run finder follows stages.json, not the newest folder that looks like a stage's.
    decoy = out / "zz-copy-of-fuse"
    shutil.copytree(out / stages["fuse"], decoy)
    assert report_inputs.find_run_paths(str(out)).predictions_dir == str(out / stages["fuse"])
    shutil.rmtree(decoy)

    # A finished run's robustness to world conditions: one grid render, both classifiers, the gate.
    robust = run_robustness(str(out), str(tmp_path / "robustness"), pairs=6,
                            knobs={"sensor_noise": [0.0, 0.3], "shadow_density": [0.0, 0.5]})
    assert [(r["sensor_noise"], r["shadow_density"]) for r in robust["rows"]] == [
        (0.0, 0.0), (0.0, 0.5), (pytest.approx(0.3), 0.0), (pytest.approx(0.3), 0.5)]
    assert all(0.0 <= r[k] <= 1.0 for r in robust["rows"] for k in ("ground", "aerial", "gated", "fusion_rate"))
    assert robust["threshold"] == chosen["threshold"]
    assert (tmp_path / "robustness" / "robustness.png").read_bytes()[:4] == b"\x89PNG"

    unreadable = [p for p in _unreadable(out) if "/.xla-cache" not in p]  # XLA's private cache aside
    assert not unreadable, unreadable[:10]

    import jax

    before = jax.config.jax_compilation_cache_dir  # the suite's own cache (tests/conftest.py), or None
    again = pipeline.reproduce(cfg, log=lambda m: None)
    assert again["ran"] == []
    # The run's XLA cache was used where the process had none (the suite's own cache, where it is
    # on, is kept: test_pipeline_run_folder), and the process's cache settings are as they were.
    assert (out / ".xla-cache").is_dir() == (not before)
    if not before:
        assert any((out / ".xla-cache").iterdir())
    assert jax.config.jax_compilation_cache_dir == before
    assert (out / "REPORT.md").read_text() == report

    # An analysis option reruns only the threshold stage and those after it, never the heads;
    # Theorem 1's extra rows rerun the analysis alone.
    smoothed = pipeline.reproduce(configs.replace(cfg, {"analysis.eq7_smoothing": 0.25}), log=lambda m: None)
    assert smoothed["ran"] == ["threshold", "latency", "analyze", "drive", "report"]
    assert "fuse" in smoothed["skipped"]
    rows = pipeline.reproduce(configs.replace(cfg, {"analysis.theorem1_thresholds": (0.7,)}), log=lambda m: None)
    assert rows["ran"] == ["analyze", "report"]
    assert pipeline.reproduce(cfg, log=lambda m: None)["ran"] == ["report"]  # the run's own report again

    # A deleted figure the report links is drawn again (the report stage reruns, nothing else).
    (out / "figures" / "fig7_threshold_surface.png").unlink()
    redrawn = pipeline.reproduce(cfg, log=lambda m: None)
    assert redrawn["ran"] == ["report"] and (out / "figures" / "fig7_threshold_surface.png").is_file()

    # More classifier seeds: the run's own classifiers and every stage they feed stay cached; the
    # seeds stage trains one more per robot, and the report gives both seeds' accuracies.
    seeded = pipeline.reproduce(configs.replace(cfg, {"classifier.seeds": 2}), log=lambda m: None)
    assert seeded["ran"] == ["seeds", "report"]
    payload = json.loads((out / seeded["stages"]["seeds"] / "seeds.json").read_text())
    assert payload["seeds"] == [0, 1] and len(payload["per_seed"]) == 2
    first = payload["per_seed"][0]
    meta = json.loads((out / stages["extract"] / "meta.json").read_text())["accuracies"]["test"]
    assert first["ground_accuracy"] == pytest.approx(meta["ground_accuracy"])  # the run's own, measured alike
    assert first["aerial_accuracy_limited_view"] == pytest.approx(meta["aerial_accuracy_limited_view"])
    seeded_results = json.loads((out / "results.json").read_text())["classifier_seeds"]
    assert seeded_results["available"] and seeded_results["seeds"] == [0, 1]
    assert "## Classifier seeds" in (out / "REPORT.md").read_text()
    # Back to one seed: the report stage is cached, but the run folder's report is the seeded
    # run's, so it is written again.
    assert pipeline.reproduce(cfg, log=lambda m: None)["ran"] == ["report"]
    assert (out / "REPORT.md").read_text() == report

    # Changed code is never served from the cache: every stage's key holds the source's hash.
    probe = pipeline.Stages(tmp_path / "keys", log=lambda m: None)
    ran = []
    first = probe.run("analyze", {"x": 1}, [out], ran.append)
    assert probe.run("analyze", {"x": 1}, [out], ran.append) == first and len(ran) == 1  # cached
    real_fingerprint = pipeline.code_fingerprint
    monkeypatch.setattr(pipeline, "code_fingerprint", lambda: "changed-" + real_fingerprint())
    assert probe.run("analyze", {"x": 1}, [out], ran.append) != first and len(ran) == 2  # rerun
    monkeypatch.setattr(pipeline, "code_fingerprint", real_fingerprint)
    assert len(pipeline.code_fingerprint()) == 16

    # The interrupted-and-resumed run gives the numbers of an uninterrupted one (latency is
    # wall-clock, so only the accuracy sections are compared). The interruption was in the fuse
    # stage: the stages before it ran once, uninterrupted, so the uninterrupted run starts from
    # copies of them and runs the fuse stage and all after it straight through.
    straight = tmp_path / "straight"
    straight.mkdir()
    for name in ("data", "train_ground", "train_aerial", "extract", "threshold"):
        folder = out / stages[name]  # stages.json names each stage's folder
        shutil.copytree(folder, straight / folder.name)
    straight_run = pipeline.reproduce(configs.replace(_config(straight), {"drive.enabled": False}), log=lambda m: None)
    assert straight_run["ran"][0] == "fuse" and "extract" in straight_run["skipped"]
    other = json.loads((straight / "results.json").read_text())
    for section in ("table3", "confusion", "limited_view", "threshold_surface", "theorem1"):
        assert other[section] == results[section], section

    _a_moved_run_drives_sweeps_and_runs_into_its_folder(tmp_path, out)


def _a_moved_run_drives_sweeps_and_runs_into_its_folder(tmp_path, out):
    """No file of the run names its own folders by an absolute path (stages.json's config
    gives the out it was written to), so a copy whose original is gone drives, sweeps and
    reproduces into itself (reading the original's files, or writing there, would fail)."""
    from jaxtrail import cli, contracts
    from jaxtrail.cli import reproduce as reproduce_command

    absolute = str(out).encode()
    named = [str(p.relative_to(out)) for p in out.rglob("*") if p.is_file() and ".xla-cache" not in p.parts
             and p.name not in ("config.json", "stages.json", "commit_success.txt")  # orbax's own notice
             and absolute in p.read_bytes()]
    assert not named, named
    recorded = json.loads((out / "stages.json").read_text())
    assert str(out) not in json.dumps({k: v for k, v in recorded.items() if k != "config"})

    moved = tmp_path / "moved"
    shutil.copytree(out, moved)
    out.rename(tmp_path / "gone")
    assert cli.main(["drive", "--run", str(moved), "--out", str(tmp_path / "drive-moved"), "--no-video"]) == 0
    assert json.loads((tmp_path / "drive-moved" / "drive.json").read_text())["head_agreement"] == {"svm_decision": 1.0}
    assert cli.main(["sweep", "--run", str(moved), "--head", "svm", "--input", "decision", "--grid", "C=1",
                     "--seeds", "1", "--out", str(tmp_path / "sweep-moved")]) == 0
    assert json.loads((tmp_path / "sweep-moved" / "summary.json").read_text())["members"] == 1
    cfg = reproduce_command.parse(["--config", str(moved / "config.json")])
    assert cfg.out == str(moved)
    assert pipeline.reproduce(cfg, log=lambda m: None)["ran"] == []  # every stage cached, in the copy
    assert not out.exists()
    assert contracts.run_stages(moved)["stages"]["fuse"].startswith(str(moved))
    # The extraction's meta.json records the dataset relative to the run: the report reads it in the copy.
    meta = report_inputs.load_inputs(report_inputs.find_run_paths(str(moved))).meta
    assert meta["data_dir"] == contracts.run_stages(moved)["data_dir"] and meta["data_dir"].startswith(str(moved))
