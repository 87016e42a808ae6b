"""``drive``, ``sweep`` and ``analyze`` never write over a run folder's own files."""

import json

import pytest

from jaxtrail import cli, pipeline


def _run_folder(root):
    (root / "fuse-0123456789ab").mkdir(parents=True)
    (root / "fuse-0123456789ab" / pipeline.DONE).write_text("{}")
    (root / "figures").mkdir()
    (root / pipeline.RUN_MARKER).write_text(json.dumps(pipeline.RUN_FORMAT))
    (root / "stages.json").write_text(json.dumps({"out": str(root), "stages": {"fuse": str(root / "fuse-0123456789ab")}}))
    return root


@pytest.mark.parametrize("command", [
    ["drive", "--run", "{run}"],
    ["sweep", "--run", "{run}", "--head", "svm", "--input", "decision", "--grid", "C=1"],
    ["analyze", "--predictions", "{run}/fuse-0123456789ab"],
])
@pytest.mark.parametrize("out, where", [("", "is the jaxtrail run folder"), ("figures", "is inside figures/ of"),
                                        ("fuse-0123456789ab", "is inside fuse-0123456789ab/ of")])
def test_an_out_over_a_run_folders_own_files_is_refused(tmp_path, capsys, command, out, where):
    run = _run_folder(tmp_path / "run")
    before = sorted(str(p) for p in run.rglob("*"))
    argv = [a.format(run=run) for a in command] + ["--out", str(run / out) if out else str(run)]
    assert cli.main(argv) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert f"{argv[0]} --out:" in err and where in err and "own files" in err, err
    assert sorted(str(p) for p in run.rglob("*")) == before


def test_a_new_folder_inside_a_run_is_fine(tmp_path):
    run = _run_folder(tmp_path / "run")
    assert pipeline.check_outside_runs(run / "drives" / "zigzag", "drive --out") == run / "drives" / "zigzag"
    assert pipeline.check_outside_runs(tmp_path / "elsewhere", "drive --out") == tmp_path / "elsewhere"


@pytest.mark.parametrize("argv", [
    ["sweep", "--features", "{tmp}/features", "--head", "svm", "--input", "decision", "--grid", "C=1"],
])
def test_a_command_refuses_a_folder_of_other_files_before_it_fits(tmp_path, capsys, argv):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    code = cli.main([a.format(tmp=tmp_path) for a in argv] + ["--out", str(mine)])
    err = " ".join(capsys.readouterr().err.split())
    assert code == 2 and "holds ['notes.txt'], which are not this command's output" in err, err
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]


def test_a_half_finished_run_is_not_read_as_one(tmp_path, capsys):
    """A reproduction of a new config that has not finished: its config.json is new, its
    stages.json (and stage folders) the earlier run's; sweep and drive used to mix them."""
    from jaxtrail import configs

    run = tmp_path / "run"
    run.mkdir()
    earlier = configs.replace(configs.quick(), {"out": str(run)})
    (run / "stages.json").write_text(json.dumps({"out": str(run), "stages": {"extract": str(run / "extract-x")},
                                                 "config": earlier.to_dict()}))
    configs.save(configs.replace(earlier, {"fusion.svm.C": 123.0}), run / "config.json")
    for argv in (["sweep", "--run", str(run), "--head", "svm", "--input", "decision", "--grid", "C=1"],
                 ["drive", "--run", str(run)]):
        assert cli.main(argv + ["--out", str(tmp_path / "out")]) == 2
        err = " ".join(capsys.readouterr().err.split())
        assert "config.json and stages.json describe different runs" in err and "reproduce --config" in err, err
    assert not (tmp_path / "out").exists()
    configs.save(earlier, run / "config.json")  # the finished run: read as before
    assert cli.main(["drive", "--run", str(run), "--out", str(tmp_path / "out")]) == 2
    assert "names no train_ground stage" in " ".join(capsys.readouterr().err.split())


def test_run_folders_are_told_by_their_stage_keys_and_unlistable_parents_are_no_runs(tmp_path, monkeypatch):
    run = _run_folder(tmp_path / "run")
    assert pipeline.check_outside_runs(run / "drive-zigzag", "drive --out") == run / "drive-zigzag"  # no stage key
    assert not pipeline.is_run_folder(tmp_path / "elsewhere-0123456789ab")
    link = tmp_path / "link"
    link.symlink_to(run / "figures")
    with pytest.raises(ValueError, match="is inside figures/ of"):
        pipeline.check_outside_runs(link, "drive --out")

    def unlistable(self):
        raise PermissionError(13, "Permission denied", str(self))

    shared = tmp_path / "shared"
    shared.mkdir()
    monkeypatch.setattr(type(shared), "iterdir", unlistable)
    assert not pipeline.is_run_folder(shared)
