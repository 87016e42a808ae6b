"""`reproduce` checks first, then writes, and writes only into a run folder of its own."""

import json

import pytest

from jaxtrail import configs, pipeline


def _cfg(out, **overrides):
    return configs.replace(configs.quick(), {"out": str(out), "progress": False, **overrides})


def _files(root):
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_a_folder_that_is_no_run_folder_is_refused_and_left_as_it_was(tmp_path):
    victim = tmp_path / "victim"
    (victim / "sub").mkdir(parents=True)
    (victim / "config.json").write_text('{"mine": true}')
    before = _files(victim)
    for out in (victim, f"{victim}/sub/.."):  # the folder itself, and a path that normalises to it
        with pytest.raises(ValueError, match=r"victim holds files and is not a jaxtrail run folder"):
            pipeline.reproduce(_cfg(out))
    assert _files(victim) == before


def test_an_out_that_names_a_file_or_nothing_is_refused(tmp_path):
    target = tmp_path / "results.txt"
    target.write_text("keep")
    with pytest.raises(ValueError, match=r"results.txt is a file, not a folder"):
        pipeline.reproduce(_cfg(target))
    assert target.read_text() == "keep"
    with pytest.raises(ValueError, match=r"out: empty"):
        pipeline.check_run_folder("  ")


def test_new_empty_and_run_folders_are_accepted(tmp_path):
    assert pipeline.check_run_folder(tmp_path / "new") == tmp_path / "new"
    (tmp_path / "empty").mkdir()
    assert pipeline.check_run_folder(tmp_path / "empty") == tmp_path / "empty"
    marked = tmp_path / "marked"
    marked.mkdir()
    (marked / pipeline.RUN_MARKER).write_text(json.dumps(pipeline.RUN_FORMAT))
    (marked / "config.json").write_text("{}")
    assert pipeline.is_run_folder(marked)
    older = tmp_path / "older"  # a run written before the marker: a finished stage folder
    (older / "fuse-0123456789ab").mkdir(parents=True)
    (older / "fuse-0123456789ab" / pipeline.DONE).write_text("{}")
    assert pipeline.is_run_folder(older)
    (older / "fuse-0123456789ab" / pipeline.DONE).unlink()
    assert not pipeline.is_run_folder(older)  # an unfinished stage folder alone is no evidence


def test_a_failing_run_leaves_the_runs_config_as_it_was(tmp_path):
    """A bad input fails before config.json is replaced: the run folder still describes its run."""
    run = tmp_path / "run"
    run.mkdir()
    (run / pipeline.RUN_MARKER).write_text(json.dumps(pipeline.RUN_FORMAT))
    original = _cfg(run)
    configs.save(original, run / pipeline.CONFIG_FILE)
    before = _files(run)
    with pytest.raises((ValueError, FileNotFoundError), match="typo"):
        pipeline.reproduce(_cfg(run, **{"fusion.svm.C": 123.0, "data.data_dir": str(tmp_path / "typo")}))
    assert _files(run) == before
    assert configs.load(run / pipeline.CONFIG_FILE) == original

    fresh = tmp_path / "fresh"
    with pytest.raises((ValueError, FileNotFoundError), match="typo"):
        pipeline.reproduce(_cfg(fresh, **{"data.data_dir": str(tmp_path / "typo")}))
    assert not fresh.exists()  # nothing written outside a run that started


def test_the_run_folder_gets_an_xla_cache_only_where_the_process_has_none(tmp_path):
    import jax

    saved = jax.config.jax_compilation_cache_dir
    try:
        jax.config.update("jax_compilation_cache_dir", str(tmp_path / "own"))
        with pipeline._compilation_cache(tmp_path / "run" / ".xla-cache"):
            assert jax.config.jax_compilation_cache_dir == str(tmp_path / "own")
        assert not (tmp_path / "run").exists()
        jax.config.update("jax_compilation_cache_dir", None)
        with pipeline._compilation_cache(tmp_path / "run" / ".xla-cache"):
            assert jax.config.jax_compilation_cache_dir == str(tmp_path / "run" / ".xla-cache")
        assert jax.config.jax_compilation_cache_dir is None
    finally:
        jax.config.update("jax_compilation_cache_dir", saved)


