"""The files between stages (jaxtrail.contracts): each round-trips through its writer and its
one reader, and a malformed file is rejected with an error naming the file and the field."""

import json
import os
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtrail import analysis, contracts, fusion, io
from jaxtrail.stages import fuse


def _split(n=40, seed=0, width=5):
    rng = np.random.default_rng(seed)
    probs = rng.dirichlet(np.ones(3), n).astype(np.float32)
    return {
        "ground_probs": probs, "aerial_probs": rng.dirichlet(np.ones(3), n).astype(np.float32),
        "ground_confidence": probs.max(1), "ground_features": rng.random((n, width), dtype=np.float32),
        "aerial_features": rng.random((n, width), dtype=np.float32),
        "label": rng.integers(0, 3, n).astype(np.int32), "location": (np.arange(n) // 5).astype(np.int32),
        "limited_view": np.zeros(n, bool), "index": np.arange(n, dtype=np.int32),
    }


def test_features_round_trip_and_the_fit_split_rule(tmp_path):
    split = _split()
    np.savez(tmp_path / "train.npz", **split)
    assert contracts.fit_split(tmp_path) == "train"  # no fusion split: the heads train on train
    np.savez(tmp_path / "fusion.npz", **_split(seed=1))
    assert contracts.fit_split(tmp_path) == "fusion"
    name, arrays = contracts.read_fit_split(tmp_path)
    assert name == "fusion" and set(arrays) == set(contracts.FEATURE_KEYS)
    for key, value in contracts.read_features(tmp_path, "train").items():
        np.testing.assert_array_equal(value, split[key])


@pytest.mark.parametrize("change, field", [
    (lambda s: s.pop("aerial_features"), "aerial_features"),
    (lambda s: s["label"].__setitem__(0, 7), "label"),
    (lambda s: s["ground_features"].__setitem__((0, 0), np.nan), "ground_features"),
    (lambda s: s.__setitem__("index", s["index"][:-1]), "index"),
    (lambda s: s.__setitem__("ground_probs", s["ground_probs"][:, :2]), "ground_probs"),
])
def test_a_malformed_features_split_names_the_file_and_field(tmp_path, change, field):
    split = _split()
    change(split)
    np.savez(tmp_path / "test.npz", **split)
    with pytest.raises(ValueError, match=rf"test\.npz.*{field}"):
        contracts.read_features(tmp_path, "test")
    with pytest.raises(FileNotFoundError, match="fusion.npz"):
        contracts.read_features(tmp_path, "fusion")


def test_threshold_round_trips_and_rejects_a_bad_value(tmp_path):
    choice = analysis.choose_threshold(_split(), "fusion")
    path = contracts.write_threshold(tmp_path, choice)
    assert contracts.read_threshold(tmp_path) == json.loads(json.dumps(choice))
    assert contracts.read_threshold(path)["threshold"] == choice["threshold"]  # the file itself, too
    for bad, field in (({**choice, "threshold": 1.5}, "'threshold'"), ({**choice, "threshold": "0.8"}, "'threshold'"),
                       ({**choice, "split": None}, "'split'"), ({**choice, "thresholds": "all"}, "'thresholds'")):
        io.write_json(tmp_path / "threshold.json", bad)
        with pytest.raises(ValueError, match=rf"threshold\.json: {field}"):
            contracts.read_threshold(tmp_path)
        with pytest.raises(ValueError, match=field):
            contracts.write_threshold(tmp_path / "other", bad)  # the writer checks it as the reader does
    (tmp_path / "threshold.json").write_text("{")
    with pytest.raises(ValueError, match="threshold.json"):
        contracts.read_threshold(tmp_path)
    with pytest.raises(FileNotFoundError, match="threshold stage"):
        contracts.read_threshold(tmp_path / "missing")


def _results(n):
    params = {"w": np.ones((6, 3), np.float32), "b": np.zeros(3, np.float32)}
    scores = np.full((2, n, 3), 1 / 3, np.float32)
    return [types.SimpleNamespace(name="softmax_decision", head="softmax", input="decision", input_values=6,
                                  scores=scores, pred=np.zeros((2, n), np.int32), params=params, fit_seconds=1.0,
                                  compile_seconds=0.5, shared_fit=False, convergence={}, train_accuracy=[0.5, 0.5])]


def test_predictions_round_trip_and_a_malformed_manifest_is_named(tmp_path):
    test = _split(n=12)
    fuse.write_predictions(str(tmp_path), _results(12), test, {"train_split": "fusion"})
    arrays, manifest = contracts.read_predictions(tmp_path)
    assert manifest["train_split"] == "fusion" and manifest["combos"][0]["name"] == "softmax_decision"
    combos = contracts.prediction_combos(arrays, manifest)
    assert combos[0]["pred"].shape == (2, 12)
    np.testing.assert_array_equal(arrays["label"], test["label"])
    io.write_json(tmp_path / "manifest.json", {"combos": [{"head": "svm"}]})
    with pytest.raises(ValueError, match=r"manifest\.json: 'combos'\[0\]"):
        contracts.read_manifest(tmp_path)
    io.write_json(tmp_path / "manifest.json", {})  # no combos at all: named, not a KeyError later
    with pytest.raises(ValueError, match=r"manifest\.json: expected an object with a 'combos' list"):
        contracts.read_manifest(tmp_path)
    io.write_json(tmp_path / "manifest.json", {"combos": {"name": "x"}})
    with pytest.raises(ValueError, match=r"manifest\.json: expected an object with a 'combos' list"):
        contracts.read_predictions(tmp_path)
    with pytest.raises(FileNotFoundError, match="test.npz"):
        contracts.read_predictions(tmp_path / "missing")
    assert contracts.read_fusion_split(tmp_path) is None  # none written
    np.savez(tmp_path / "fusion.npz", oof__x=np.zeros(3, np.int32))
    with pytest.raises(ValueError, match=r"fusion\.npz: missing key 'label'"):
        contracts.read_fusion_split(tmp_path)


def test_heads_round_trip_through_their_structure_and_a_wrong_leaf_is_named(tmp_path):
    split = _split()
    head = fusion.make("softmax")
    inputs = fusion.select_inputs(split, "decision")
    params = jax.device_get(jax.jit(head.fit)(jax.random.key(0), inputs, jnp.asarray(split["label"])))
    np.savez(tmp_path / contracts.HEADS_FILE, **contracts.head_arrays("softmax_decision", params))
    stored, where = contracts.read_heads(tmp_path)
    again = contracts.stored_head(stored, where, "softmax_decision", head, None, split, jax.random.key(1))
    for a, b in zip(jax.tree.leaves(again), jax.tree.leaves(params)):
        np.testing.assert_array_equal(a, b)
    wrong = dict(stored)
    wrong["softmax_decision__0"] = np.zeros((2, 2), np.float32)
    with pytest.raises(ValueError, match=r"heads\.npz: 'softmax_decision__0' is float32\[2, 2\]"):
        contracts.stored_head(wrong, where, "softmax_decision", head, None, split, jax.random.key(1))
    with pytest.raises(ValueError, match="missing 'svm_decision__0'"):
        contracts.stored_head(stored, where, "svm_decision", fusion.make("svm"), None, split, jax.random.key(1))
    with pytest.raises(FileNotFoundError, match="heads.npz"):
        contracts.read_heads(tmp_path / "missing")


def test_latency_summary_is_checked_term_by_term(tmp_path):
    kind = {"l_g": 0.002, "l_extra": 0.003, "l_f": 0.005, "mu": 0.2, "gated_mean": 0.0026, "head": "svm"}
    summary = {"threshold": 0.8, "threshold_split": "fusion", "decisions": 10, "kinds": {"decision": kind}}
    io.write_json(tmp_path / "summary.json", summary)
    assert contracts.read_latency_summary(tmp_path) == summary
    assert contracts.read_latency_summary(tmp_path / "summary.json") == summary
    for bad, field in (({**kind, "l_f": None}, "kinds.decision.l_f"), ({**kind, "mu": 1.5}, "kinds.decision.mu"),
                       ({**kind, "l_g": True}, "kinds.decision.l_g")):
        io.write_json(tmp_path / "summary.json", {**summary, "kinds": {"decision": bad}})
        with pytest.raises(ValueError, match=rf"summary\.json: {field}"):
            contracts.read_latency_summary(tmp_path)
    for empty in ({"kinds": []}, {"kinds": {}}):  # a latency stage that timed nothing is no summary
        io.write_json(tmp_path / "summary.json", empty)
        with pytest.raises(ValueError, match=r"summary\.json: expected an object with a non-empty 'kinds'"):
            contracts.read_latency_summary(tmp_path)


def test_drive_and_seeds_files_name_a_missing_field(tmp_path):
    io.write_json(tmp_path / contracts.DRIVE_FILE, {"format": "jaxtrail.drive/3", "courses": {}})
    assert contracts.read_drive(tmp_path)["courses"] == {}
    io.write_json(tmp_path / contracts.DRIVE_FILE, {"format": "jaxtrail.drive/3"})
    with pytest.raises(ValueError, match=r"drive\.json: missing field\(s\) \['courses'\]"):
        contracts.read_drive(tmp_path)
    io.write_json(tmp_path / contracts.SEEDS_FILE, {"seeds": [0], "per_seed": []})
    with pytest.raises(ValueError, match=r"seeds\.json: missing field\(s\) \['spread'\]"):
        contracts.read_seeds(tmp_path)
    with pytest.raises(FileNotFoundError, match="drive.json"):
        contracts.read_drive(tmp_path / "missing")


def test_each_file_has_one_reader():
    """No module but jaxtrail.contracts names a contract file's reader inline: every stage,
    report section and command reads them through the contracts module."""
    from pathlib import Path

    root = Path(contracts.__file__).resolve().parent
    inline = []
    for path in sorted(root.rglob("*.py")):
        if path.name == "contracts.py":
            continue
        text = path.read_text()
        for needle in ('"threshold.json")', "'threshold.json')", '"summary.json")', '"heads.npz")',
                       '"manifest.json")', '"drive.json")', '"seeds.json")', "load_split("):
            if needle in text and ("read_json(" in text or "read_npz(" in text or "load_split(" in text):
                for number, line in enumerate(text.splitlines(), 1):
                    if needle in line and ("read" in line or "load" in line):
                        inline.append(f"{path.relative_to(root)}:{number}: {line.strip()}")
    assert not inline, "\n".join(inline)


def test_non_finite_heads_are_named_at_the_reader(tmp_path):
    """A heads.npz with a NaN (right shapes) drove to rc 0 with 0.0 interventions per 100 m."""
    np.savez(tmp_path / contracts.HEADS_FILE, svm_decision__0=np.array([[1.0, np.nan]], np.float32),
             calibration__svm_decision=np.float32(2.0))
    with pytest.raises(ValueError, match=r"heads\.npz: 'svm_decision__0' holds NaN or inf"):
        contracts.read_heads(tmp_path)


def test_stages_json_records_the_runs_folders_relative_to_it(tmp_path):
    """A copied run read the original's stage folders (stages.json held the paths the run
    named): ``drive --run COPY`` then read the original's heads. The file records each stage
    folder, and a dataset built in the run, relative to the run folder; a dataset outside it
    (``--data.data-dir``) absolute, read where it is."""
    import shutil

    run, data = tmp_path / "run", tmp_path / "my-data"
    (run / "fuse-0123456789ab").mkdir(parents=True)
    (run / "data-0123456789ab" / "data").mkdir(parents=True)
    data.mkdir()
    stages = {"fuse": run / "fuse-0123456789ab", "data": run / "data-0123456789ab"}
    record = contracts.write_stages(run, stages, run / "data-0123456789ab" / "data", ran=["fuse"], skipped=[])
    assert json.loads((run / contracts.STAGES_FILE).read_text()) == record
    assert record["stages"] == {"fuse": "fuse-0123456789ab", "data": "data-0123456789ab"}
    assert record["data_dir"] == "data-0123456789ab/data" and record["format"] == contracts.STAGES_FORMAT
    copy = tmp_path / "copy"
    shutil.copytree(run, copy)
    shutil.rmtree(run)
    found = contracts.run_stages(copy)
    assert found["stages"] == {"fuse": str(copy / "fuse-0123456789ab"), "data": str(copy / "data-0123456789ab")}
    assert found["data_dir"] == str(copy / "data-0123456789ab" / "data")
    # A dataset outside the run, named relative to the working folder: recorded absolute.
    contracts.write_stages(copy, {"fuse": copy / "fuse-0123456789ab"}, os.path.relpath(data))
    assert json.loads((copy / contracts.STAGES_FILE).read_text())["data_dir"] == str(data)
    assert contracts.run_stages(copy)["data_dir"] == str(data)
    assert contracts.run_relative(copy, copy) == "." and contracts.in_run(".", copy) == str(copy)


def test_an_old_stages_json_with_absolute_paths_is_read_and_warned_about(tmp_path, caplog):
    """A run written before stages.json recorded relative paths: folders inside the recorded
    out are read under the folder given, one outside it (a dataset) where it was; a warning
    names the file, once."""
    import logging
    import shutil

    original, data = tmp_path / "original", tmp_path / "my-data"
    (original / "fuse-0123456789ab").mkdir(parents=True)
    (original / "data-0123456789ab" / "data").mkdir(parents=True)
    data.mkdir()
    record = {"out": str(original), "stages": {"fuse": str(original / "fuse-0123456789ab"),
                                               "data": str(original / "data-0123456789ab")},
              "data_dir": str(data)}
    (original / contracts.STAGES_FILE).write_text(json.dumps(record))
    copy = tmp_path / "copy"
    shutil.copytree(original, copy)
    with caplog.at_level(logging.WARNING, logger="jaxtrail.contracts"):
        found = contracts.run_stages(copy)
        contracts.run_stages(copy)
    assert found["stages"] == {"fuse": str(copy / "fuse-0123456789ab"), "data": str(copy / "data-0123456789ab")}
    assert found["data_dir"] == str(data)  # outside the run: where it was recorded
    warned = [r.getMessage() for r in caplog.records if r.name == "jaxtrail.contracts"]
    assert len(warned) == 1 and str(copy / contracts.STAGES_FILE) in warned[0], warned
    assert "absolute paths" in warned[0] and "reproduce --config" in warned[0]
    moved = tmp_path / "moved"
    original.rename(moved)
    assert contracts.run_stages(moved)["stages"]["fuse"] == str(moved / "fuse-0123456789ab")
    # A run recorded with a relative out (``--out runs/x``), read from another working folder.
    relative = {"out": "runs/x", "stages": {"fuse": "runs/x/fuse-0123456789ab"}, "data_dir": "runs/x/data-0/data"}
    (moved / contracts.STAGES_FILE).write_text(json.dumps(relative))
    assert contracts.run_stages(moved)["stages"]["fuse"] == str(moved / "fuse-0123456789ab")
