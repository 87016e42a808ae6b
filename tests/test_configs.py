"""Nested run configs: profiles, dotted overrides, config.json round trips (the command line: tests/cli)."""

import json
import re
import subprocess
import sys

import numpy as np
import pytest

from jaxtrail import configs, pipeline, world


def test_profiles_round_trip_through_json(tmp_path):
    for name in configs.PROFILES:
        cfg = configs.profile(name)
        assert configs.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
        configs.save(cfg, tmp_path / f"{name}.json")
        assert configs.load(tmp_path / f"{name}.json") == cfg
    assert configs.quick().world == world.PRESETS["quick"].world
    assert configs.paper_profile().classifier.train.model.name == "alexnet"
    with pytest.raises(ValueError, match="unknown profile 'fast'"):
        configs.profile("fast")


def test_bad_config_files_are_named_by_field(tmp_path):
    values = configs.quick().to_dict()
    values["fusion"]["svm"]["c"] = 1.0
    path = tmp_path / "config.json"
    path.write_text(json.dumps(values))
    with pytest.raises(ValueError, match=r"config.json: fusion.svm: unknown field\(s\) \['c'\]"):
        configs.load(path)
    values = configs.quick().to_dict()
    values["fusion"]["seeds"] = "five"
    path.write_text(json.dumps(values))
    with pytest.raises(ValueError, match="fusion.seeds: expected int"):
        configs.load(path)
    values = configs.quick().to_dict()
    del values["drive"]  # a missing section
    del values["fusion"]["svm"]["tol"]  # a missing field (the first missing one in order is named)
    path.write_text(json.dumps(values))
    with pytest.raises(ValueError, match=r"config.json: config: missing field\(s\) \['drive'\]: a config file holds"):
        configs.load(path)
    values = configs.quick().to_dict()
    del values["fusion"]["svm"]["tol"]
    path.write_text(json.dumps(values))
    with pytest.raises(ValueError, match=r"fusion.svm: missing field\(s\) \['fusion.svm.tol'\].*--config quick"):
        configs.load(path)
    path.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        configs.load(path)
    with pytest.raises(FileNotFoundError, match="missing.json"):
        configs.load(tmp_path / "missing.json")


@pytest.mark.parametrize("field, value, message", [
    ("fusion.svm.C", float("nan"), "fusion.svm.C: must be a number > 0, got nan"),
    ("fusion.svm.C", -1.0, "fusion.svm.C: must be a number > 0, got -1.0"),
    ("fusion.svm.tol", -1.0, "fusion.svm.tol: must be a number > 0"),
    ("fusion.svm.max_iter", 10**12, "fusion.svm.max_iter: must be an integer >= 1 and <= 2147483647"),
    ("fusion.softmax.max_steps", 0, "fusion.softmax.max_steps: must be an integer >= 1"),
    ("fusion.dnn.transform_units", 0, "fusion.dnn.transform_units: must be an integer >= 1"),
    ("fusion.dnn.batch_size", -5, "fusion.dnn.batch_size: must be an integer >= 1"),
    ("fusion.dnn.learning_rate", float("inf"), "fusion.dnn.learning_rate: must be a number > 0"),
    ("classifier.learning_rate", float("nan"), "classifier.learning_rate: must be a number > 0"),
    ("classifier.learning_rate", -1.0, "classifier.learning_rate: must be a number > 0"),
    ("classifier.momentum", 5.0, "classifier.momentum: must be a number >= 0 and < 1, got 5.0"),
    ("classifier.lr_decay", 0.0, "classifier.lr_decay: must be a number > 0 and <= 1"),
    ("classifier.weight_decay", -1e-4, "classifier.weight_decay: must be a number >= 0"),
    ("seed", 10**23, "seed: must be an integer >= 0 and <= 4294967295"),
    ("seed", -1, "seed: must be an integer >= 0"),
    ("data.seed", -3, "data.seed: must be an integer >= 0"),
])
def test_out_of_range_values_are_named_with_their_range(tmp_path, field, value, message):
    """Each was a traceback, a late failure after training, or silently used; a config file is
    checked the same way."""
    with pytest.raises(ValueError, match=re.escape(message)):
        configs.replace(configs.quick(), {field: value})
    values = configs.quick().to_dict()
    section = values
    *parents, name = field.split(".")
    for part in parents:
        section = section[part]
    section[name] = value
    path = tmp_path / "config.json"
    path.write_text(json.dumps(values))
    with pytest.raises(ValueError, match=re.escape(message)):
        configs.load(path)


