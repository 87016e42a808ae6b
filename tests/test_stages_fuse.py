"""``jaxtrail fuse`` trains the heads on the ``fusion`` split, and only falls back to ``train``.

The two splits are built with contradicting labels: in ``fusion.npz`` (and ``test.npz``)
the label is the class both robots see, in ``train.npz`` it is the next class,
``(seen + 1) % 3``. Whichever split the heads were fitted on shows in the test
predictions, so the manifest's ``train_split`` can be checked against what happened.
"""

import json

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import agreement, features_split, read_outputs, write_shifted_features
from jaxtrail import configs, contracts
from jaxtrail.fusion import dnn
from jaxtrail.stages import fuse


@pytest.fixture
def features(tmp_path):
    """FEATURES_DIR with train (shifted labels), fusion and test (true labels)."""
    return write_shifted_features(tmp_path / "features")


@pytest.mark.slow
def test_fuse_trains_on_the_fusion_split(features, tmp_path):
    root, test, seen = features
    out = tmp_path / "pred"
    messages = []
    # The SVM: the cheapest head to compile.
    extra = fuse.fuse_features(str(root), str(out), configs.FusionConfig(heads=("svm",), inputs=("decision",), seeds=2),
                               log=messages.append)
    assert extra["train_split"] == "fusion"
    assert not [m for m in messages if "not found" in m or "'train' split" in m], messages
    manifest, arrays = read_outputs(out)
    assert manifest["train_split"] == "fusion" and manifest["test_split"] == "test"
    assert [c["name"] for c in manifest["combos"]] == ["svm_decision"]
    pred = arrays["pred__svm_decision"]
    assert pred.shape == (1, 90)  # the SVM ignores the seed: one fit stands for both
    assert manifest["combos"][0]["seeds"] == 1 and manifest["combos"][0]["seeds_requested"] == 2
    # The fusion split's rule (label = the class seen), not the train split's.
    assert agreement(pred, seen) >= 0.95
    assert agreement(pred, (seen + 1) % 3) <= 0.05
    np.testing.assert_array_equal(arrays["label"], test["label"])
    np.testing.assert_array_equal(arrays["index"], test["index"])
    # The SVM's probability slope, fitted on its out-of-fold decision values, is stored with
    # the heads; its probabilities lie in [0, 1], sum to one and keep the SVM's decisions.
    from jaxtrail import io
    from jaxtrail.fusion import calibrate
    from jaxtrail.fusion._common import first_argmax

    heads = io.read_npz(out / "heads.npz")
    split = io.read_npz(out / "fusion.npz")
    slope = float(heads["calibration__svm_decision"])
    assert calibrate.A_MIN <= slope <= calibrate.A_MAX
    assert manifest["out_of_fold"]["calibration"]["svm_decision"] == pytest.approx(slope)
    scores = split["oof_scores__svm_decision"]
    assert scores.shape == (split["label"].shape[0], 3)
    np.testing.assert_array_equal(np.asarray(first_argmax(scores)), split["oof__svm_decision"])
    p = np.asarray(calibrate.calibrated_proba(scores, slope))
    assert np.all((p >= 0) & (p <= 1)) and np.allclose(p.sum(axis=1), 1.0, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(first_argmax(p)), split["oof__svm_decision"])

    # The closed loop's controller steers by that slope: the drive stage reads it with the head;
    # the final head's calibrated probabilities lie in [0, 1], sum to one and keep its decisions
    # on the fusion split; a heads file without it is an error naming the file and the key.
    from jaxtrail import fusion
    from jaxtrail.drive import policies
    from jaxtrail.stages.drive import fit_combos

    cfg = configs.FusionConfig(heads=("svm",), inputs=("decision",), seeds=2)
    (combo,), agree = fit_combos(str(root), str(out), ["svm_decision"], cfg, 0, log=lambda m: None)
    assert combo.calibration == pytest.approx(slope) and agree == {"svm_decision": 1.0}
    inputs = fusion.select_inputs(split, "decision")
    p = np.asarray(policies.head_proba(combo.head, combo.params, inputs, combo.calibration))
    assert np.all((p >= 0) & (p <= 1)) and np.allclose(p.sum(axis=1), 1.0, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(first_argmax(p)), np.asarray(combo.head.predict_labels(combo.params, inputs)))
    np.savez(out / "heads.npz", **{k: v for k, v in heads.items() if not k.startswith("calibration__")})
    with pytest.raises(ValueError, match=r"heads\.npz has no 'calibration__svm_decision'"):
        fit_combos(str(root), str(out), ["svm_decision"], cfg, 0, log=lambda m: None)


