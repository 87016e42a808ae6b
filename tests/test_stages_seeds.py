"""The classifier-seeds stage's summary and its report section, on constructed numbers."""

import pytest

from jaxtrail import configs
from jaxtrail.report.sections import classifier_seeds
from jaxtrail.stages import seeds


def _row(seed, ground, aerial):
    (g_all, g_basic, g_lim), (a_all, a_basic, a_lim) = ground, aerial
    return {"seed": seed, "num_examples": 10, "num_limited_view": 4,
            "ground_accuracy": g_all, "ground_accuracy_basic": g_basic, "ground_accuracy_limited_view": g_lim,
            "aerial_accuracy": a_all, "aerial_accuracy_basic": a_basic, "aerial_accuracy_limited_view": a_lim}


ROWS = [_row(0, (0.7, 0.9, 0.4), (0.8, 0.8, 0.8)), _row(1, (0.6, 0.8, 0.3), (0.75, 0.7, 0.825)),
        _row(2, (0.65, 0.85, 0.35), (0.7, 0.75, 0.625))]


def test_spread_is_mean_sample_std_and_range():
    out = seeds.spread([0.7, 0.6, 0.65])
    assert out["mean"] == pytest.approx(0.65) and out["std"] == pytest.approx(0.05)
    assert (out["min"], out["max"]) == (0.6, 0.7)
    assert seeds.spread([0.5])["std"] is None
    with pytest.raises(ValueError, match="at least one"):
        seeds.spread([])
    summary = seeds.summarize(ROWS)
    assert summary["ground"]["limited_view"]["values"] == [0.4, 0.3, 0.35]
    assert set(summary["aerial"]) == {"all", "basic", "limited_view"}


def test_the_section_gives_each_seeds_fall_and_counts_where_the_ground_falls_further():
    c = classifier_seeds.summarize({"per_seed": ROWS})
    assert c["seeds"] == [0, 1, 2]
    assert c["drop"]["ground"] == pytest.approx([0.5, 0.5, 0.5])
    assert c["drop"]["aerial"] == pytest.approx([0.0, -0.125, 0.125])
    text = classifier_seeds.render({"classifier_seeds": c})
    assert "ground robot's fall from basic to limited-view pairs is 50.0 to 50.0 points" in text
    assert "aerial robot's fall from basic to limited-view pairs is -12.5 to 12.5 points" in text
    assert "falls further than the aerial robot for 3 of 3 seeds" in text
    assert "| ground | limited-view pairs | 40.0 / 30.0 / 35.0 | 30.0 to 40.0 |" in text

    one = classifier_seeds.render({"classifier_seeds": classifier_seeds.summarize(None)})
    assert "`classifier.seeds` = 1" in one and "not measured" in one
    with pytest.raises(ValueError, match="per_seed rows disagree on 'aerial_accuracy_basic'"):
        bad = [dict(ROWS[0]), {k: v for k, v in ROWS[1].items() if k != "aerial_accuracy_basic"}]
        classifier_seeds.summarize({"per_seed": bad})


def test_the_seed_count_is_validated_and_keeps_the_runs_own_classifiers_cached():
    from jaxtrail import pipeline

    with pytest.raises(ValueError, match="classifier.seeds: expected an int >= 1, got 0"):
        configs.ClassifierConfig(seeds=0)
    base = configs.quick()
    more = configs.replace(base, {"classifier.seeds": 3})
    for name in ("train_ground", "train_aerial"):
        assert pipeline.stage_config(base, name) == pipeline.stage_config(more, name)
    assert pipeline.stage_config(base, "seeds") != pipeline.stage_config(more, "seeds")
