"""The accuracy/threshold surface kernel (jaxtrail.surface): brute force, ties, sharding, bad input."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import chex
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxtrail import surface
from jaxtrail.labels import GS, ML, MR


REPO = Path(__file__).resolve().parents[1]


def brute_force(confidence, ground_pred, fused_pred, label, limited_location, thresholds, n_locations):
    """Every cell by its definition, one (head, threshold, subset) at a time."""
    B, T, K = fused_pred.shape[0], thresholds.shape[0], n_locations + 1
    out = {name: np.zeros((B, T, K)) for name in ("accuracy", "mu", "p", "p_c", "p_w", "F_c", "F_w", "F")}
    gc = ground_pred == label
    for b in range(B):
        fc = fused_pred[b] == label
        for i, t in enumerate(thresholds):
            sent = (confidence < t) | (t >= 1)  # strict below 1: a tie is not fused; t >= 1 fuses all
            for k in range(K):
                m = limited_location < k
                final = np.where(sent, fused_pred[b], ground_pred)
                n, nc, nw = m.sum(), (m & gc).sum(), (m & ~gc).sum()
                div = lambda a, c: a / c if c else 0.0  # noqa: E731
                out["accuracy"][b, i, k] = div((final[m] == label[m]).sum(), n)
                out["mu"][b, i, k] = div((sent & m).sum(), n)
                out["p"][b, i, k] = div((m & gc & sent).sum() + (m & ~gc & ~sent).sum(), n)
                out["p_c"][b, i, k] = div((m & gc & sent).sum(), nc)
                out["p_w"][b, i, k] = div((m & ~gc & ~sent).sum(), nw)
                out["F_c"][b, i, k] = div((m & gc & sent & fc).sum(), (m & gc & sent).sum())
                out["F_w"][b, i, k] = div((m & ~gc & sent & fc).sum(), (m & ~gc & sent).sum())
                out["F"][b, i, k] = div((m & fc).sum(), n)
    return out


N, T, L, B = 30, 5, 3, 2
GRID = np.array([0.4, 0.55, 0.7, 0.85, 1.0], np.float32)


@settings(max_examples=25, deadline=None)
@given(
    data=st.data(),
    order=st.permutations(list(range(T))),
)
def test_matches_brute_force_with_ties(data, order):
    ints = lambda lo, hi, n: np.asarray(data.draw(st.lists(st.integers(lo, hi), min_size=n, max_size=n)))  # noqa
    # Confidences sit on the threshold grid (ties) or between its points.
    confidence = (np.concatenate([GRID, GRID - 0.07])[ints(0, 2 * T - 1, N)]).astype(np.float32)
    label = ints(0, 2, N).astype(np.int32)
    ground_pred = ints(0, 2, N).astype(np.int32)
    fused_pred = ints(0, 2, B * N).reshape(B, N).astype(np.int32)
    limited_location = ints(-1, L - 1, N).astype(np.int32)
    thresholds = GRID[np.asarray(order)]  # any order
    got = surface.gated_surface(confidence, ground_pred, fused_pred, label, limited_location, thresholds, L)
    ref = brute_force(confidence, ground_pred, fused_pred, label, limited_location, thresholds, L)
    close = lambda a, b: np.testing.assert_allclose(np.asarray(a), b, atol=1e-6)  # noqa
    close(got.accuracy, ref["accuracy"])
    close(got.fusion_rate, ref["mu"][0])
    close(got.gate_error_rate, ref["p"][0])
    close(got.correct_sent_rate, ref["p_c"][0])
    close(got.wrong_kept_rate, ref["p_w"][0])
    close(got.fusion_accuracy_correct_sent, ref["F_c"])
    close(got.fusion_accuracy_wrong_sent, ref["F_w"])
    close(got.fusion_accuracy, ref["F"][:, 0])
    n_k = np.array([(limited_location < k).sum() for k in range(L + 1)])
    np.testing.assert_array_equal(np.asarray(got.n_samples), n_k)
    # The exact two-rate decomposition is the measured H, to rounding.
    close(got.theorem1_two_rate, ref["accuracy"])


def _random_case(seed, n=200, n_locations=4, lead=(3,)):
    rng = np.random.default_rng(seed)
    label = rng.integers(0, 3, n).astype(np.int32)
    ground_pred = np.where(rng.random(n) < 0.7, label, rng.integers(0, 3, n)).astype(np.int32)
    fused_pred = np.where(rng.random(lead + (n,)) < 0.9, label, rng.integers(0, 3, lead + (n,))).astype(np.int32)
    confidence = rng.uniform(1 / 3, 1.0, n).astype(np.float32)
    limited_location = rng.integers(-1, n_locations, n).astype(np.int32)
    return confidence, ground_pred, fused_pred, label, limited_location


def test_threshold_extremes_and_theorem_fields():
    confidence, ground_pred, fused_pred, label, limited_location = _random_case(0, lead=(2, 3))
    thresholds = np.array([0.0, 0.8, 1.01], np.float32)
    s = surface.gated_surface(confidence, ground_pred, fused_pred, label, limited_location, thresholds, 4)
    chex.assert_shape([s.accuracy, s.theorem1_papers], (2, 3, 3, 5))
    chex.assert_shape([s.fusion_accuracy, s.max_false_positive_rate], (2, 3, 5))
    chex.assert_shape([s.fusion_rate, s.min_fusion_accuracy], (3, 5))
    ground = np.asarray(s.ground_accuracy)
    np.testing.assert_allclose(np.asarray(s.accuracy)[..., 0, :], np.broadcast_to(ground, (2, 3, 5)), atol=1e-6)
    np.testing.assert_allclose(np.asarray(s.accuracy)[..., 2, :], np.asarray(s.fusion_accuracy), atol=1e-6)
    # Threshold 0 fuses nothing: the gate's errors are the ground errors; above 1 they are G.
    np.testing.assert_allclose(np.asarray(s.gate_error_rate)[0], 1 - ground, atol=1e-6)
    np.testing.assert_allclose(np.asarray(s.gate_error_rate)[2], ground, atol=1e-6)
    np.testing.assert_allclose(np.asarray(s.fusion_rate)[[0, 2]], [np.zeros(5), np.ones(5)])
    # The papers' Theorem 1 with p = p_w (wrong ground decisions kept), by its formula.
    p, F = np.asarray(s.wrong_kept_rate), np.asarray(s.fusion_accuracy)[:, :, None, :]
    expected = ground * (1 - p) + ground * p * F + (1 - ground) * (1 - p) * F
    np.testing.assert_allclose(np.asarray(s.theorem1_papers), expected, atol=1e-6)
    np.testing.assert_allclose(np.asarray(s.theorem1_two_rate), np.asarray(s.accuracy), atol=1e-6)
    # Column k = 0 is the basic set alone, counted directly.
    basic = limited_location < 0
    for i, t in enumerate(thresholds):
        final = np.where((confidence < t) | (t >= 1), fused_pred, ground_pred)
        direct = (final[..., basic] == label[basic]).mean(-1)
        np.testing.assert_allclose(np.asarray(s.accuracy)[..., i, 0], direct, atol=1e-6)


def test_threshold_one_fuses_psi_one_and_equals_every_pair_fused():
    confidence, ground_pred, fused_pred, label, limited_location = _random_case(3, lead=(2,))
    confidence[::4] = 1.0  # a confident float32 softmax rounds to exactly 1
    thresholds = np.array([0.5, 1.0], np.float32)
    s = surface.gated_surface(confidence, ground_pred, fused_pred, label, limited_location, thresholds, 4)
    # t = 1 ("every pair fused", the papers' Table 3) is the heads' own accuracy on every subset.
    np.testing.assert_allclose(np.asarray(s.accuracy)[:, 1], np.asarray(s.fusion_accuracy), atol=1e-6)
    np.testing.assert_allclose(np.asarray(s.fusion_rate)[1], 1.0)
    basic = limited_location < 0
    np.testing.assert_allclose(np.asarray(s.accuracy)[:, 1, 0], (fused_pred[:, basic] == label[basic]).mean(-1),
                               atol=1e-6)


def _confusion_samples(rows):
    """(label, pred) arrays from confusion rows {true: [n_ML, n_MR, n_GS]} (SPEC section 7)."""
    label, pred = [], []
    for true, counts in rows.items():
        for predicted, count in zip((ML, MR, GS), counts):
            label += [true] * count
            pred += [predicted] * count
    return np.asarray(label, np.int32), np.asarray(pred, np.int32)


PAPER_TABLES = {
    # name: (basic Table, limited-view Table, accuracy with all 15 locations)
    "svm_decision": ({ML: [1114, 21, 63], MR: [10, 1086, 92], GS: [45, 38, 1139]},
                     {ML: [555, 37, 8], MR: [20, 569, 11]}, 0.928),
    "dnn_feature": ({ML: [1179, 13, 6], MR: [22, 1113, 53], GS: [43, 36, 1143]},
                    {ML: [457, 58, 85], MR: [78, 471, 51]}, 0.907),
}


@pytest.mark.parametrize("name", sorted(PAPER_TABLES))
def test_paper_confusion_matrices(name):
    basic_rows, limited_rows, combined = PAPER_TABLES[name]
    basic_label, basic_pred = _confusion_samples(basic_rows)
    lim_label, lim_pred = _confusion_samples(limited_rows)
    assert basic_label.size == 3608 and lim_label.size == 1200
    # 15 test locations of 80 pairs (40 ML + 40 MR each, SPEC section 2).
    rng = np.random.default_rng(0)
    order = rng.permutation(lim_label.size)
    lim_label, lim_pred = lim_label[order], lim_pred[order]
    lim_location = np.argsort(np.argsort(lim_label, kind="stable"), kind="stable") % 15
    label = np.concatenate([basic_label, lim_label])
    fused_pred = np.concatenate([basic_pred, lim_pred])
    location = np.concatenate([np.full(basic_label.size, 1000), 2000 + 7 * lim_location]).astype(np.int32)
    limited_view = np.arange(label.size) >= basic_label.size
    limited_location, n_locations = surface.limited_location_index(location, limited_view)
    assert n_locations == 15
    confidence = np.full(label.size, 0.5, np.float32)
    ground_pred = np.full(label.size, GS, np.int32)
    acc = np.asarray(
        surface.accuracy_surface(confidence, ground_pred, fused_pred[None], label, limited_location,
                                 np.array([1.0], np.float32), n_locations)
    )[0, 0]
    basic_correct = sum(basic_rows[c][i] for c, i in ((ML, 0), (MR, 1), (GS, 2)))
    assert acc[0] == pytest.approx(basic_correct / 3608, abs=1e-6)
    assert round(float(acc[15]), 3) == combined
    hits = lim_pred == lim_label
    for k in range(16):
        in_k = lim_location < k
        assert acc[k] == pytest.approx((basic_correct + hits[in_k].sum()) / (3608 + in_k.sum()), abs=1e-6)
    # The ground robot alone (always GS) gets the GS row only; limited views pull it down.
    ground = np.asarray(surface.accuracy_surface(confidence, ground_pred, fused_pred[None], label,
                                                 limited_location, np.array([0.0], np.float32), 15))[0, 0]
    assert ground[0] == pytest.approx(1222 / 3608, abs=1e-6)
    assert ground[15] == pytest.approx(1222 / 4808, abs=1e-6)


def test_limited_location_index():
    location = np.array([7, 3, 3, 9, 5, 7], np.int32)
    limited = np.array([True, True, False, True, False, True])
    index, count = surface.limited_location_index(location, limited)
    np.testing.assert_array_equal(index, [1, 0, -1, 2, -1, 1])
    assert count == 3
    with pytest.raises(ValueError, match="location"):
        surface.limited_location_index(location.astype(np.float32), limited)


def test_no_recompile_on_new_data(monkeypatch):
    counted = chex.assert_max_traces(surface._surface_fields, n=1)
    monkeypatch.setattr(surface, "_surface_fields", counted)
    thresholds = np.linspace(0.3, 1.0, 9).astype(np.float32)
    for seed in (11, 12, 13):  # a shape no other test uses
        case = _random_case(seed, n=77, n_locations=2, lead=(5,))
        surface.gated_surface(*case, thresholds, 2)
    chex.clear_trace_counter()


def test_a_scalar_threshold_is_one_threshold():
    case = _random_case(0)
    one = surface.gated_surface(*case, 0.5, 4)
    np.testing.assert_array_equal(one.accuracy, surface.gated_surface(*case, np.array([0.5]), 4).accuracy)


@pytest.mark.parametrize(
    "change, field",
    [
        (dict(limited_location=np.full(200, -2, np.int32)), "limited_location must be -1"),
        # Too small an L names L, not the locations.
        (dict(n_locations=2), r"n_locations \(2\) must exceed the largest limited_location \(3\)"),
        (dict(label=np.zeros(200, np.float32)), "label"),
        (dict(fused_pred=np.zeros((3, 199), np.int32)), "fused_pred"),
        (dict(confidence=np.full(200, np.nan, np.float32)), "confidence"),
        (dict(thresholds=np.zeros((2, 2), np.float32)), "thresholds"),
        (dict(n_locations=-1), "n_locations"),
    ],
)
def test_bad_input_raises(change, field):
    confidence, ground_pred, fused_pred, label, limited_location = _random_case(0)
    args = dict(confidence=confidence, ground_pred=ground_pred, fused_pred=fused_pred, label=label,
                limited_location=limited_location, thresholds=np.array([0.5], np.float32), n_locations=4)
    args.update(change)
    with pytest.raises(ValueError, match=field):
        surface.gated_surface(**args)


SHARDED_SCRIPT = textwrap.dedent(
    """
    import jax, numpy as np
    jax.config.update("jax_numpy_rank_promotion", "raise")
    jax.config.update("jax_disable_most_optimizations", True)
    from jaxtrail import surface
    assert jax.device_count() == 4, jax.devices()
    rng = np.random.default_rng(3)
    n = 120
    label = rng.integers(0, 3, n).astype(np.int32)
    ground = np.where(rng.random(n) < 0.7, label, rng.integers(0, 3, n)).astype(np.int32)
    fused = np.where(rng.random((2, 3, n)) < 0.9, label, rng.integers(0, 3, (2, 3, n))).astype(np.int32)
    conf = np.round(rng.uniform(0.3, 1.0, n), 1).astype(np.float32)
    loc = rng.integers(-1, 3, n).astype(np.int32)
    thr = np.linspace(0.0, 1.1, 12).astype(np.float32)
    sharded = surface.gated_surface(conf, ground, fused, label, loc, thr, 3, shard=True)
    plain = surface.gated_surface(conf, ground, fused, label, loc, thr, 3, shard=False)
    for name in surface.Surface._fields:
        a, b = np.asarray(getattr(sharded, name)), np.asarray(getattr(plain, name))
        assert a.shape == b.shape, (name, a.shape, b.shape)
        if name in ("n_samples", "accuracy", "thresholds"):
            np.testing.assert_array_equal(a, b, err_msg=name)
        else:  # the partitioned program may round a division differently (1 ulp)
            np.testing.assert_allclose(a, b, rtol=1e-6, atol=0, err_msg=name)
    acc = surface.accuracy_surface(conf, ground, fused, label, loc, thr, 3)
    np.testing.assert_array_equal(np.asarray(acc), np.asarray(plain.accuracy))
    print("SHARDED_OK", len(sharded.accuracy.sharding.device_set) if hasattr(sharded.accuracy, "sharding") else 0)
    """
)


@pytest.mark.slow
def test_sharded_equals_unsharded():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu")
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    done = subprocess.run([sys.executable, "-c", SHARDED_SCRIPT], env=env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "SHARDED_OK" in done.stdout


def test_runs_inside_the_callers_jit_and_vmap():
    """The public entry points trace into a user's own program: a jitted function of the
    confidences, and a vmap over several heads' decisions given one at a time, equal the
    checked eager calls."""
    import jax
    import jax.numpy as jnp

    n_locations = 4
    confidence, ground_pred, fused_pred, label, limited = _random_case(3, n_locations=n_locations, lead=(4,))
    thresholds = np.linspace(0.0, 1.0, 11, dtype=np.float32)

    @jax.jit
    def user(c, fused):  # e.g. a recalibrated confidence, inside the user's own jit
        c = jnp.clip(c * 0.9 + 0.05, 0.0, 1.0)
        return surface.accuracy_surface(c, ground_pred, fused, label, limited, thresholds, n_locations)

    eager = surface.accuracy_surface(np.clip(confidence * 0.9 + 0.05, 0, 1).astype(np.float32), ground_pred,
                                     fused_pred, label, limited, thresholds, n_locations)
    np.testing.assert_allclose(np.asarray(user(jnp.asarray(confidence), jnp.asarray(fused_pred))), np.asarray(eager),
                               atol=1e-6)
    full = surface.gated_surface(confidence, ground_pred, fused_pred, label, limited, thresholds, n_locations)
    per_head = jax.jit(jax.vmap(lambda fused: surface.gated_surface(confidence, ground_pred, fused, label, limited,
                                                                    thresholds, n_locations)))(jnp.asarray(fused_pred))
    chex.assert_trees_all_close(per_head.accuracy, full.accuracy, atol=1e-6)
    chex.assert_trees_all_close(per_head.theorem1_two_rate, full.theorem1_two_rate, atol=1e-6)
    with pytest.raises(ValueError, match="n_locations must be a Python int"):
        jax.jit(lambda c: surface.accuracy_surface(c, ground_pred, fused_pred, label, limited, thresholds,
                                                   jnp.int32(n_locations)))(confidence)