def test_replace_by_dotted_path_and_validation():
    cfg = configs.replace(configs.quick(), {"fusion.svm.C": 100.0, "classifier.train.epochs": 2}, seed=3)
    assert cfg.fusion.svm.C == 100.0 and cfg.classifier.train.epochs == 2 and cfg.seed == 3
    assert cfg.fusion.dnn == configs.quick().fusion.dnn
    with pytest.raises(ValueError, match="fusion.svm.cc: SVMConfig has no field 'cc'"):
        configs.replace(cfg, {"fusion.svm.cc": 1.0})
    with pytest.raises(ValueError, match="fusion.heads: unknown head"):
        configs.replace(cfg, {"fusion.heads": ("knn",)})
    with pytest.raises(ValueError, match="data_dir or manual_dir, not both"):
        configs.DataConfig(data_dir="a", manual_dir="b")
    with pytest.raises(ValueError, match="data.image_size"):
        configs.DataConfig(image_size=(0, 3))


def test_sections_build_each_head_with_its_options():
    fusion_cfg = configs.replace(configs.FusionConfig(), {"svm.C": 7.0, "dnn.max_epochs": 3, "softmax.l2": 0.5})
    heads = fusion_cfg.make_heads()
    assert sorted(heads) == ["dnn", "softmax", "svm"] and all(h.name == n for n, h in heads.items())
    hparams = fusion_cfg.hparams()
    assert float(hparams["svm"].C) == 7.0 and float(hparams["softmax"].l2) == 0.5
    assert fusion_cfg.dnn.config().max_epochs == 3
    # The defaults are jaxtrail.specs' (one home for each number), which the head modules read too.
    from jaxtrail.fusion import dnn, softmax, svm
    assert configs.SVMConfig().hparams() == svm.SVMHParams(**svm.DEFAULTS)
    assert configs.SoftmaxConfig().hparams() == softmax.SoftmaxHParams(**softmax.DEFAULTS)
    assert configs.DNNSection().config() == dnn.DNNConfig()


def test_each_stage_key_hashes_only_its_own_sections():
    base = configs.quick()
    names = [n for n in pipeline.STAGE_NAMES if n != "data"]

    def changed(change):
        other = configs.replace(base, change)
        return [n for n in names if pipeline.stage_config(base, n) != pipeline.stage_config(other, n)]

    # The latency stage times the fuse stage's stored heads: their options reach it through the
    # fuse stage's key, not its own.
    assert changed({"fusion.svm.C": 100.0}) == ["fuse"]
    assert changed({"fusion.softmax.l2": 0.1}) == ["fuse"]
    assert changed({"classifier.train.epochs": 2}) == ["train_ground", "train_aerial", "seeds"]
    assert changed({"classifier.seeds": 3}) == ["seeds"]  # the run's own classifiers stay cached
    # Eq. 7's options are the threshold stage's (and the analysis reads them): the heads never refit.
    assert changed({"analysis.eq7_smoothing": 1.0}) == ["threshold", "analyze"]
    assert changed({"analysis.eq7_min_count": 1}) == ["threshold", "analyze"]
    assert changed({"analysis.theorem1_thresholds": (0.7,)}) == ["analyze"]
    assert changed({"fusion.out_of_fold_folds": 2}) == ["fuse"]
    assert changed({"latency.decisions": 10}) == ["latency"]
    assert changed({"drive.episodes": 3, "drive.latency": "papers"}) == ["drive"]
    assert changed({"out": "elsewhere", "progress": False}) == []