def _corrupt(split, key, change):
    if change == "label 3":
        split["label"] = split["label"].copy()
        split["label"][5] = 3
    elif change == "nan":
        split[key] = split[key].copy()
        split[key][2, 0] = np.nan
    elif change == "above one":
        split[key] = split[key] * 1.5
    elif change == "width 4":
        split[key] = np.concatenate([split[key], split[key][:, :1]], axis=1)
    elif change == "one row short":
        split[key] = split[key][1:]
    elif change == "one class":
        split["label"] = np.zeros_like(split["label"])
    return split


@pytest.mark.parametrize("key, change, message", [
    ("label", "label 3", r"'label': label 3 is outside 0\.\.2"),
    ("ground_probs", "nan", "'ground_probs' must hold probabilities"),
    ("aerial_probs", "above one", "'aerial_probs' must hold probabilities"),
    ("aerial_probs", "width 4", r"'aerial_probs' must have shape \[120, 3\]"),
    ("ground_features", "nan", "'ground_features' holds NaN"),
    ("aerial_features", "one row short", "'aerial_features' has"),
    ("label", "one class", "every training label is ML"),
])
def test_bad_features_are_named_by_file_and_key(features, tmp_path, key, change, message):
    root, _, _ = features
    split = _corrupt(dict(np.load(root / "fusion.npz")), key, change)
    np.savez(root / "fusion.npz", **split)
    with pytest.raises(ValueError, match=message) as err:
        fuse.fuse_features(str(root), str(tmp_path / "pred"), configs.FusionConfig(heads=("svm",), inputs=("decision",), seeds=1),
                           log=lambda m: None)
    assert "fusion.npz" in str(err.value)
    assert not (tmp_path / "pred" / "manifest.json").exists()


def test_five_location_folds_of_the_quick_fusion_split():
    # The quick preset's fusion split: 30 basic locations (ids 92..121) and 6 limited-view ones
    # (122..127), 30 / 40 pairs each. Folds alternate by location id, so each of the 5 folds gets
    # 6 basic locations and at least one limited-view location (fold 0 two).
    from jaxtrail import fusion, world

    preset = world.PRESETS["quick"]
    spec, first = preset.splits["fusion"], preset.location_offset("fusion")
    basic = np.repeat(np.arange(first, first + spec.basic_locations), spec.basic_pairs_per_location)
    limited_ids = np.arange(first + spec.basic_locations, first + spec.basic_locations + spec.limited_locations)
    limited = np.repeat(limited_ids, spec.limited_pairs_per_location)
    split = {"location": np.concatenate([basic, limited]).astype(np.int32),
             "limited_view": np.concatenate([np.zeros(basic.size, bool), np.ones(limited.size, bool)])}
    assert configs.FusionConfig().out_of_fold_folds == 5
    fold = fusion.fold_of_groups(split["location"], 5)
    assert sorted(np.unique(fold).tolist()) == [0, 1, 2, 3, 4]
    for loc in np.unique(split["location"]):  # each location in exactly one fold
        assert np.unique(fold[split["location"] == loc]).size == 1
    messages = []
    folds = fuse.out_of_fold_folds(split, configs.FusionConfig(), "fusion.npz", log=messages.append)
    assert folds["folds"] == folds["requested"] == 5
    assert folds["locations"] == [8, 7, 7, 7, 7] and sum(folds["locations"]) == 36
    assert folds["limited_view_locations"] == [2, 1, 1, 1, 1]
    assert sum(folds["pairs"]) == split["location"].size and not messages
    # Fewer locations than folds: as many folds as locations, logged; a fold without a
    # limited-view location is logged too.
    few = {"location": np.repeat(np.arange(4), 5), "limited_view": np.repeat([False, False, False, True], 5)}
    folds = fuse.out_of_fold_folds(few, configs.FusionConfig(), "fusion.npz", log=messages.append)
    assert folds["folds"] == 4 and folds["limited_view_locations"] == [0, 0, 0, 1]
    assert any("4 locations; 4 out-of-fold folds instead of 5" in m for m in messages)
    assert any("fold(s) [0, 1, 2] of 4 hold no limited-view location" in m for m in messages)
    with pytest.raises(ValueError, match="at least two locations"):
        fuse.out_of_fold_folds({"location": np.zeros(5), "limited_view": np.zeros(5, bool)}, configs.FusionConfig(),
                               "fusion.npz")


