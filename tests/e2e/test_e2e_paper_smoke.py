"""The papers' configuration end to end: ``jaxtrail reproduce --config paper-smoke``.

The paper profile's classifiers (the Caffe AlexNet, 56,880,515 parameters, at 224x224), FC7
features of 4,096 values per view, every head on the 8,192 joined values, the latency
stage's 16 KB feature payload, on a few locations for one epoch. One run into a temporary
folder (module fixture); every check reads only what the run wrote (docs/CONTRACTS.md).

After one epoch (one SGD step) the classifiers' decisions barely depend on the image, so
the decision-fusion heads cannot do better than the commonest class; the feature heads
must learn their training split.
"""

import json
from pathlib import Path

import jax
import numpy as np
import pytest

from jaxtrail import configs, contracts, data, io, labels, models, paper, pipeline, train

pytestmark = [pytest.mark.paper_smoke, pytest.mark.slow]

SIDE = paper.ALEXNET["input_size"]
FEATURES = paper.ALEXNET["feature_dim"]
ALEXNET_PARAMS = 56_880_515


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper-smoke") / "run"
    # The profile as it is, but for the latency stage's timed decisions and repeats (8 x 5 in the
    # profile): AlexNet's timings at 224x224 took 32 of the run's 150 s; what is checked here is the
    # payload and the gate's arithmetic, not the timings' spread.
    cfg = configs.replace(configs.paper_smoke(), {"out": str(out), "progress": False, "latency.decisions": 4,
                                                  "latency.repeats": 2})
    # The suite compiles without XLA's optimisations (tests/conftest.py); AlexNet at 224x224 runs
    # several times slower so, and here the run is not compile-bound.
    previous = jax.config.values["jax_disable_most_optimizations"]
    jax.config.update("jax_disable_most_optimizations", False)
    try:
        summary = pipeline.reproduce(cfg, log=lambda m: None)
    finally:
        jax.config.update("jax_disable_most_optimizations", previous)
    stages = {name: out / folder for name, folder in io.read_json(out / contracts.STAGES_FILE)["stages"].items()}
    return {"cfg": cfg, "out": out, "summary": summary, "stages": stages, "data_dir": Path(summary["data_dir"])}


def test_the_profile_is_the_papers_configuration_shrunk():
    smoke, full = configs.paper_smoke(), configs.paper_profile()
    assert configs.profile("paper-smoke") == smoke
    assert smoke.classifier.train.model == full.classifier.train.model
    assert smoke.classifier.train.model.name == "alexnet" and smoke.classifier.train.model.image_size == (SIDE, SIDE)
    assert smoke.world == full.world and smoke.world.image_size == (SIDE, SIDE)
    assert smoke.fusion.heads == full.fusion.heads and smoke.fusion.inputs == full.fusion.inputs
    assert "feature" in smoke.fusion.inputs and set(smoke.fusion.heads) == {"svm", "softmax", "dnn"}
    # Only sizes, counts and epochs differ.
    for section in ("svm", "softmax"):
        assert getattr(smoke.fusion, section) == getattr(full.fusion, section)
    changed = {k for k, v in configs.paper_smoke().to_dict()["classifier"]["train"].items()
               if v != full.to_dict()["classifier"]["train"][k]}
    assert changed == {"epochs"}
    assert smoke.classifier.hparams() == full.classifier.hparams()
    assert smoke.latency.link() == full.latency.link()


