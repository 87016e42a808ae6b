"""The one-vs-rest RBF SVM head against scikit-learn, and its interface guarantees."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from sklearn.multiclass import OneVsRestClassifier
from sklearn.svm import SVC

from jaxtrail.fusion import svm
from helpers import decision_data


def feature_data(seed, n, dim=48):
    """Two wide ReLU-like feature views whose class means differ."""
    rng = np.random.default_rng(seed)
    labels = rng.integers(0, 3, n).astype(np.int32)
    centres = rng.standard_normal((2, 3, dim)) * 1.2
    views = tuple(
        np.maximum(centres[v][labels] + 2.0 * rng.standard_normal((n, dim)), 0.0).astype(np.float32)
        for v in range(2)
    )
    return views, labels


def sklearn_ovr(train_views, labels, C=5e3, gamma=0.005):
    x = np.concatenate(train_views, axis=1).astype(np.float64)
    return OneVsRestClassifier(SVC(kernel="rbf", C=C, gamma=gamma)).fit(x, labels)


def sklearn_dual_objective(estimator, gamma):
    coef = estimator.dual_coef_[0]
    sv = estimator.support_vectors_
    sq = ((sv[:, None, :] - sv[None, :, :]) ** 2).sum(-1)
    return 0.5 * coef @ np.exp(-gamma * sq) @ coef - np.abs(coef).sum()


fit = jax.jit(svm.fit_with_info, static_argnames=("kernel", "shrinking"))
predict_labels = jax.jit(svm.predict_labels)


@pytest.fixture(scope="module")
def decision_case():
    train, labels = decision_data(0, 300)
    test, test_labels = decision_data(1, 300)
    params, info = fit(jax.random.key(0), train, labels)
    return train, labels, test, test_labels, params, info


def test_shapes_and_convergence(decision_case):
    train, _, test, _, params, info = decision_case
    scores = svm.predict(params, test)
    assert scores.shape == (300, 3) and scores.dtype == jnp.float32
    assert params.dual_coef.shape == (3, 300) and params.intercept.shape == (3,)
    # Float32 floor (module doc): within a few tol of libsvm's stopping rule.
    assert np.all(np.asarray(info.gap) < 3e-3)
    # Box and equality constraints of the dual.
    coef = np.asarray(params.dual_coef)
    assert np.all(np.abs(coef) <= 5e3 * (1 + 1e-6))
    np.testing.assert_allclose(coef.sum(axis=1), 0.0, atol=0.05)


def test_agrees_with_sklearn_ovr_decision(decision_case):
    train, labels, test, test_labels, params, info = decision_case
    reference = sklearn_ovr(train, labels)
    ours = np.asarray(predict_labels(params, test))
    theirs = reference.predict(np.concatenate(test, axis=1))
    assert np.mean(ours == theirs) >= 0.99
    assert abs(np.mean(ours == test_labels) - np.mean(theirs == test_labels)) <= 0.005
    for c, estimator in enumerate(reference.estimators_):
        expected = sklearn_dual_objective(estimator, 0.005)
        np.testing.assert_allclose(float(info.dual_objective[c]), expected, rtol=1e-3)


def test_agrees_with_sklearn_wide_inputs_precomputed():
    train, labels = feature_data(2, 240)
    test, test_labels = feature_data(3, 240)
    params, _ = fit(jax.random.key(0), train, labels)  # dim 96 -> precomputed kernel
    ours = np.asarray(predict_labels(params, test))
    theirs = sklearn_ovr(train, labels).predict(np.concatenate(test, axis=1))
    assert np.mean(ours == theirs) >= 0.99
    assert abs(np.mean(ours == test_labels) - np.mean(theirs == test_labels)) <= 0.005


@pytest.mark.slow
def test_precomputed_and_elementwise_columns_agree(decision_case):
    train, labels, test, _, params, _ = decision_case  # "auto" at n = 300: precomputed
    columns, _ = fit(jax.random.key(0), train, labels, kernel="columns")  # 6 values: elementwise
    ours = np.asarray(predict_labels(params, test))
    assert np.mean(np.asarray(predict_labels(columns, test)) == ours) >= 0.99


def test_auto_kernel_choice():
    assert svm._use_precomputed(6000, 6, "auto")
    assert svm._use_precomputed(2000, 8192, "auto")
    assert not svm._use_precomputed(20000, 6, "auto")
    assert not svm._use_precomputed(300, 6, "columns")
    with pytest.raises(ValueError, match="kernel"):
        svm._use_precomputed(300, 6, "dense")


def _top_level_primitives(jaxpr):
    return sorted(e.primitive.name for e in jaxpr.jaxpr.eqns if e.primitive.name != "broadcast_in_dim")


@pytest.mark.slow
def test_unused_key_under_vmap_is_one_unbatched_fit(decision_case):
    # Contract (module doc, and Head.uses_key = False relies on it: one fit serves
    # every seed): fit ignores the key, so vmap over keys leaves the solver unbatched.
    train, labels, _, _, params, info = decision_case
    keys = jax.random.split(jax.random.key(3), 3)
    batched_fit = jax.vmap(svm.fit_with_info, in_axes=(0, None, None))
    single = jax.make_jaxpr(svm.fit_with_info)(keys[0], train, labels)
    over_keys = jax.make_jaxpr(batched_fit)(keys, train, labels)
    # The same computation plus broadcasts of its outputs: no sequential_vmap scan over
    # members, which a key that reached the solver (e.g. a random working-set
    # tie-break) would add.
    assert _top_level_primitives(over_keys) == _top_level_primitives(single)
    assert "scan" not in _top_level_primitives(over_keys)
    batched, batched_info = jax.jit(batched_fit)(keys, train, labels)
    for s in range(3):
        chex.assert_trees_all_equal(jax.tree.map(lambda x: x[s], batched), params)
        chex.assert_trees_all_equal(jax.tree.map(lambda x: x[s], batched_info), info)


@pytest.mark.slow
def test_keys_that_permute_the_rows_reach_the_same_solution(decision_case):
    # Keys with a real effect: each shuffles the training rows, so vmap over keys
    # batches the data (members solved in sequence) and each member solves a
    # differently ordered problem. The RBF dual is strictly convex, so the solution,
    # mapped back to the original row order, and the decision function must not
    # depend on the order (a row/label misalignment, or a shrinking gather that
    # loses the order, would change them).
    train, labels, test, _, params, info = decision_case
    n = labels.shape[0]

    def shuffled_fit(key):
        order = jax.random.permutation(key, n)
        views = tuple(jnp.asarray(v)[order] for v in train)
        return svm.fit_with_info(key, views, jnp.asarray(labels)[order]), order

    (batched, batched_info), orders = jax.jit(jax.vmap(shuffled_fit))(jax.random.split(jax.random.key(1), 2))
    orders = np.asarray(orders)
    assert not np.array_equal(orders[0], orders[1]) and not np.array_equal(orders[0], np.arange(n))
    reference_scores = np.asarray(svm.predict(params, test))
    for s in range(2):
        member = jax.tree.map(lambda x: x[s], batched)
        np.testing.assert_array_equal(np.asarray(member.support_inputs), np.concatenate(train, 1)[orders[s]])
        coef = np.empty((3, n), np.float32)
        coef[:, orders[s]] = np.asarray(member.dual_coef)
        # The coefficients agree to the stopping tolerance (a_i ranges over [0, C = 5e3];
        # a misaligned row would be off by up to C).
        np.testing.assert_allclose(coef, np.asarray(params.dual_coef), atol=0.1 * 5e3)
        np.testing.assert_allclose(np.asarray(batched_info.dual_objective[s]), np.asarray(info.dual_objective),
                                   rtol=2e-5)
        np.testing.assert_allclose(np.asarray(svm.predict(member, test)), reference_scores, atol=0.02)
        agree = np.mean(np.asarray(predict_labels(member, test)) == np.asarray(predict_labels(params, test)))
        assert agree >= 0.99


@pytest.mark.slow
def test_vmapped_hyperparameter_grid_equals_separate_fits():
    # n = 300: the shrunk problem moves through the 64/128/256 buckets under vmap.
    train, labels = decision_data(6, 300)
    test, _ = decision_data(7, 300)
    grid = svm.default_hparams()._replace(C=jnp.asarray([10.0, 5e3]))
    axes = svm.SVMHParams(C=0, gamma=None, tol=None, max_iter=None, refreshes=None)
    batched, batched_info = jax.jit(jax.vmap(svm.fit_with_info, in_axes=(None, None, None, axes)))(
        jax.random.key(0), train, labels, grid
    )
    for g, C in enumerate([10.0, 5e3]):
        single, info = fit(jax.random.key(0), train, labels, svm.default_hparams()._replace(C=jnp.float32(C)))
        member = jax.tree.map(lambda x: x[g], batched)
        # Each member is solved on its own (sequential_vmap): the same steps.
        np.testing.assert_array_equal(np.asarray(batched_info.iterations[g]), np.asarray(info.iterations))
        np.testing.assert_array_equal(
            np.asarray(svm.predict_labels(member, test)), np.asarray(svm.predict_labels(single, test))
        )


@pytest.mark.slow
def test_vmapped_datasets_equal_separate_fits():
    sets = [decision_data(seed, 200) for seed in (20, 21, 22)]
    views = tuple(np.stack([s[0][v] for s in sets]) for v in range(2))
    labels = np.stack([s[1] for s in sets])
    test, _ = decision_data(23, 200)
    batched, info = jax.jit(jax.vmap(svm.fit_with_info, in_axes=(None, 0, 0)))(jax.random.key(0), views, labels)
    assert info.iterations.shape == (3, 3)
    for b, (train, train_labels) in enumerate(sets):
        single, single_info = fit(jax.random.key(0), train, train_labels)
        np.testing.assert_array_equal(np.asarray(info.iterations[b]), np.asarray(single_info.iterations))
        member = jax.tree.map(lambda x: x[b], batched)
        np.testing.assert_array_equal(
            np.asarray(svm.predict_labels(member, test)), np.asarray(svm.predict_labels(single, test))
        )


@pytest.mark.slow
def test_shrinking_reaches_the_same_solution():
    train, labels = decision_data(24, 1500)
    test, _ = decision_data(25, 1500)
    shrunk, shrunk_info = fit(jax.random.key(0), train, labels)
    plain, plain_info = fit(jax.random.key(0), train, labels, shrinking=False)
    # Both stop by libsvm's rule on the exact gradient, so the duals agree closely.
    np.testing.assert_allclose(
        np.asarray(shrunk_info.dual_objective), np.asarray(plain_info.dual_objective), rtol=1e-3
    )
    assert np.all(np.asarray(shrunk_info.gap) < 3e-3)
    rounds = np.asarray(shrunk_info.rounds)
    assert np.all((rounds >= 1) & (rounds <= 1 + int(svm.default_hparams().refreshes)))
    agree = np.mean(np.asarray(predict_labels(shrunk, test)) == np.asarray(predict_labels(plain, test)))
    assert agree >= 0.995


def test_buckets_and_shrunk_selection():
    assert svm._buckets(300) == (64, 128, 256, 300)
    assert svm._buckets(64) == (64,)
    active = jnp.asarray([False, True, False, True, True, False])
    selection = np.asarray(svm._shrunk_selection(active, 4))
    # Active indices first, in order, then inactive ones as padding.
    np.testing.assert_array_equal(selection, [1, 3, 4, 0])


def test_three_views_against_sklearn_and_a_numpy_kernel():
    # Three views of 3 values: the SVM must behave as scikit-learn's one-vs-rest RBF
    # SVC on the 9 joined columns, its support inputs must be the views joined in view
    # order, and its scores the decision function written out in float64 NumPy.
    views, labels = decision_data(8, 64, views=3)
    test, _ = decision_data(9, 64, views=3)
    params, info = fit(jax.random.key(0), views, labels)
    x_train = np.concatenate(views, axis=1).astype(np.float64)
    x_test = np.concatenate(test, axis=1).astype(np.float64)
    np.testing.assert_array_equal(np.asarray(params.support_inputs), x_train.astype(np.float32))
    ours = np.asarray(svm.predict(params, test))
    # By hand: f_c(x) = sum_i coef_ci exp(-gamma |x_i - x|^2) + intercept_c.
    kernel = np.exp(-0.005 * ((x_test[:, None, :] - x_train[None, :, :]) ** 2).sum(-1))
    by_hand = kernel @ np.asarray(params.dual_coef, np.float64).T + np.asarray(params.intercept, np.float64)
    np.testing.assert_allclose(ours, by_hand, atol=1e-2)
    reference = sklearn_ovr(views, labels)
    theirs = np.stack([e.decision_function(x_test) for e in reference.estimators_], axis=1)
    # Decision values are O(10) here; both solvers stop at libsvm's tol 1e-3.
    np.testing.assert_allclose(ours, theirs, atol=0.05)
    assert np.mean(np.asarray(predict_labels(params, test)) == reference.predict(x_test)) >= 0.98
    for c, estimator in enumerate(reference.estimators_):
        np.testing.assert_allclose(float(info.dual_objective[c]), sklearn_dual_objective(estimator, 0.005),
                                   rtol=1e-3)


def test_no_recompile_for_new_data_of_the_same_shape():
    counted = jax.jit(chex.assert_max_traces(svm.fit, n=1))
    first, labels = decision_data(10, 64)
    second, labels2 = decision_data(11, 64)
    jax.block_until_ready(counted(jax.random.key(0), first, labels))
    jax.block_until_ready(counted(jax.random.key(1), second, labels2))


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda v, y: ((_with_nan(v[0]), v[1]), y), "non-finite"),
        (lambda v, y: (v, _with_bad_label(y)), "outside 0..2"),
        (lambda v, y: ((v[0][:-1], v[1]), y), "different sample counts"),
        (lambda v, y: (np.concatenate(v, axis=1), y), "tuple of per-view arrays"),
    ],
)
def test_bad_inputs_raise_clear_errors(mutate, message):
    views, labels = decision_data(12, 30)
    bad_views, bad_labels = mutate(views, labels)
    with pytest.raises(ValueError, match=message):
        svm.fit(jax.random.key(0), bad_views, bad_labels)


def _with_nan(view):
    view = view.copy()
    view[3, 1] = np.nan
    return view


def _with_bad_label(labels):
    labels = labels.copy()
    labels[5] = 3
    return labels