def _lookup_head(weighted: bool = False, traces: list | None = None):
    """A head that remembers its training inputs: it predicts a training sample's label, and
    class ML (0) for an input it never saw. ``weighted``: it takes per-sample weights and
    remembers only the samples of positive weight; ``traces`` counts its fits' traces."""
    from jaxtrail.fusion.head import Convergence, make_head

    def fit_with_info(key, inputs, labels, hparams=None, weights=None):
        if traces is not None:
            traces.append(np.shape(inputs[0]))
        counts = jnp.ones(labels.shape, bool) if weights is None else weights > 0
        return (inputs[0], labels, counts), None

    def predict(params, inputs):
        seen, labels, counts = params
        same = jnp.all(inputs[0][:, None, :] == seen[None, :, :], axis=-1) & counts[None, :]  # [m, n]
        found = jnp.any(same, axis=1)
        label = labels[jnp.argmax(same, axis=1)]
        return jax.nn.one_hot(jnp.where(found, label, 0), 3)

    plain = (lambda key, inputs, labels, hparams=None: fit_with_info(key, inputs, labels, hparams))
    return make_head("lookup", init=lambda key, dims, hparams=None: None,
                     fit_with_info=fit_with_info if weighted else plain,
                     predict=predict, default_hparams=lambda: None,
                     convergence=lambda info, hparams: Convergence(jnp.int32(0), jnp.float32(0), jnp.bool_(True)),
                     uses_key=False, scores_are_probabilities=True, supports_weights=weighted)


def test_out_of_fold_predictions_never_see_the_sample():
    from jaxtrail import fusion

    n = 66
    rng = np.random.default_rng(0)
    inputs = (rng.random((n, 2), dtype=np.float32), rng.random((n, 3), dtype=np.float32))
    labels = (1 + np.arange(n) % 2).astype(np.int32)  # never ML, the lookup head's "not seen"
    groups = np.arange(n) // 6  # 11 locations: fold 0 holds 3 (18 pairs), folds 1-4 two (12, one vmapped fit)
    for weighted in (False, True):  # fitted per training-set size, or on every sample with its fold weighted 0
        traces = []
        head = _lookup_head(weighted, traces)
        for batch in (True, False):
            pred = fusion.out_of_fold_predictions(jax.random.key(0), head, inputs, labels, groups, n_folds=5,
                                                  batch_folds=batch)
            # Every sample was predicted by a fit without its location: none was found.
            assert pred.shape == (n,) and np.all(pred == 0)
        # With weights every fold's fit has the shapes of the whole split: one trace per call
        # (the vmapped call and the loop); without, one per training-set size (54, then 48).
        assert traces == ([(n, 2)] * 2 if weighted else [(54, 2), (48, 2)] * 2), traces
        # In sample the same head finds every sample (the check is not vacuous).
        scores, *_ = fusion.fit_predict(jax.random.key(0), head, inputs, labels, inputs, num_seeds=1)
        assert np.all(scores[0].argmax(1) == labels)


