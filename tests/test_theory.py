"""Theorems 1 and 2 and DL-Cooper's eq. 7 threshold choice (jaxtrail.theory)."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxtrail import theory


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


def _f_reference(confidence, correct, thresholds, smoothing=0.0, min_count=None):
    """Eq. 7 by the definition, one threshold at a time (the gate sends psi < t, all at t >= 1).

    With ``min_count``, the second value is the candidates of that least count (each of the
    four counts >= max(min_count, 1); else the interior thresholds; else all) instead of
    the interior ones."""
    out, interior, supported = [], [], []
    n_c, n_w = correct.sum(), (~correct).sum()
    k = max(min_count or 1, 1)
    for t in thresholds:
        sent = (confidence < t) | (t >= 1)
        c, w = np.sum(sent[correct]), np.sum(sent[~correct])
        interior.append(0 < c < n_c and 0 < w < n_w)
        supported.append(min(c, n_c - c, w, n_w - w) >= k)
        if smoothing > 0:
            out.append((n_c - c + smoothing) * (w + smoothing) / ((c + smoothing) * (n_w - w + smoothing)))
            continue
        cl = c / n_c if n_c else 0.0
        wl = w / n_w if n_w else 0.0
        num, den = (1 - cl) * wl, cl * (1 - wl)
        out.append(num / den if den > 0 else (np.inf if num > 0 else 0.0))
    if min_count is None:
        return np.asarray(out), np.asarray(interior)
    candidates = supported if any(supported) else interior if any(interior) else [True] * len(interior)
    return np.asarray(out), np.asarray(candidates)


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
    best, f_curve = theory.select_threshold(confidence, correct, GRID, smoothing=0.0, interior_only=False)
    expected, _ = _f_reference(confidence, correct, GRID)
    np.testing.assert_allclose(np.asarray(f_curve), expected, rtol=1e-5)
    assert not np.any(np.isnan(np.asarray(f_curve)))
    # The first maximum of the returned curve; it is a maximum of the exact curve to
    # rounding (equal ratios from different counts may round apart in float32).
    curve = np.asarray(f_curve)
    chosen = int(np.flatnonzero(curve == curve.max())[0])
    assert float(best) == GRID[chosen]
    assert expected[chosen] == pytest.approx(expected.max(), rel=1e-5)
    # The default (the pipeline's): smoothed counts, first maximum among the thresholds where each
    # count holds at least EQ7_MIN_COUNT decisions (else the interior ones, else all); and with
    # min_count 1 (or 0), today's interior rule.
    for min_count in (theory.EQ7_MIN_COUNT, 3, 1, 0):
        kwargs = {} if min_count == theory.EQ7_MIN_COUNT else {"min_count": min_count}
        best, f_curve = theory.select_threshold(confidence, correct, GRID, **kwargs)
        smoothed, candidates = _f_reference(confidence, correct, GRID, smoothing=theory.EQ7_SMOOTHING,
                                            min_count=min_count)
        np.testing.assert_allclose(np.asarray(f_curve), smoothed, rtol=1e-5)
        i = int(np.flatnonzero(GRID == float(best))[0])
        assert candidates[i]
        assert smoothed[i] == pytest.approx(np.where(candidates, smoothed, -np.inf).max(), rel=1e-5)


def test_eq7_choice_constructed_case():
    # 8 wrong ground decisions with psi 0.41..0.48 and 0.81..0.84 (4 each), 20 correct ones with psi
    # 0.45 and 0.55..0.99. At t = 0.42 eq. 7 as written is +inf (one wrong sent, no correct): a
    # single sample decides. Among interior thresholds (0 < CL < 1, 0 < WL < 1) eq. 7 as written
    # peaks at t = 0.46 (CL = 1/20, WL = 4/8: f = 19); the smoothed choice is checked against the
    # brute-force reference.
    wrong = np.array([0.41, 0.42, 0.43, 0.44, 0.81, 0.82, 0.83, 0.84], np.float32)
    correct_psi = np.concatenate([[0.45], np.linspace(0.55, 0.99, 19)]).astype(np.float32)
    confidence = np.concatenate([wrong, correct_psi])
    correct = np.concatenate([np.zeros(8, bool), np.ones(20, bool)])
    grid = np.round(np.linspace(0.0, 1.0, 101), 6)
    _, exact_all = theory.select_threshold(confidence, correct, grid, smoothing=0.0, interior_only=False)
    assert float(grid[int(np.argmax(np.asarray(exact_all)))]) == pytest.approx(0.42)  # +inf, degenerate
    choice = theory.eq7_choice(confidence, correct, grid)
    assert choice["threshold_exact"] == pytest.approx(0.46)
    smoothed, interior = _f_reference(confidence, correct, grid.astype(np.float32), smoothing=0.5)
    expected = float(grid[int(np.argmax(np.where(interior, smoothed, -np.inf)))])
    assert choice["threshold"] == pytest.approx(expected)
    assert choice["interior"] == interior.tolist() and choice["n_correct"] == 20 and choice["n_wrong"] == 8
    # The default of select_threshold is the choice the pipeline uses.
    best, _ = theory.select_threshold(confidence, correct, grid)
    assert float(best) == pytest.approx(choice["threshold"])


def _outlier_case():
    """200 correct ground decisions (100 with psi in 0.30..0.79, 100 in 0.97..0.999) and 46 wrong
    ones: 40 with psi in 0.352..0.695 and a cluster of 6 in [0.80, 0.81). Every threshold above
    0.80 sends every wrong decision. The outlier: one more wrong decision, psi 0.935."""
    correct_psi = np.concatenate([np.linspace(0.30, 0.79, 100), np.linspace(0.97, 0.999, 100)])
    wrong_psi = np.concatenate([np.linspace(0.352, 0.695, 40), np.linspace(0.801, 0.806, 6)])
    confidence = np.concatenate([correct_psi, wrong_psi]).astype(np.float32)
    correct = np.arange(confidence.size) < correct_psi.size
    return confidence, correct, np.float32(0.935)


def test_eq7_min_count_ignores_a_single_wrong_decision():
    confidence, correct, outlier = _outlier_case()
    with_outlier = np.append(confidence, outlier), np.append(correct, False)
    grid = np.round(np.linspace(0.0, 1.0, 101), 6)
    # Today's rule (least count 1, or 0): without the outlier the candidates stop at 0.80 (above it
    # every wrong decision is sent) and eq. 7 picks 0.70, past the 40 wrong decisions; with it,
    # 0.81..0.93 keep that one wrong decision, become candidates, and the choice jumps to 0.81,
    # set by that single decision.
    for old in (0, 1):
        before = theory.eq7_choice(confidence, correct, grid, min_count=old)
        after = theory.eq7_choice(*with_outlier, grid, min_count=old)
        assert before["threshold"] == pytest.approx(0.70) and after["threshold"] == pytest.approx(0.81)
        assert after["wrong_kept"] == 1 and before["candidate_rule"] == "min_count"
        assert before["candidates"] == before["interior"]  # 0 and 1 are the interior rule
    # The least count 5: a threshold must keep at least 5 wrong decisions, so 0.81..0.93 are no
    # candidates with or without the outlier, and the choice stays at 0.70 (keeping 6, or 7).
    before = theory.eq7_choice(confidence, correct, grid, min_count=5)
    after = theory.eq7_choice(*with_outlier, grid, min_count=5)
    assert before["threshold"] == after["threshold"] == pytest.approx(0.70)
    assert (before["wrong_kept"], after["wrong_kept"]) == (6, 7)
    assert after["threshold_interior"] == pytest.approx(0.81)  # the old rule, reported beside
    assert after["min_count"] == 5 and after["candidate_rule"] == "min_count"
    assert after["edge"] is None and after["note"] is None  # a maximum of f inside the candidates
    old_rule = theory.eq7_choice(*with_outlier, grid, min_count=1)
    assert old_rule["note"] == "it keeps 1 wrong decision(s): one decision sets the threshold"
    # The default is the least count 5, and select_threshold agrees with eq7_choice.
    assert theory.EQ7_MIN_COUNT == 5
    assert theory.eq7_choice(*with_outlier, grid)["threshold"] == pytest.approx(0.70)
    for m in (0, 1, 5):
        best, _ = theory.select_threshold(*with_outlier, grid, min_count=m)
        assert float(best) == pytest.approx(theory.eq7_choice(*with_outlier, grid, min_count=m)["threshold"])


def test_eq7_choice_counts_the_decisions_beside_the_choice():
    confidence, correct, outlier = _outlier_case()
    confidence, correct = np.append(confidence, outlier), np.append(correct, False)
    grid = np.round(np.linspace(0.0, 1.0, 101), 6)
    sent = (confidence[None] < grid[:, None].astype(np.float32)) | (grid[:, None] >= 1)
    wrong_sent, correct_sent = sent[:, ~correct].sum(1), sent[:, correct].sum(1)
    for m in (5, 1):
        choice = theory.eq7_choice(confidence, correct, grid, min_count=m)
        assert choice["wrong_sent"] == wrong_sent.tolist() and choice["correct_sent"] == correct_sent.tolist()
        assert choice["wrong_sent_at_choice"] + choice["wrong_kept"] == choice["n_wrong"] == 47
        i = int(np.flatnonzero(np.isclose(grid, choice["threshold"]))[0])
        for side, j in (("previous", i - 1), ("next", i + 1)):
            total = wrong_sent + correct_sent
            assert choice["neighbours"][side] == {"threshold": pytest.approx(grid[j]),
                                                  "n_decisions": int(abs(total[j] - total[i])),
                                                  "n_wrong": int(abs(wrong_sent[j] - wrong_sent[i]))}
    # By hand: the old rule's 0.81 keeps only the outlier; the step from 0.80 sent the cluster of 6.
    assert choice["neighbours"]["previous"] == {"threshold": pytest.approx(0.80), "n_decisions": 6, "n_wrong": 6}
    assert choice["neighbours"]["next"]["n_wrong"] == 0
    # The ends of the grid have one neighbour.
    assert theory._neighbours(grid, wrong_sent + correct_sent, wrong_sent, 0)["previous"] is None
    # A least count no threshold meets falls back to the interior rule, and says so.
    fallback = theory.eq7_choice(confidence, correct, grid, min_count=30)
    assert fallback["candidate_rule"] == "interior" and fallback["candidates"] == fallback["interior"]
    # A least count that draws the candidates' upper bound below f's maximum: the bound sets the
    # threshold (each candidate keeps at least 12 wrong decisions, so the cluster above 0.80 stays out).
    bound = theory.eq7_choice(confidence, correct, grid, min_count=12)
    assert bound["edge"] == "upper" and "not a maximum of f inside the candidates" in bound["note"]
    assert bound["wrong_kept"] >= 12 and max(np.asarray(grid)[bound["candidates"]]) == bound["threshold"]
    assert fallback["threshold"] == pytest.approx(fallback["threshold_interior"])
    with pytest.raises(ValueError, match="min_count"):
        theory.eq7_choice(confidence, correct, grid, min_count=-1)
    with pytest.raises(ValueError, match="min_count"):
        theory.select_threshold(confidence, correct, grid, min_count=1.5)


def test_gate_rates_and_two_rate_identity_constructed():
    # 10 samples: ground right on the first 6; psi; the fused head right on 0, 1, 6, 7.
    confidence = np.array([0.9, 0.5, 0.95, 0.4, 0.99, 0.8, 0.45, 0.6, 0.97, 0.3], np.float32)
    ground_correct = np.arange(10) < 6
    fused_correct = np.isin(np.arange(10), [0, 1, 6, 7])
    r = theory.gate_rates(confidence, ground_correct, fused_correct, 0.7)
    # Sent at t = 0.7: samples 1, 3 (correct), 6, 7, 9 (wrong).
    assert float(r.G) == pytest.approx(0.6) and float(r.mu) == pytest.approx(0.5)
    assert float(r.p_c) == pytest.approx(2 / 6) and float(r.p_w) == pytest.approx(1 / 4)
    assert float(r.F_c) == pytest.approx(1 / 2) and float(r.F_w) == pytest.approx(2 / 3)
    assert float(r.F) == pytest.approx(0.4)
    # Kept correct 0, 2, 4, 5; fused right 1, 6, 7: H = 7 / 10.
    assert float(r.H) == pytest.approx(0.7)
    assert float(theory.theorem1_two_rate(r.G, r.p_c, r.p_w, r.F_c, r.F_w)) == pytest.approx(0.7)
    # The papers' single p (= p_w) for both errors misses it: 0.6*0.75 + 0.6*0.25*0.4 + 0.4*0.75*0.4.
    assert float(theory.theorem1_accuracy(r.G, r.p_w, r.F)) == pytest.approx(0.45 + 0.06 + 0.12)
    # t = 1 sends everything: H = F.
    assert float(theory.gate_rates(confidence, ground_correct, fused_correct, 1.0).H) == pytest.approx(0.4)


def test_theorem2_papers_against_reuse_constructed():
    # l_g = 1 ms, l_extra = 3 ms: always fusing costs l_f = 4 ms; mu = 0.8.
    papers = float(theory.theorem2_latency(1e-3, 0.8, 4e-3))
    reuse = float(theory.theorem2_reuse_latency(1e-3, 0.8, 3e-3))
    assert papers == pytest.approx(4.2e-3) and reuse == pytest.approx(3.4e-3)
    assert float(theory.theorem2_max_fusion_rate(1e-3, 4e-3)) == pytest.approx(0.75)  # 0.8 is not below
    assert papers - reuse == pytest.approx(0.8 * 1e-3)  # the papers' formula counts l_g again per fused decision


def test_select_threshold_separating_case_and_degenerate_sets():
    confidence = np.array([0.4, 0.5, 0.9, 0.95], np.float32)
    correct = np.array([False, False, True, True])
    thresholds = np.array([0.3, 0.6, 0.92, 1.0], np.float32)
    best, f_curve = theory.select_threshold(confidence, correct, thresholds, smoothing=0.0, interior_only=False)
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


def test_the_kernels_run_inside_the_callers_jit_vmap_and_grad():
    """Eq. 7's choice and Theorems 1 and 2 trace into a user's program: jitted and vmapped they
    give the eager results, and Theorem 1's prediction has the gradient its formula gives."""
    rng = np.random.default_rng(0)
    confidence = rng.uniform(0.34, 1.0, 300).astype(np.float32)
    correct = rng.random(300) < confidence
    grid = np.linspace(0.0, 1.0, 21, dtype=np.float32)
    eager, curve = theory.select_threshold(confidence, correct, grid)
    jitted, jitted_curve = jax.jit(lambda c, k: theory.select_threshold(c, k, grid))(confidence, correct)
    assert float(jitted) == float(eager)
    np.testing.assert_allclose(np.asarray(jitted_curve), np.asarray(curve), rtol=1e-6)
    both = jax.jit(jax.vmap(lambda c, k: theory.select_threshold(c, k, grid)[0]))(
        np.stack([confidence, confidence[::-1]]), np.stack([correct, correct[::-1]]))
    assert float(both[0]) == float(eager)
    # Theorem 1's H as a function of G: jax.grad against a central difference.
    h = lambda G: theory.theorem1_accuracy(G, 0.1, 0.9)  # noqa: E731
    step = 1e-3
    numeric = (float(h(0.8 + step)) - float(h(0.8 - step))) / (2 * step)
    assert float(jax.grad(h)(0.8)) == pytest.approx(numeric, abs=1e-3)
    latency = jax.jit(jax.vmap(lambda mu: theory.theorem2_latency(0.1, mu, 0.5)))(jnp.linspace(0.0, 1.0, 5))
    np.testing.assert_allclose(np.asarray(latency), [float(theory.theorem2_latency(0.1, m, 0.5))
                                                     for m in np.linspace(0.0, 1.0, 5)], rtol=1e-6)
