"""``jaxtrail sweep``: a grid x seeds of one head on a FEATURES_DIR or a finished run's features."""

import csv
import json
import os

import numpy as np
import pytest

from helpers import decision_data
from jaxtrail import cli, configs, tracking
from jaxtrail.cli import sweep as sweep_command

TRAIN, TEST = decision_data(0, 150), decision_data(1, 90)


def _write_features(features):
    features.mkdir(parents=True)
    for split, (views, labels) in (("fusion", TRAIN), ("test", TEST)):
        n = labels.shape[0]
        np.savez(features / f"{split}.npz", ground_probs=views[0], aerial_probs=views[1],
                 ground_confidence=views[0].max(1), ground_features=views[0], aerial_features=views[1],
                 label=labels, location=np.arange(n, dtype=np.int32) // 10, limited_view=np.arange(n) >= n - 20,
                 index=np.arange(n, dtype=np.int32))
    return features


def test_sweep_command_writes_its_files(tmp_path):
    features = _write_features(tmp_path / "features")
    out = tmp_path / "sweep"
    assert cli.main(["sweep", "--features", str(features), "--head", "softmax", "--input", "decision",
                     "--grid", "l2=1e-4,1e-2", "--seeds", "2", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["members"] == 4 and [p["l2"] for p in summary["points"]] == [1e-4, 1e-2]
    assert (out / "sweep.png").read_bytes()[:4] == b"\x89PNG"
    header, *rows = (out / "sweep.csv").read_text().splitlines()
    assert header.startswith("member,seed,l2,") and len(rows) == 4 * 101 * 3  # 2 limited-view locations
    assert "| l2 |" in (out / "SWEEP.md").read_text()
    # The grid as TensorBoard's HParams table: one run per member, its best accuracy as summary.json has it.
    runs = sorted(os.listdir(out / tracking.EVENTS_DIR))
    assert runs == ["row-0", "row-1", "row-2", "row-3"]
    table = list(csv.DictReader((out / "sweep.csv").read_text().splitlines()))
    for member, run in enumerate(runs):  # each member's best accuracy over thresholds, basic set, from the CSV
        best = max(float(r["accuracy"]) for r in table if int(r["member"]) == member and r["locations"] == "0")
        assert tracking.read_scalars(out / tracking.EVENTS_DIR / run)["best_accuracy"][1] == pytest.approx([best])
    assert cli.main(["sweep", "--features", str(features), "--head", "svm", "--input", "decision",
                     "--grid", "nonsense", "--out", str(out)]) == 2


def test_the_fusion_flags_default_to_the_runs_config(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    configs.save(configs.replace(configs.RunConfig(), {"seed": 3, "fusion.seeds": 2, "fusion.softmax.l2": 0.5}),
                 run / "config.json")
    args, cfg = sweep_command.parse(["--run", str(run), "--head", "softmax", "--input", "decision", "--out", "o"])
    assert args.fusion == cfg.fusion and args.fusion.seeds == 2 and args.fusion.softmax.l2 == 0.5
    assert args.seed is None and cfg.seed == 3
    args, _ = sweep_command.parse(["--run", str(run), "--head", "svm", "--input", "feature", "--out", "o",
                                   "--seeds", "4", "--fusion.svm.tol", "0.01"])
    assert args.fusion.seeds == 4 and args.fusion.svm.tol == 0.01 and args.fusion.softmax.l2 == 0.5
    args, cfg = sweep_command.parse(["--features", "F", "--head", "dnn", "--input", "decision", "--out", "o"])
    assert args.fusion == configs.RunConfig().fusion and cfg == configs.RunConfig()


def test_run_or_features_and_the_choices(tmp_path, capsys):
    assert cli.main(["sweep", "--head", "svm", "--input", "decision", "--out", str(tmp_path)]) == 2
    assert "give --run (a reproduce folder) or --features" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["sweep", "--features", "F", "--head", "knn", "--input", "decision", "--out", str(tmp_path)])
    assert "knn" in capsys.readouterr().err


def test_a_moved_run_sweeps_its_own_features(tmp_path):
    """``sweep --run COPY`` of a copied run whose original is gone reads the copy's features
    (stages.json records them relative to the run folder)."""
    import shutil

    from jaxtrail import contracts, io, pipeline

    original = tmp_path / "original"
    extract = _write_features(original / "extract-0123456789ab")
    io.write_json(extract / pipeline.DONE, {"stage": "extract", "files": contracts.stage_manifest(extract)})
    io.write_json(original / pipeline.RUN_MARKER, pipeline.RUN_FORMAT)
    configs.save(configs.replace(configs.quick(), {"out": str(original)}), original / pipeline.CONFIG_FILE)
    contracts.write_stages(original, {"extract": extract}, original / "data-0123456789ab" / "data",
                           config=configs.load(original / pipeline.CONFIG_FILE).to_dict())
    copy = tmp_path / "copy"
    shutil.copytree(original, copy)
    original.rename(tmp_path / "gone")
    out = tmp_path / "sweep"
    assert cli.main(["sweep", "--run", str(copy), "--head", "softmax", "--input", "decision", "--grid", "l2=1e-3",
                     "--seeds", "1", "--out", str(out)]) == 0
    assert json.loads((out / "summary.json").read_text())["members"] == 1
