"""``jaxtrail data build`` / ``jaxtrail data info`` end to end."""

from __future__ import annotations

import json
import shutil

import pytest

import jaxtrail.cli.data  # noqa: F401  (imported before a test fakes jaxtrail.world: its defaults read the real one)
import jaxtrail.data as data
from helpers import install_fake_world, make_folder_tree, make_idsia_tree, run_data_command


def test_cli_is_registered():
    from jaxtrail import cli

    assert "jaxtrail.cli.data" in cli.COMMAND_MODULES


def test_build_and_info_synthetic(tmp_path, monkeypatch, capsys):
    install_fake_world(monkeypatch)
    assert run_data_command(["data", "build", "--source", "synthetic", "--preset", "tiny", "--seed", "2",
                 "--data-dir", str(tmp_path)]) == 0
    assert "built" in capsys.readouterr().out
    assert run_data_command(["data", "info", "--data-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "synthetic_tiny" in out and "seed 2" in out
    assert any(line.split()[:2] == ["train", "10"] for line in out.splitlines())
    assert run_data_command(["data", "info", "--data-dir", str(tmp_path), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["splits"]["fusion"]["num_examples"] == 5
    with pytest.raises(FileExistsError):
        run_data_command(["data", "build", "--source", "synthetic", "--preset", "tiny",
              "--data-dir", str(tmp_path)])


def test_build_folder_from_the_command_line(tmp_path, capsys):
    tree = make_folder_tree(tmp_path / "pairs")
    assert run_data_command(["data", "build", "--source", "folder", "--manual-dir", str(tree),
                 "--data-dir", str(tmp_path / "dd"), "--image-size", "10", "12", "--compress"]) == 0
    assert data.load(tmp_path / "dd", "train")[0]["ground"].shape == (10, 12, 3)
    assert "folder" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        run_data_command(["data", "build", "--source", "idsia", "--test-runs", "--data-dir", "x"])


def test_cli_errors_are_reported_not_raised(tmp_path, capsys):
    from jaxtrail import cli

    assert cli.main(["data", "info", "--data-dir", str(tmp_path)]) == 2
    assert "no complete paired_trails dataset" in capsys.readouterr().err


def test_a_location_linked_from_elsewhere_builds_with_follow_external_links(tmp_path):
    tree = make_folder_tree(tmp_path / "pairs")
    shutil.move(tree / "test" / "lake", tmp_path / "lake")
    (tree / "test" / "lake").symlink_to(tmp_path / "lake")
    with pytest.raises(ValueError, match=r"test.lake: symlink leaves the source folder"):
        run_data_command(["data", "build", "--source", "folder", "--manual-dir", str(tree), "--data-dir",
                          str(tmp_path / "refused"), "--image-size", "4", "4"])
    assert run_data_command(["data", "build", "--source", "folder", "--manual-dir", str(tree), "--data-dir",
                             str(tmp_path / "cli"), "--image-size", "4", "4", "--follow-external-links"]) == 0
    assert data.info(tmp_path / "cli")["follow_external_links"] is True


def test_the_build_reports_skipped_stray_files(tmp_path, capsys):
    tree = make_folder_tree(tmp_path / "pairs")
    for name in ("train/park/ground/Thumbs.db", "train/park/.DS_Store", "test/lake/ground/._c1.jpg"):
        (tree / name).write_bytes(b"\x00junk")
    assert run_data_command(["data", "build", "--source", "folder", "--manual-dir", str(tree),
                             "--data-dir", str(tmp_path / "dd"), "--image-size", "4", "4"]) == 0
    out = capsys.readouterr().out
    assert "skipped 3 stray or loose file(s)" in out and "Thumbs.db" in out


def test_idsia_build_allows_missing_classes_from_the_command_line(tmp_path):
    root = make_idsia_tree(tmp_path / "idsia")
    for run in ("001", "002", "003"):
        shutil.rmtree(root / run / "videos" / "rc")
    with pytest.raises(ValueError, match=r"--allow-missing-classes"):
        run_data_command(["data", "build", "--source", "idsia", "--manual-dir", str(root), "--data-dir",
                          str(tmp_path / "dd"), "--image-size", "8", "8"])
    assert run_data_command(["data", "build", "--source", "idsia", "--manual-dir", str(root), "--data-dir",
                             str(tmp_path / "dd"), "--image-size", "8", "8", "--allow-missing-classes"]) == 0
    summary = data.info(tmp_path / "dd")
    assert summary["allow_missing_classes"] is True
    assert summary["splits"]["train"]["label_counts"] == {"ML": 0, "GS": 6, "MR": 6}


def test_idsia_runs_and_fusion_split_from_the_command_line(tmp_path, capsys):
    root = make_idsia_tree(tmp_path / "idsia", runs=("001", "002", "003", "004"))
    assert run_data_command(["data", "build", "--source", "idsia", "--manual-dir", str(root), "--data-dir",
                             str(tmp_path / "dd"), "--image-size", "8", "8", "--test-runs", "1",
                             "--fusion-runs", "004"]) == 0
    assert data.info(tmp_path / "dd")["runs"] == {"train": ["002", "003"], "test": ["001"], "fusion": ["004"]}
    with pytest.raises(SystemExit):  # the choices are data.SOURCES
        run_data_command(["data", "build", "--source", "tfds", "--data-dir", str(tmp_path / "x")])
    assert "tfds" in capsys.readouterr().err