def test_theorem1_eq7_and_fold_fields():
    from jaxtrail import analysis, theory

    cfg = configs.quick()
    # The defaults are the library's own (one home for each number).
    assert cfg.analysis.eq7_min_count == theory.EQ7_MIN_COUNT == 5
    assert cfg.analysis.theorem1_thresholds == analysis.THEOREM1_THRESHOLDS == (0.75, 0.85)
    assert cfg.fusion.out_of_fold_folds == configs.paper_profile().fusion.out_of_fold_folds == 5
    assert configs.AnalysisConfig(theorem1_thresholds=[0.7]).theorem1_thresholds == (0.7,)
    assert configs.AnalysisConfig(eq7_min_count=0).eq7_min_count == 0  # the interior rule, as 1
    for field, value, message in (("eq7_min_count", -1, "eq7_min_count: must be an integer >= 0"),
                                  ("eq7_min_count", 2.5, "eq7_min_count: must be an integer >= 0"),
                                  ("theorem1_thresholds", (0.5, 1.5), r"theorem1_thresholds: .* \[1.5\]")):
        with pytest.raises(ValueError, match=message):
            configs.AnalysisConfig(**{field: value})
    with pytest.raises(ValueError, match="out_of_fold_folds: must be >= 2"):
        configs.FusionConfig(out_of_fold_folds=1)
    # On the command line: tests/cli/test_cli_reproduce.py.


def test_run_config_defaults_are_the_quick_profile():
    assert configs.RunConfig() == configs.quick()
    assert configs.profile("quick") == configs.RunConfig()


def test_profiles_are_documented_changes_to_quick():
    quick, paper = configs.quick().to_dict(), configs.paper_profile().to_dict()
    assert paper["classifier"]["train"]["model"]["name"] == "alexnet"
    assert paper["classifier"]["learning_rate"] == 0.005 and paper["classifier"]["train"]["epochs"] == 90
    assert paper["fusion"] == quick["fusion"] and paper["analysis"] == quick["analysis"]
    smoke = configs.paper_smoke()
    assert smoke.classifier.train.model == configs.paper_profile().classifier.train.model
    assert not smoke.drive.enabled


def test_import_configs_loads_no_kernel():
    code = ("import sys, jaxtrail.configs as c; c.RunConfig(); c.paper_smoke(); "
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('jax', 'flax', 'optax', 'orbax') "
            "or m in ('jaxtrail.models', 'jaxtrail.train', 'jaxtrail.latency', 'jaxtrail.analysis') "
            "or m.startswith(('jaxtrail.fusion', 'jaxtrail.world.render', 'jaxtrail.drive'))); "
            "print(bad); sys.exit(bool(bad))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr


def test_numpy_numbers_pass_and_integer_fields_take_integers_only():
    from jaxtrail.checks import Range, check_range

    assert configs.replace(configs.quick(), {"seed": np.int64(3)}).seed == 3
    assert configs.replace(configs.quick(), {"fusion.svm.C": np.float32(5.0)}).fusion.svm.C == 5.0
    with pytest.raises(ValueError, match="seed: must be an integer"):
        configs.replace(configs.quick(), {"seed": 3.0})
    with pytest.raises(ValueError, match="x: must be an integer"):
        check_range(10**400, Range(0, 10, integer=True), "x")  # no OverflowError
    with pytest.raises(ValueError, match="x: must be a number"):
        check_range(np.bool_(True), Range(), "x")


def test_the_drive_sections_defaults_are_the_kernels_one_truth():
    """DriveConfig and the closed loop's NamedTuples read one set of defaults (jaxtrail.specs)."""
    from jaxtrail.drive.disturbances import Disturbances
    from jaxtrail.drive.env import Rules
    from jaxtrail.drive.robot import Controller, Station

    d = configs.DriveConfig()
    assert d.rules() == Rules()
    assert Controller(d.yaw_gain, d.speed_gain, d.min_speed, d.turn_slowdown, d.max_cycle_s) == Controller()
    assert Station(d.drone_back_m, d.drone_height_m, d.drone_time_constant_s, d.same_command) == Station()
    assert d.disturbances()._replace(rate_per_100m=0.0) == Disturbances()  # the kernel's default: none
