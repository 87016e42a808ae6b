"""``jaxtrail reproduce``'s command line: every RunConfig field by its dotted path, --config, --estimate."""

import dataclasses

import pytest

from jaxtrail import configs, estimate
from jaxtrail.cli import reproduce


def dotted_fields(config, prefix=""):
    """Every leaf field of a nested config, as dotted paths."""
    paths = []
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        paths += dotted_fields(value, f"{prefix}{f.name}.") if dataclasses.is_dataclass(value) else [prefix + f.name]
    return paths


def test_command_line_sets_any_field_and_short_flags():
    cfg = reproduce.parse(["--fusion.svm.C", "100", "--classifier.train.epochs", "3", "--fusion.heads", "svm",
                           "dnn", "--no-progress", "--train-epochs", "2", "--world.sensor-noise", "0.1"])
    assert cfg.fusion.svm.C == 100.0 and cfg.fusion.heads == ("svm", "dnn") and not cfg.progress
    assert cfg.classifier.train.epochs == 2  # the later flag wins
    assert cfg.world.sensor_noise == 0.1 and cfg.out == "runs/quick"
    assert reproduce.parse(["--config", "paper"]).classifier.train.model.name == "alexnet"
    with pytest.raises(ValueError, match="neither a profile"):
        reproduce.parse(["--config", "nonsense"])


def test_a_run_restarts_from_its_config_json(tmp_path):
    cfg = configs.replace(configs.quick(), {"out": str(tmp_path / "run"), "fusion.seeds": 2, "fusion.svm.C": 9.0})
    configs.save(cfg, tmp_path / "config.json")
    assert reproduce.parse(["--config", str(tmp_path / "config.json")]) == cfg
    again = reproduce.parse(["--config", str(tmp_path / "config.json"), "--fusion.seeds", "3"])
    assert again == configs.replace(cfg, {"fusion.seeds": 3})


def test_help_lists_every_config_field(capsys):
    with pytest.raises(SystemExit):
        reproduce.parse(["--help"])
    text = capsys.readouterr().out
    paths = dotted_fields(configs.RunConfig())
    assert len(paths) > 80
    missing = [p for p in paths if "--" + p.replace("_", "-") not in text]
    assert not missing, missing
    assert "\u2500" not in text and "\x1b[" not in text  # plain text: no box drawing, no colour codes


def test_analysis_and_fold_fields_on_the_command_line():
    again = reproduce.parse(["--analysis.eq7-min-count", "2", "--analysis.theorem1-thresholds", "0.7", "0.8",
                             "--fusion.out-of-fold-folds", "3"])
    assert again.analysis.eq7_min_count == 2 and again.analysis.theorem1_thresholds == (0.7, 0.8)
    assert again.fusion.out_of_fold_folds == 3


def test_the_command_line_estimates_instead_of_running(monkeypatch, capsys):
    seen = {}

    def fake(cfg, **_):
        seen["cfg"] = cfg
        return "EST"

    monkeypatch.setattr(estimate, "estimate", fake)
    monkeypatch.setattr(estimate, "format_estimate", lambda est: f"formatted {est}")
    monkeypatch.setattr("jaxtrail.pipeline.reproduce", lambda cfg: pytest.fail("--estimate must not run the stages"))
    assert reproduce.main(["--config", "paper", "--estimate", "--classifier.train.epochs", "3"]) == 0
    assert seen["cfg"] == configs.replace(configs.paper_profile(), {"classifier.train.epochs": 3})
    assert "formatted EST" in capsys.readouterr().out
