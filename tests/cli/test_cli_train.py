"""``jaxtrail train``: one classifier from the command line, its options by the classifier section's fields."""

import json

import pytest

from helpers import image_pairs, install_fake_data, tiny_train_config
from jaxtrail import cli, configs, contracts


@pytest.mark.slow
def test_cli_train(monkeypatch, tmp_path):
    install_fake_data(monkeypatch, {"train": image_pairs(32, 0), "test": image_pairs(10, 4)})
    monkeypatch.setitem(configs.PROFILES, "quick",
                        lambda: configs.replace(configs.quick(), {"classifier.train": tiny_train_config()}))
    out = tmp_path / "ground"
    argv = ["train", "--view", "ground", "--data-dir", "DD", "--out", str(out), "--seed", "1",
            "--compile-cache", "", "--no-progress"]
    assert cli.main(argv) == 0
    with open(out / contracts.CLASSIFIER_METRICS_FILE) as handle:
        assert len(json.load(handle)["epochs"]) == 1
    assert contracts.read_classifier_run(str(out))["view"] == "ground"
    with pytest.raises(SystemExit) as stop:  # tyro names the field and exits 2
        cli.main(["train", "--view", "aerial", "--data-dir", "DD", "--out", str(tmp_path / "x"),
                  "--learning-rate", "-1", "--compile-cache", ""])
    assert stop.value.code == 2
