"""``jaxtrail reproduce --estimate``: measured steps projected to a whole run (jaxtrail.estimate)."""

import dataclasses
import itertools

import pytest

from jaxtrail import configs, estimate, paper, train

#: Compile- or render-bound: in the whole suite, not in the fast tier (pytest -m "not slow").
pytestmark = pytest.mark.slow


def _check_consistent(est: estimate.Estimate, cfg: configs.RunConfig):
    sizes = est.config["splits"]
    tcfg = cfg.classifier.train
    steps_per_epoch = train.make_trainer(tcfg, sizes["train"]).steps_per_epoch
    for device in est.devices:
        names = [s.name for s in device.stages]
        assert names == ["data", "train_ground", "train_aerial", "extract"]
        for s in device.stages:
            assert s.calls > 0 and s.call_seconds > 0 and s.seconds > 0, s
            assert s.seconds == pytest.approx(s.calls * s.call_seconds)
        assert device.total_seconds == pytest.approx(sum(s.seconds for s in device.stages))
        for view in train.VIEWS:
            assert device.stage(f"train_{view}").calls == tcfg.epochs * steps_per_epoch
        assert device.stage("train_ground").call_seconds == device.stage("train_aerial").call_seconds
        assert device.stage("extract").calls == 2 * sum(-(-n // estimate.EXTRACT_BATCH) for n in sizes.values())
        assert device.train_images_per_second == pytest.approx(tcfg.batch_size / device.stage("train_ground").call_seconds)
        assert device.measure_seconds > 0
    as_dict = est.to_dict()
    assert as_dict["devices"][0]["total_seconds"] == pytest.approx(est.devices[0].total_seconds)


def test_estimate_measures_the_quick_profile_on_this_machine():
    """The real steps run (compiled, at the profile's sizes); the clock is a counter, so the
    projection's arithmetic is checked without reading wall-clock time (that is
    ``jaxtrail reproduce --estimate``'s job)."""
    cfg = configs.quick()
    ticks = itertools.count()
    est = estimate.estimate(cfg, steps=1, platforms=("cpu",), clock=lambda: float(next(ticks)))
    assert [d.platform for d in est.devices] == ["cpu"]
    assert est.config["splits"] == {"train": 2880, "fusion": 1140, "test": 1220}
    _check_consistent(est, cfg)
    text = estimate.format_estimate(est)
    assert "train_ground" in text and "total" in text and "Tesla K80" in text and "60 h" in text


def test_the_paper_profile_projects_90_epochs_of_its_steps(monkeypatch):
    """The arithmetic on the papers' sizes, with the measurements replaced by fixed times."""
    monkeypatch.setattr(estimate, "measure_train_step", lambda cfg, **_: 2.0)
    monkeypatch.setattr(estimate, "measure_extract_batch", lambda cfg, **_: 0.5)
    monkeypatch.setattr(estimate, "measure_render", lambda cfg, **_: 1.6)
    cfg = configs.paper_profile()
    ticks = itertools.count()  # the measurement's own duration on a counter, not wall-clock time
    est = estimate.estimate(cfg, platforms=("cpu",), clock=lambda: float(next(ticks)))
    _check_consistent(est, cfg)
    assert est.config["splits"]["train"] == 15_120 and est.config["image_size"] == [224, 224]
    device = est.devices[0]
    # 15,120 // 64 = 236 steps, in whole chunks of 16: 224 a epoch (as the classifier stage's fit runs them).
    assert device.stage("train_ground").calls == 90 * 224
    assert device.stage("train_ground").seconds == 90 * 224 * 2.0
    assert device.stage("extract").calls == 2 * (237 + 113 + 76)
    assert device.stage("data").calls == -(-(15_120 + 7_172 + 4_808) // estimate.RENDER_PAIRS)
    assert est.paper_time == paper.TRAINING_TIME
    assert "h" in estimate.format_estimate(est)


def test_estimate_names_what_it_cannot_project():
    with pytest.raises(ValueError, match="steps: must be >= 1"):
        estimate.estimate(configs.quick(), steps=0)
    manual = configs.replace(configs.quick(), {"data.manual_dir": "pairs"})
    with pytest.raises(ValueError, match="data.manual_dir: --estimate needs the split sizes"):
        estimate.estimate(manual)
    with pytest.raises(ValueError, match="platforms: no 'tpu' device"):
        estimate.estimate(configs.quick(), platforms=("tpu",))


def test_time_epoch_trains_one_epoch_through_fit(tmp_path, monkeypatch):
    tiny = dataclasses.replace(configs.quick().classifier.train, batch_size=32)
    cfg = configs.replace(configs.quick(), {"classifier.train": tiny})
    monkeypatch.setattr(estimate, "split_sizes", lambda cfg: {"train": 64})
    epoch = estimate.time_epoch(cfg, out_dir=str(tmp_path), progress=False)
    assert epoch["examples"] == 64 and epoch["epochs"] == tiny.epochs
    assert epoch["seconds"] > 0 and epoch["images_per_second"] == pytest.approx(64 / epoch["seconds"])
    assert epoch["projected_seconds"] == pytest.approx(tiny.epochs * epoch["seconds"])
    assert "images/s" in estimate.format_epoch(epoch)
    assert not list(tmp_path.iterdir())  # the throwaway run is gone