@pytest.mark.parametrize("name", ["svm", "softmax", "dnn"])
def test_out_of_fold_fits_with_zero_weights_are_the_fits_without_the_fold(name):
    """The weighted out-of-fold path (every fold one fit of the whole split, the fold weighted
    0, so zero-weight rows sit among the others) against the fits on each fold's training
    samples (one compiled fit per size): the same predictions, the scores within the solvers'
    tolerances (the DNN in a short, small-step training, where float rounding is not
    amplified; the papers' 0.7 step over 300 epochs amplifies it like a seed)."""
    from jaxtrail import fusion
    from jaxtrail.fusion import dnn
    from jaxtrail.fusion.head import make_head

    rng = np.random.default_rng(1)
    n = 70
    labels = rng.integers(0, 3, n).astype(np.int32)
    inputs = ((np.eye(3)[labels] * 0.6 + rng.random((n, 3)) * 0.4).astype(np.float32),
              (np.eye(3)[labels] * 0.5 + rng.random((n, 3)) * 0.5).astype(np.float32))
    groups = np.arange(n) // 5  # 14 locations: folds of 15, 15, 15, 15 and 10 pairs
    static = {"dnn": {"config": dnn.DNNConfig(max_epochs=15, batch_size=32)}}.get(name, {})
    hparams = dnn.default_hparams()._replace(learning_rate=jnp.float32(0.05)) if name == "dnn" else None
    head = fusion.make(name, **static)
    by_size = make_head(name, init=head.init, fit_with_info=lambda k, x, y, hp=None: head.fit_with_info(k, x, y, hp),
                        predict=head.predict, default_hparams=head.default_hparams, convergence=head.convergence,
                        uses_key=head.uses_key, scores_are_probabilities=head.scores_are_probabilities)
    assert head.supports_weights and not by_size.supports_weights
    weighted, w_scores = fusion.out_of_fold_predictions(jax.random.key(0), head, inputs, labels, groups, n_folds=5,
                                                        hparams=hparams, return_scores=True)
    sized, s_scores = fusion.out_of_fold_predictions(jax.random.key(0), by_size, inputs, labels, groups, n_folds=5,
                                                     hparams=hparams, return_scores=True)
    atol = {"svm": 5e-3, "softmax": 1e-4, "dnn": 1e-4}[name]
    np.testing.assert_allclose(w_scores, s_scores, atol=atol)
    margin = np.sort(s_scores, axis=1)[:, -1] - np.sort(s_scores, axis=1)[:, -2]
    clear = margin > 2 * atol  # a sample whose two best scores nearly tie may flip within the tolerance
    assert clear.mean() > 0.9
    np.testing.assert_array_equal(weighted[clear], sized[clear])
    # Unit weights are no weights: for the SVM the same bits (bounds C x 1), else to rounding.
    fit = jax.jit(head.fit)
    alone = fit(jax.random.key(0), inputs, labels, hparams)
    ones = fit(jax.random.key(0), inputs, labels, hparams, jnp.ones(n))
    if name == "svm":
        chex.assert_trees_all_equal(alone, ones)
    else:
        chex.assert_trees_all_close(alone, ones, atol=1e-4)


@pytest.mark.slow
def test_fuse_records_folds_and_leaves_the_threshold_to_its_stage(features, tmp_path):
    root, _, _ = features
    out = tmp_path / "pred"
    fuse.fuse_features(str(root), str(out), configs.FusionConfig(heads=("softmax",), inputs=("decision",), seeds=1),
                       log=lambda m: None)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["out_of_fold_folds"] == 5 and manifest["out_of_fold"]["folds"] == 5
    assert manifest["out_of_fold"]["locations"] == [3, 3, 2, 2, 2]  # 12 locations of 10 pairs
    assert set(manifest["out_of_fold"]["accuracy"]) == {"softmax_decision"}
    assert "analysis_config" not in manifest and not (out / "threshold.json").exists()
    with np.load(out / "fusion.npz") as fusion_split:
        oof = fusion_split["oof__softmax_decision"]
        assert oof.shape == (120,) and set(np.unique(oof)) <= {0, 1, 2}


def test_threshold_stage_chooses_eq7_on_the_fit_split(features, tmp_path):
    from jaxtrail import analysis
    from jaxtrail.stages import threshold as threshold_stage

    root, _, _ = features
    cfg = configs.AnalysisConfig(eq7_min_count=2)
    choice = threshold_stage.choose(str(root), tmp_path / "threshold", cfg, log=lambda m: None)
    assert choice["split"] == "fusion" and choice["min_count"] == 2
    assert contracts.read_threshold(tmp_path / "threshold") == json.loads(json.dumps(choice))
    expected = analysis.choose_threshold(contracts.read_features(root, "fusion"), "fusion", min_count=2)
    assert choice["threshold"] == expected["threshold"]
    (root / "fusion.npz").unlink()  # without a fusion split: eq. 7 on train, as the heads train
    assert threshold_stage.choose(str(root), tmp_path / "t2", cfg, log=lambda m: None)["split"] == "train"


def test_fit_predict_all_unknown_head():
    with pytest.raises(ValueError, match="unknown head"):
        fuse.fit_predict_all(jax.random.key(0), features_split(1, 10), features_split(2, 10), heads=("knn",))


@pytest.mark.slow
def test_fit_predict_all_reports_each_seeds_convergence(caplog):
    import logging

    train, test = features_split(21, 60), features_split(22, 30)
    with caplog.at_level(logging.WARNING, logger="jaxtrail.stages.fuse"):
        results = fuse.fit_predict_all(jax.random.key(0), train, test, heads=("softmax", "dnn"),
                                       input_kinds=("decision",), num_seeds=2,
                                       dnn_config=dnn.DNNConfig(max_epochs=3, batch_size=32))
    by_name = {r.name: r.convergence for r in results}
    assert by_name["softmax_decision"]["converged"] == [True, True]
    assert by_name["dnn_decision"] == {"steps": [3, 3], "residual": by_name["dnn_decision"]["residual"],
                                       "converged": [False, False]}
    assert "dnn_decision: seed(s) [0, 1] did not converge" in caplog.text


