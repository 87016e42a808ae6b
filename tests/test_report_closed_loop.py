"""The closed loop's paired comparisons and its "What this shows" rule, on constructed numbers."""

import numpy as np
import pytest

from jaxtrail.drive import compare
from jaxtrail.report.sections import closed_loop


def _q(value, diff=None, low=None, high=None):
    return {"value": value, "diff": diff, "low": low, "high": high}


def _row(policy, recovered, resolved, rate, per_100m, combo=None, threshold=0.0):
    return {"policy": policy, "combo": combo, "threshold": threshold, "latency": "measured", "episodes": 16,
            "recovered": recovered, "resolved": resolved, "recovery_rate": rate, "interventions_per_100m": per_100m,
            "disturbance_interventions_per_100m": _q(1.0), "other_interventions_per_100m": _q(0.5)}


def _section(rows, oracle=None, papers=None):
    course = {"name": "zigzag300", "paired": rows, "fused_latency_s": 0.0062,
              "oracle_recovery": oracle, "oracle_latency_s": 0.0062,
              "oracle_recovery_papers": papers, "oracle_latency_papers_s": 1.92}
    return {"courses": [course], "level": 0.95, "latencies": {"main": {"profile": "measured"}}}


def _rec(recovered, resolved):
    return {"recovered": recovered, "resolved": resolved, "rate": recovered / resolved}


def test_the_paragraph_ranks_only_intervals_clear_of_zero():
    rows = [_row("ground", 2, 40, _q(0.05), _q(1.5)),
            # recovers more (interval above zero) and fewer interventions (below zero): pays
            _row("gated", 14, 40, _q(0.35, 0.30, 0.12, 0.47), _q(1.0, -0.5, -0.9, -0.1), "svm_decision", 0.8),
            # recovery interval holds zero, more interventions: costs
            _row("always", 5, 40, _q(0.125, 0.075, -0.05, 0.2), _q(2.0, 0.5, 0.1, 0.9), "svm_decision", 1.0),
            # both intervals hold zero
            _row("aerial", 3, 40, _q(0.075, 0.025, -0.1, 0.15), _q(1.6, 0.1, -0.3, 0.5))]
    text = closed_loop.what_this_shows(_section(rows, _rec(38, 40), _rec(10, 40)))
    assert text.startswith("**What this shows.**")
    assert "ground alone recovered from 2 of 40 disturbances (5%)" in text
    assert "gated svm_decision @0.80 (measured) recovered more (35%, +30 pts [+12, +47])" in text
    assert ("always svm_decision (measured) and aerial (measured) cannot be told from it (the 95% intervals of the "
            "differences hold zero: not a ranking)") in text
    assert "no row recovers more" not in text
    assert "gated svm_decision @0.80 (measured) fewer (1.00, -0.50 [-0.90, -0.10])" in text
    assert "always svm_decision (measured) more (2.00, +0.50 [+0.10, +0.90])" in text
    assert "aerial (measured) no difference shown (the intervals hold zero)" in text
    assert "fusion pays for gated svm_decision @0.80 (measured)" in text
    assert "fusion does not pay for always svm_decision (measured): worse than ground alone on a measure" in text
    assert "the disturbed oracle recovered 38/40 (95%) on zigzag300 at 6.20 ms and 10/40 (25%) at the papers' 1.92 s" in text
    assert "At the papers' latency fewer recover even with a perfect classifier" in text
    # a drive at the papers' latencies: one oracle latency, said once
    section = _section(rows, _rec(10, 40), _rec(10, 40))
    section["courses"][0]["oracle_latency_s"] = 1.92
    text = closed_loop.what_this_shows(section)
    assert "recovered 10/40 (25%) on zigzag300 at 1920.00 ms." in text and "at the papers' 1.92 s" not in text
    mixed = [rows[0], _row("always", 14, 40, _q(0.35, 0.30, 0.12, 0.47), _q(2.0, 0.5, 0.1, 0.9), "svm_decision", 1.0)]
    assert "fusion is mixed for always svm_decision (measured): better than ground alone on one measure" in (
        closed_loop.what_this_shows(_section(mixed)))


def test_the_paragraph_says_when_nothing_is_shown():
    rows = [_row("ground", 0, 30, _q(0.0), _q(1.5)),
            _row("gated", 1, 30, _q(0.033, 0.033, -0.03, 0.1), _q(1.4, -0.1, -0.4, 0.2), "svm_decision", 0.8),
            _row("always", 0, 0, _q(None), _q(1.5, 0.0, -0.2, 0.2), "svm_decision", 1.0)]
    text = closed_loop.what_this_shows(_section(rows))
    assert "no row recovers more than ground alone by an interval clear of zero" in text
    assert "always svm_decision (measured) give no interval" in text
    assert ("fusion shows no gain for gated svm_decision @0.80 (measured) and always svm_decision (measured): neither "
            "measure differs from ground alone by an interval clear of zero") in text
    assert "pays for" not in text and "(fused decisions 6.20 ms at most on average)" in text
    assert "At the papers' latency" not in text
    assert closed_loop.what_this_shows({"courses": [{"name": "x", "paired": []}]}) == ""


def test_paired_differences_and_their_interval_come_from_the_same_episodes():
    """Row 1 recovers one more disturbance than ground alone in every episode: the pooled
    difference is exact, and since every replicate shifts the same way its interval lies above
    zero; a row equal to ground alone gets a zero difference with a zero-width interval."""
    e = 16
    recovered = np.stack([np.zeros(e), np.ones(e), np.zeros(e)])
    failed = np.stack([np.full(e, 2.0), np.ones(e), np.full(e, 2.0)])
    interventions = failed + np.stack([np.ones(e), np.zeros(e), np.ones(e)])
    values = {"recovered": recovered, "failed": failed, "interventions": interventions, "metres": np.full((3, e), 50.0)}
    out = compare.paired(values, [0, 0, 0], n_boot=200)
    assert out[0]["recovery_rate"] == {"value": 0.0, "diff": None, "low": None, "high": None}
    r = out[1]["recovery_rate"]
    assert r["value"] == pytest.approx(0.5) and r["diff"] == pytest.approx(0.5) and r["low"] > 0
    i = out[1]["interventions_per_100m"]
    assert i["value"] == pytest.approx(2.0) and i["diff"] == pytest.approx(-4.0) and i["high"] < 0
    assert out[1]["disturbance_interventions_per_100m"]["value"] == pytest.approx(2.0)
    assert out[1]["other_interventions_per_100m"]["value"] == pytest.approx(0.0)
    assert out[0]["other_interventions_per_100m"]["value"] == pytest.approx(2.0)
    same = out[2]["interventions_per_100m"]
    assert same["diff"] == pytest.approx(0.0) and same["low"] == pytest.approx(0.0) == same["high"]
    assert compare.verdict(r, "higher") == "better" and compare.verdict(i, "lower") == "better"
    assert compare.verdict(same, "lower") == "same" and compare.verdict(None, "lower") is None
    with pytest.raises(ValueError, match="references"):
        compare.paired(values, [0, 0])


def test_each_row_is_compared_with_ground_alone_of_its_latency_profile():
    from jaxtrail.stages.drive import reference_rows

    meta = [{"policy": p, "latency": lat} for p, lat in (("ground", "measured"), ("aerial", "measured"),
                                                          ("gated", "measured"), ("ground", "papers"),
                                                          ("grid", "papers"), ("always", "other"))]
    assert reference_rows(meta) == [0, 0, 0, 3, 3, 0]
    assert reference_rows([{"policy": "aerial", "latency": "measured"}]) == [0]
