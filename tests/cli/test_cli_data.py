"""``jaxtrail data build`` / ``jaxtrail data info`` end to end."""

from __future__ import annotations

import json

import pytest

import jaxtrail.data as data
from helpers import install_fake_world, make_folder_tree, run_data_command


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