def test_a_deterministic_head_is_fitted_once_and_recorded_as_one_fit(caplog, tmp_path):
    """The SVM ignores its key (``uses_key`` False): one fit, recorded as one seed (``seeds`` 1,
    ``seeds_requested``, ``deterministic``), and a fit that stops at its cap is warned about
    once, not once per seed."""
    import logging

    from jaxtrail import fusion

    train, test = features_split(23, 60), features_split(24, 30)
    capped = fusion.svm.default_hparams()._replace(max_iter=jnp.asarray(3, jnp.int32),
                                                   refreshes=jnp.asarray(0, jnp.int32))
    with caplog.at_level(logging.WARNING, logger="jaxtrail.stages.fuse"):
        (result,) = fuse.fit_predict_all(jax.random.key(0), train, test, heads=("svm",), input_kinds=("decision",),
                                         num_seeds=3, hparams={"svm": capped})
    assert result.shared_fit and result.seeds_requested == 3
    assert result.scores.shape == (1, 30, 3) and result.pred.shape == (1, 30)
    assert result.convergence["converged"] == [False] and len(result.train_accuracy) == 1
    warnings = [r.getMessage() for r in caplog.records if "did not converge" in r.getMessage()]
    assert len(warnings) == 1 and "svm_decision: its one (deterministic) fit did not converge" in warnings[0]
    fuse.write_predictions(str(tmp_path), [result], test, {"train_split": "fusion"})
    manifest, arrays = read_outputs(tmp_path)
    (combo,) = manifest["combos"]
    assert (combo["seeds"], combo["seeds_requested"], combo["deterministic"], combo["fit_mode"]) == (1, 3, True,
                                                                                                     "shared")
    assert len(combo["fit_seconds"]) == 1
    (read,) = contracts.prediction_combos(arrays, manifest)
    assert read["pred"].shape == (1, 30)


@pytest.mark.slow
def test_the_dnn_converges_on_a_well_separated_problem_and_a_short_cap_is_warned_about(caplog, tmp_path):
    """The DNN's default fit on a small well-separated problem converges: the papers' epoch
    cap ends it with the training error settled (jaxtrail.fusion.dnn.settled), so no warning;
    a cap below two blocks of ten epochs cannot settle, and is warned about."""
    import logging

    rng = np.random.default_rng(3)
    split = {}
    for name, n in (("train", 120), ("test", 30)):
        label = rng.integers(0, 3, n).astype(np.int32)
        views = [(np.eye(3)[label] * 0.6 + rng.random((n, 3)) * 0.4).astype(np.float32) for _ in range(2)]
        split[name] = {"ground_probs": views[0], "aerial_probs": views[1], "label": label}
    small = {"transform_units": 16, "fusion_units": 16, "batch_size": 16}
    with caplog.at_level(logging.WARNING, logger="jaxtrail.stages.fuse"):
        (fitted,) = fuse.fit_predict_all(jax.random.key(0), split["train"], split["test"], heads=("dnn",),
                                         input_kinds=("decision",), num_seeds=2, dnn_config=dnn.DNNConfig(**small))
    assert fitted.convergence["converged"] == [True, True] and min(fitted.train_accuracy) == 1.0
    assert "did not converge" not in caplog.text
    with caplog.at_level(logging.WARNING, logger="jaxtrail.stages.fuse"):
        (short,) = fuse.fit_predict_all(jax.random.key(0), split["train"], split["test"], heads=("dnn",),
                                        input_kinds=("decision",), num_seeds=2,
                                        dnn_config=dnn.DNNConfig(max_epochs=15, **small))
    assert short.convergence["converged"] == [False, False] and short.convergence["steps"] == [15, 15]
    assert "dnn_decision: seed(s) [0, 1] did not converge" in caplog.text
    # Each seed's training curve (error per epoch: E_0..E_15) as TensorBoard reads it back.
    assert short.curves.shape == (2, 16)
    folders = fuse.write_curves(str(tmp_path), [short])
    from jaxtrail import tracking

    assert len(folders) == 2
    for s, folder in enumerate(folders):
        steps, values = tracking.read_scalars(folder)["train/loss"]
        assert folder.endswith(f"dnn_decision/seed-{s}") and steps == list(range(16))
        np.testing.assert_allclose(values, short.curves[s], rtol=1e-6)
