"""``jaxtrail drive``'s bad inputs get clear errors before anything runs."""

import json

import pytest

from jaxtrail import cli


def _error(capsys, argv) -> str:
    with pytest.raises(SystemExit) as stop:
        code = cli.main(argv)
        raise SystemExit(code)
    assert stop.value.code != 0
    return " ".join(capsys.readouterr().err.split())  # tyro wraps its messages


def test_no_finished_run_is_named(tmp_path, capsys):
    err = _error(capsys, ["drive", "--run", str(tmp_path), "--out", str(tmp_path / "d")])
    assert "stages.json does not exist" in err and str(tmp_path) in err


def test_a_run_without_the_stages_is_named(tmp_path, capsys):
    (tmp_path / "stages.json").write_text(json.dumps({"out": str(tmp_path), "stages": {"data": "x"}}))
    err = _error(capsys, ["drive", "--run", str(tmp_path), "--out", str(tmp_path / "d")])
    assert "names no train_ground stage" in err


@pytest.mark.parametrize("flags, message", [
    (["--course", "loop"], "unknown or no course(s) ['loop']"),
    (["--episodes", "0"], "drive.episodes: must be an integer >= 1, got 0"),
    (["--policies", "random"], "unknown or no policy(ies) ['random']"),
    (["--thresholds", "1.5"], "drive.threshold_grid: thresholds must be in [0, 1]"),
    (["--disturbances", "-1"], "drive.disturbance_rate: must be >= 0, got -1.0"),
    (["--disturbance-deg", "80", "70"], "drive.disturbance_deg: expected two angles 0 < low <= high <= 180"),
    (["--heading-hold", "-2"], "drive.heading_hold_s: must be >= 0"),
])
def test_bad_settings_are_named(tmp_path, capsys, flags, message):
    stages = {n: str(tmp_path / n) for n in ("train_ground", "train_aerial", "extract", "fuse", "latency")}
    (tmp_path / "stages.json").write_text(json.dumps({"out": str(tmp_path), "stages": stages}))
    err = _error(capsys, ["drive", "--run", str(tmp_path), "--out", str(tmp_path / "d"), *flags])
    assert message in err
