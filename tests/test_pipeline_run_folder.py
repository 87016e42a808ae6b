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
