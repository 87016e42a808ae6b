"""``jaxtrail extract``: two trained classifiers over a dataset's splits, from the command line."""

import os

import pytest

from helpers import image_pairs, install_fake_data, train_tiny_runs
from jaxtrail import cli


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    return train_tiny_runs(tmp_path_factory.mktemp("runs"))


@pytest.mark.slow
def test_cli_extract(monkeypatch, tmp_path, runs, capsys):
    install_fake_data(monkeypatch, {"train": image_pairs(32, 0), "test": image_pairs(10, 4)})
    ground, aerial = runs
    features = tmp_path / "features"
    assert cli.main(["extract", "--ground", ground, "--aerial", aerial, "--data-dir", "DD",
                     "--out", str(features), "--compile-cache", "", "--no-progress"]) == 0
    assert sorted(os.listdir(features)) == ["meta.json", "test.npz", "train.npz"]
    assert f"wrote {features}" in capsys.readouterr().out
    # --splits picks them; a split asked for by name that the dataset lacks is named.
    assert cli.main(["extract", "--ground", ground, "--aerial", aerial, "--data-dir", "DD", "--out",
                     str(tmp_path / "only-test"), "--splits", "test", "--batch-size", "4", "--compile-cache", "",
                     "--no-progress"]) == 0
    assert sorted(os.listdir(tmp_path / "only-test")) == ["meta.json", "test.npz"]
    assert cli.main(["extract", "--ground", ground, "--aerial", aerial, "--data-dir", "DD", "--out",
                     str(tmp_path / "f"), "--splits", "fusion", "--compile-cache", ""]) == 2
    assert "no split 'fusion'" in capsys.readouterr().err


@pytest.mark.parametrize("flags, message", [(["--batch-size", "0"], "--batch-size: must be >= 1"),
                                            (["--splits", "validation"], "validation")])
def test_bad_options_are_parse_errors(tmp_path, capsys, flags, message):
    with pytest.raises(SystemExit) as stop:
        cli.main(["extract", "--ground", "g", "--aerial", "a", "--data-dir", "DD", "--out", str(tmp_path), *flags])
    assert stop.value.code == 2
    assert message in " ".join(capsys.readouterr().err.split())