def test_a_cached_stage_whose_file_changed_runs_again_and_readers_name_the_file(tmp_path):
    """64 flipped bytes or random values of the right shapes passed every reader's check: a
    finished stage records each file's size and SHA-256, and both the cache and the readers
    of a run verify them."""
    from jaxtrail import contracts

    stages, ran = pipeline.Stages(tmp_path / "run", log=lambda m: None), []

    def write(folder):
        ran.append(1)
        (folder / "heads.npz").write_bytes(b"fitted heads")
        (folder / "sub").mkdir(exist_ok=True)
        (folder / "sub" / "params.bin").write_bytes(b"weights")

    folder = stages.run("fuse", {"x": 1}, [], write)
    done = json.loads((folder / pipeline.DONE).read_text())
    assert sorted(done["files"]) == ["heads.npz", "sub/params.bin"] and done["files"]["heads.npz"]["size"] == 12
    assert stages.run("fuse", {"x": 1}, [], write) == folder and len(ran) == 1  # cached, verified
    (tmp_path / "run" / "stages.json").write_text(json.dumps({"out": str(tmp_path / "run"),
                                                              "stages": {"fuse": str(folder)}}))
    assert contracts.stage_folder(tmp_path / "run", "fuse") == str(folder)
    (folder / "sub" / "params.bin").write_bytes(b"weightz")  # same size, other bytes
    with pytest.raises(ValueError, match=r"params\.bin: changed since the stage wrote it"):
        contracts.stage_folder(tmp_path / "run", "fuse")
    assert stages.run("fuse", {"x": 1}, [], write) == folder and len(ran) == 2  # ran again, not served
    (folder / "heads.npz").unlink()
    with pytest.raises(ValueError, match=r"heads\.npz: missing; the stage wrote it"):
        contracts.stage_folder(tmp_path / "run", "fuse")


def _fake_stage_table(monkeypatch):
    """A two-stage table (a dataset built in the run, and a stage reading it) of modules made
    here: the pipeline's own loop, cache and writers, in a fraction of a second."""
    import sys
    import types

    data = types.ModuleType("jaxtrail.stages.fake_data")
    data.INPUTS, data.SECTIONS = (), ()
    data.config_key = lambda cfg: {"fake": 1}
    data.output = lambda folder: folder / "data"

    def build(cfg, inputs, out, ctx):
        (out / "data").mkdir(exist_ok=True)
        (out / "data" / "rows.txt").write_text("1 2 3")

    data.run = build
    fuse = types.ModuleType("jaxtrail.stages.fake_fuse")
    fuse.INPUTS, fuse.SECTIONS = ("data",), ("seed",)

    def fit(cfg, inputs, out, ctx):
        (out / "heads.txt").write_text((inputs["data"] / "rows.txt").read_text())

    fuse.run = fit
    for module in (data, fuse):
        monkeypatch.setitem(sys.modules, module.__name__, module)
    monkeypatch.setattr(pipeline, "STAGES", (pipeline.Stage("data", "fake_data"), pipeline.Stage("fuse", "fake_fuse")))


def test_a_moved_run_reads_its_own_stages_and_its_config_runs_into_it(tmp_path, monkeypatch):
    """stages.json and DONE.json held the folders as the run named them (absolute here): a copied
    run read the original's files, and ``--config COPY/config.json`` wrote into the original."""
    import shutil

    from jaxtrail import contracts
    from jaxtrail.cli import reproduce as reproduce_command

    _fake_stage_table(monkeypatch)
    original = tmp_path / "original"
    first = pipeline.reproduce(_cfg(original), log=lambda m: None)
    assert first["ran"] == ["data", "fuse"]
    recorded = json.loads((original / contracts.STAGES_FILE).read_text())
    assert recorded["format"] == contracts.STAGES_FORMAT
    fuse_name = recorded["stages"]["fuse"]
    assert fuse_name.startswith("fuse-") and recorded["data_dir"] == recorded["stages"]["data"] + "/data"
    done = json.loads((original / fuse_name / pipeline.DONE).read_text())
    assert done["inputs"] == [recorded["stages"]["data"]]  # the sibling folder's name
    # No absolute path of the run's own folders (the config's out, the folder the run was
    # written to, is the run's config as given).
    assert str(tmp_path) not in json.dumps({k: v for k, v in recorded.items() if k != "config"})
    assert str(tmp_path) not in json.dumps(done)

    copy = tmp_path / "copy"
    shutil.copytree(original, copy)
    original.rename(tmp_path / "gone")  # nothing of the run is left at its recorded place
    found = contracts.run_stages(copy)
    assert found["stages"]["fuse"] == str(copy / fuse_name) and found["data_dir"] == str(copy / recorded["data_dir"])
    assert contracts.stage_folder(copy, "fuse") == str(copy / fuse_name)

    # --config COPY/config.json runs into COPY (its recorded out names the old place), every stage cached.
    assert configs.load(copy / pipeline.CONFIG_FILE).out == str(original)
    cfg = reproduce_command.parse(["--config", str(copy / pipeline.CONFIG_FILE)])
    assert cfg.out == str(copy)
    again = pipeline.reproduce(cfg, log=lambda m: None)
    assert again["ran"] == [] and again["skipped"] == ["data", "fuse"]
    assert not original.exists() and configs.load(copy / pipeline.CONFIG_FILE).out == str(copy)
    elsewhere = reproduce_command.parse(["--config", str(copy / pipeline.CONFIG_FILE), "--out", str(tmp_path / "x")])
    assert elsewhere.out == str(tmp_path / "x")  # --out says otherwise
