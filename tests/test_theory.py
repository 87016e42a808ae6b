"""Theorems 1 and 2 and DL-Cooper's eq. 7 threshold choice (jaxtrail.theory)."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxtrail import theory

jax.config.update("jax_disable_most_optimizations", True)

unit = st.floats(0.0, 1.0, allow_nan=False)


def test_paper_largest_false_positive_rate():
    # SPEC section 6: G = 0.775, F = 0.952 gives "H >= G iff p <= 0.852".
    p_max = float(theory.theorem1_max_false_positive(0.775, 0.952))
    assert round(p_max, 3) == 0.852
    assert float(theory.theorem1_accuracy(0.775, p_max, 0.952)) == pytest.approx(0.775, abs=1e-6)
    assert float(theory.theorem1_accuracy(0.775, 0.80, 0.952)) > 0.775
    assert float(theory.theorem1_accuracy(0.775, 0.90, 0.952)) < 0.775


def test_theorem1_closed_forms():
    # p = 0: a perfect gate keeps every right decision and fixes wrong ones at rate F.
    assert float(theory.theorem1_accuracy(0.7, 0.0, 0.9)) == pytest.approx(0.7 + 0.3 * 0.9)
    # p = 1: every right decision is fused, no wrong one is: H = G F.
    assert float(theory.theorem1_accuracy(0.7, 1.0, 0.9)) == pytest.approx(0.63)
    assert float(theory.theorem1_min_fusion_accuracy(0.775, 0.852)) == pytest.approx(0.952, abs=1e-3)


@settings(max_examples=60, deadline=None)
@given(G=unit, p=unit, F=unit)
def test_theorem1_bounds_agree_with_accuracy(G, p, F):
    H = float(theory.theorem1_accuracy(G, p, F))
    margin = 1e-5
    if F > float(theory.theorem1_min_fusion_accuracy(G, p)) + margin:
        assert H >= G - 1e-6
    if F < float(theory.theorem1_min_fusion_accuracy(G, p)) - margin:
        assert H < G + 1e-6
    if p < float(theory.theorem1_max_false_positive(G, F)) - margin:
        assert H >= G - 1e-6
    for value in (theory.theorem1_min_fusion_accuracy(G, p), theory.theorem1_max_false_positive(G, F)):
        assert 0.0 <= float(value) <= 1.0


def test_zero_denominators_are_defined():
    assert float(theory.theorem1_min_fusion_accuracy(1.0, 0.0)) == 0.0
    assert float(theory.theorem1_min_fusion_accuracy(0.0, 1.0)) == 0.0
    assert float(theory.theorem1_max_false_positive(1.0, 1.0)) == 1.0
    assert float(theory.theorem1_max_false_positive(0.0, 0.0)) == 1.0
    assert float(theory.theorem2_max_fusion_rate(0.0, 0.0)) == 0.0


def test_theorem2():
    assert float(theory.theorem2_latency(0.18, 0.5, 1.92)) == pytest.approx(0.18 + 0.96)
    bound = float(theory.theorem2_max_fusion_rate(0.18, 1.92))
    assert bound == pytest.approx(1 - 0.18 / 1.92)
    assert float(theory.theorem2_latency(0.18, bound - 1e-3, 1.92)) < 1.92
    assert float(theory.theorem2_latency(0.18, bound + 1e-3, 1.92)) > 1.92


def test_array_and_vmap():
    G = jnp.array([0.5, 0.775, 0.9])
    F = jnp.array([0.6, 0.952, 0.95])
    p = jnp.array([0.1, 0.5, 0.9])
    direct = theory.theorem1_accuracy(G, p, F)
    chex.assert_trees_all_close(jax.vmap(theory.theorem1_accuracy)(G, p, F), direct, atol=1e-7)
    chex.assert_trees_all_close(
        jax.jit(jax.vmap(theory.theorem1_max_false_positive))(G, F), theory.theorem1_max_false_positive(G, F)
    )
    mu = jnp.linspace(0, 1, 5)
    chex.assert_shape(jax.vmap(theory.theorem2_latency, (None, 0, None))(0.1, mu, 1.0), (5,))


@pytest.mark.parametrize(
    "call, field",
    [
        (lambda: theory.theorem1_accuracy(1.2, 0.1, 0.9), "G"),
        (lambda: theory.theorem1_min_fusion_accuracy(0.5, -0.1), "p"),
        (lambda: theory.theorem1_max_false_positive(0.5, float("nan")), "F"),
        (lambda: theory.theorem2_latency(-1.0, 0.5, 1.0), "l_g"),
        (lambda: theory.theorem2_max_fusion_rate(0.1, -2.0), "l_f"),
    ],
)
def test_bad_values_raise(call, field):
    with pytest.raises(ValueError, match=field):
        call()


def _f_reference(confidence, correct, thresholds):
    """Eq. 7 by the definition, one threshold at a time (SPEC section 4)."""
    out = []
    for t in thresholds:
        cl = np.mean(confidence[correct] < t) if correct.any() else 0.0
        wl = np.mean(confidence[~correct] < t) if (~correct).any() else 0.0
        num, den = (1 - cl) * wl, cl * (1 - wl)
        out.append(num / den if den > 0 else (np.inf if num > 0 else 0.0))
    return np.asarray(out)


GRID = np.round(np.linspace(0.3, 1.0, 8), 2).astype(np.float32)  # thresholds; confidences tie with them


@settings(max_examples=40, deadline=None)
@given(
    conf_index=st.lists(st.integers(0, 7), min_size=24, max_size=24),
    jitter=st.lists(st.sampled_from([0.0, 0.0, 0.013]), min_size=24, max_size=24),
    correct=st.lists(st.booleans(), min_size=24, max_size=24),
)
def test_select_threshold_matches_definition(conf_index, jitter, correct):
    confidence = (GRID[np.asarray(conf_index)] + np.asarray(jitter, np.float32)).astype(np.float32)
    correct = np.asarray(correct)
    best, f_curve = theory.select_threshold(confidence, correct, GRID)
    expected = _f_reference(confidence, correct, GRID)
    np.testing.assert_allclose(np.asarray(f_curve), expected, rtol=1e-5)
    assert not np.any(np.isnan(np.asarray(f_curve)))
    # The first maximum of the returned curve; it is a maximum of the exact curve to
    # rounding (equal ratios from different counts may round apart in float32).
    curve = np.asarray(f_curve)
    chosen = int(np.flatnonzero(curve == curve.max())[0])
    assert float(best) == GRID[chosen]
    assert expected[chosen] == pytest.approx(expected.max(), rel=1e-5)


def test_select_threshold_separating_case_and_degenerate_sets():
    confidence = np.array([0.4, 0.5, 0.9, 0.95], np.float32)
    correct = np.array([False, False, True, True])
    thresholds = np.array([0.3, 0.6, 0.92, 1.0], np.float32)
    best, f_curve = theory.select_threshold(confidence, correct, thresholds)
    # t = 0.3 sends nothing (0/0 -> 0); t = 0.6 sends both wrong and no correct: +inf.
    np.testing.assert_array_equal(np.asarray(f_curve)[:2], [0.0, np.inf])
    assert float(best) == pytest.approx(0.6)
    _, all_correct = theory.select_threshold(confidence, np.ones(4, bool), thresholds)
    assert np.all(np.isfinite(np.asarray(all_correct)))


def test_select_threshold_mask_vmap_and_no_recompile():
    rng = np.random.default_rng(1)
    confidence = rng.uniform(0.34, 1.0, (3, 50)).astype(np.float32)
    correct = rng.random((3, 50)) < 0.7
    thresholds = np.linspace(0.4, 1.0, 13).astype(np.float32)
    best, curves = theory.select_threshold(confidence, correct, thresholds)
    chex.assert_shape((best, curves), ((3,), (3, 13)))
    vmapped = jax.vmap(theory.select_threshold, (0, 0, None))(confidence, correct, thresholds)
    chex.assert_trees_all_close(vmapped, (best, curves))
    mask = np.arange(50) < 30
    _, masked = theory.select_threshold(confidence[0], correct[0], thresholds, mask=mask)
    _, subset = theory.select_threshold(confidence[0, :30], correct[0, :30], thresholds)
    chex.assert_trees_all_close(masked, subset)
    before = theory._select_threshold._cache_size()
    theory.select_threshold(confidence[1], correct[1], thresholds, mask=mask)
    assert theory._select_threshold._cache_size() == before