def test_every_stage_ran_and_wrote_its_files(run):
    # The closed loop is off in paper-smoke, and it trains one classifier per robot (no seeds stage).
    stages = [n for n in pipeline.STAGE_NAMES if n not in ("drive", "seeds")]
    assert run["summary"]["ran"] == stages
    for name in stages:
        assert (run["stages"][name] / pipeline.DONE).is_file(), name
    out = run["out"]
    assert configs.load(out / "config.json") == run["cfg"]
    assert "Table 3" in (out / "REPORT.md").read_text()
    overview = io.read_json(out / "results.json")["overview"]
    assert overview["schema"] == "jaxtrail-results-v1"
    assert overview["models"] == {view: {"name": "alexnet", "feature_dim": FEATURES} for view in train.VIEWS}
    assert overview["n_combos"] == 6 and overview["n_limited_view"] > 0
    for name in ("fig5_limited_view", "fig7_threshold_surface", "fig12_latency", "samples_mosaic"):
        assert (out / "figures" / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name


def test_data_is_224_pixels_and_every_split_has_every_class(run):
    info = data.info(str(run["data_dir"]))
    assert info["image_size"] == [SIDE, SIDE] and info["has_aerial"]
    for split in ("train", "fusion", "test"):
        counts = info["splits"][split]["label_counts"]
        assert all(counts[name] > 0 for name in labels.CLASS_NAMES), (split, counts)
    assert info["splits"]["test"]["limited_view"] > 0
    assert len(info["splits"]["test"]["limited_view_locations"]) >= 2
    example = data.load(str(run["data_dir"]), "test")[0]
    assert example["ground"].shape == example["aerial"].shape == (SIDE, SIDE, 3)


@pytest.mark.parametrize("view", train.VIEWS)
def test_each_classifier_is_the_papers_alexnet(run, view):
    folder = run["stages"][f"train_{view}"]
    recorded = contracts.read_classifier_run(str(folder))
    assert recorded["view"] == view and recorded["model"]["name"] == "alexnet"
    assert recorded["model"]["image_size"] == [SIDE, SIDE]
    assert recorded["train"]["batch_size"] == run["cfg"].classifier.train.batch_size
    epochs = io.read_json(folder / contracts.CLASSIFIER_METRICS_FILE)["epochs"]
    assert len(epochs) == 1 and np.isfinite(epochs[0]["loss"])
    model, params = contracts.load_classifier(str(folder))
    assert model.image_size == (SIDE, SIDE) and model.feature_dim == FEATURES
    assert models.count_params(params) == ALEXNET_PARAMS


def test_features_are_fc7_of_both_views(run):
    folder = run["stages"]["extract"]
    meta = io.read_json(folder / "meta.json")
    assert {view: m["feature_dim"] for view, m in meta["models"].items()} == {"ground": FEATURES, "aerial": FEATURES}
    sizes = {split: s["num_examples"] for split, s in data.info(str(run["data_dir"]))["splits"].items()}
    for split in ("train", "fusion", "test"):
        arrays = io.read_npz(folder / f"{split}.npz")
        n = sizes[split]
        assert arrays["ground_features"].shape == arrays["aerial_features"].shape == (n, FEATURES), split
        assert arrays["ground_probs"].shape == (n, 3) and np.all(np.isfinite(arrays["aerial_features"]))


def test_every_head_fuses_8192_values_and_learns_its_training_split(run):
    folder = run["stages"]["fuse"]
    manifest = io.read_json(folder / "manifest.json")
    cfg = run["cfg"].fusion
    combos = {c["name"]: c for c in manifest["combos"]}
    assert sorted(combos) == sorted(f"{h}_{k}" for h in cfg.heads for k in cfg.inputs)
    assert manifest["train_split"] == "fusion"
    fit_labels = io.read_npz(folder / "fusion.npz")["label"]
    commonest = np.bincount(fit_labels, minlength=3).max() / fit_labels.size
    test = io.read_npz(folder / "test.npz")
    for name, combo in combos.items():
        assert combo["input_values"] == (2 * FEATURES if combo["input"] == "feature" else 6), name
        # The SVM ignores the seed: one fit (deterministic) stands for all of them.
        fits = 1 if combo["head"] == "svm" else cfg.seeds
        assert combo["deterministic"] == (combo["head"] == "svm") and combo["seeds_requested"] == cfg.seeds, name
        assert test[f"scores__{name}"].shape == (fits, test["label"].size, 3), name
        accuracy = combo["train_accuracy"]
        assert len(accuracy) == fits and all(0.0 <= a <= 1.0 for a in accuracy), name
        if combo["input"] == "feature":  # well above the commonest class, every seed
            assert min(accuracy) >= commonest + 0.25, (name, accuracy, commonest)
        else:  # nearly constant inputs (module docstring): at least the commonest class's share
            assert min(accuracy) >= commonest - 0.05, (name, accuracy, commonest)


def test_latency_sends_16_kb_of_features(run):
    folder = run["stages"]["latency"]
    fig12 = io.read_json(folder / "latency.json")
    assert fig12["payload_bytes"] == {"decision": 3 * 4, "feature": FEATURES * 4}
    assert FEATURES * 4 == 16 * 1024
    report = json.loads((folder / "latency_feature.json").read_text())
    assert report["payload_values"] == FEATURES
    summary = io.read_json(folder / "summary.json")
    assert summary["kinds"]["feature"]["head"] == "dnn"
    assert summary["decisions"] == run["cfg"].latency.decisions
    for kind in ("decision", "feature"):
        row = summary["kinds"][kind]
        assert row["l_g"] > 0 and row["l_f"] > row["l_g"], kind
