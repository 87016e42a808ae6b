"""experiments/faults.py's comparison: timings left out, everything else compared (and a change found)."""

import importlib.util
import json
import sys
import time
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def faults():
    spec = importlib.util.spec_from_file_location("experiment_faults", REPO / "experiments" / "faults.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    yield module
    sys.modules.pop(spec.name, None)


def _results(root: Path, l_g: float, latency: list[float]) -> dict:
    return {
        "overview": {"inputs": {"predictions_dir": f"{root}/fuse-abc"}, "n_test": 1220},
        "table3": {"rows": [{"name": "ground", "mean": 0.8277778, "per_seed": [0.8277778]},
                            {"name": "svm_decision", "mean": 0.9211111, "per_seed": [0.92, 0.9222]}]},
        "theorem2": {"threshold": 0.87, "source": "measured", "rows": [
            {"input": "decision", "mu": 0.55, "l_g": l_g, "l_f": 10 * l_g, "bound": 1 - l_g / (10 * l_g + l_g),
             "condition_holds": l_g < 1e-3, "measured_s": 5 * l_g, "follows": "reuse" if l_g < 1e-3 else "papers"}]},
        "latency": {"source": f"{root}/latency-abc/latency.json",
                    "series": [{"name": "decision_gated", "latency_s": latency, "mean_s": float(np.mean(latency)),
                                "fusion_rate": 0.55, "n_decisions": len(latency)}],
                    "summary": {"gated_over_always_decision": latency[0] / 0.007},
                    "link": {"round_trip_s": 0.005}, "transfer": [{"input": "decision", "transfer_s": 0.0050048}]},
    }


def _run(root: Path, l_g: float, latency: list[float], seconds: float) -> Path:
    root.mkdir()
    (root / "results.json").write_text(json.dumps(_results(root, l_g, latency)))
    fuse = root / "fuse-abc"
    fuse.mkdir()
    np.savez(fuse / "test.npz", prob=np.linspace(0, 1, 12, dtype=np.float32).reshape(4, 3), label=np.arange(4))
    (fuse / "manifest.json").write_text(json.dumps({"combos": [{"name": "svm_decision", "fit_seconds": [seconds],
                                                                "compile_seconds": seconds}],
                                                    "features_dir": f"{root}/extract-abc", "threshold": 0.87}))
    (fuse / "DONE.json").write_text(json.dumps({"stage": "fuse", "inputs": [f"{root}/extract-abc"],
                                                "seconds": seconds}))
    (root / "figures").mkdir()
    (root / "figures" / "fig5_limited_view.png").write_bytes(b"\x89PNG same")
    (root / "figures" / "fig12_latency.png").write_bytes(f"\x89PNG {seconds}".encode())
    return root


@pytest.fixture
def runs(tmp_path):
    """Two runs that differ only in timings and where they live."""
    return (_run(tmp_path / "reference", 6.9e-4, [0.0068, 0.0009], 67.0),
            _run(tmp_path / "trial-01", 1.2e-3, [0.0071, 0.0011], 81.5))


def test_doc_names_the_command(faults):
    assert faults.__doc__.startswith("python experiments/faults.py --trials 10")
    assert "quick profile" in faults.__doc__


def test_timings_and_run_folders_are_left_out(faults, runs):
    reference, trial = runs
    assert faults.compare_results(reference, trial) is None
    assert faults.compare_outputs(reference, trial) is None
    kept = faults.scrub(json.loads((reference / "results.json").read_text()),
                        faults.timing_patterns("results.json"), str(reference))
    assert kept["theorem2"]["rows"] == [{"input": "decision", "mu": 0.55}]
    assert kept["latency"]["series"][0] == {"name": "decision_gated", "fusion_rate": 0.55, "n_decisions": 2}
    assert kept["latency"]["link"] == {"round_trip_s": 0.005}  # modelled, not measured: compared
    assert kept["table3"]["rows"][1]["per_seed"] == [0.92, 0.9222]  # accuracies stay
    assert kept["overview"]["inputs"]["predictions_dir"] == "<out>/fuse-abc"


@pytest.mark.parametrize("change, expected", [
    (lambda r: r["table3"]["rows"][1].update(mean=0.9211112), "table3.rows[1].mean (0.9211111 vs 0.9211112)"),
    (lambda r: r["table3"]["rows"][1]["per_seed"].append(0.9), "table3.rows[1].per_seed (length 2 vs 3)"),
    (lambda r: r["latency"]["series"][0].update(fusion_rate=0.56), "latency.series[0].fusion_rate"),
    (lambda r: r["theorem2"]["rows"][0].update(mu=0.5), "theorem2.rows[0].mu"),
    (lambda r: r["overview"].pop("n_test"), "overview.n_test (only in reference)"),
    (lambda r: r["latency"]["link"].update(round_trip_s=0.006), "latency.link.round_trip_s"),
])
def test_a_changed_result_is_reported(faults, runs, change, expected):
    reference, trial = runs
    results = json.loads((trial / "results.json").read_text())
    change(results)
    (trial / "results.json").write_text(json.dumps(results))
    assert faults.compare_results(reference, trial).startswith(expected)


def test_a_changed_stage_output_is_reported(faults, runs):
    reference, trial = runs
    path = trial / "fuse-abc" / "test.npz"
    with np.load(path) as arrays:
        prob, label = arrays["prob"].copy(), arrays["label"]
    prob.view(np.uint32)[2, 1] ^= 1  # one bit
    np.savez(path, prob=prob, label=label)
    assert faults.compare_outputs(reference, trial) == "fuse-abc/test.npz: prob (bits differ, 1 byte(s))"
    np.savez(path, prob=prob.astype(np.float64), label=label)
    assert "prob (float32[4, 3] vs float64[4, 3])" in faults.compare_outputs(reference, trial)


def test_missing_outputs_are_reported(faults, runs):
    reference, trial = runs
    (trial / "figures" / "fig5_limited_view.png").write_bytes(b"\x89PNG other")
    assert faults.compare_outputs(reference, trial) == "figures/fig5_limited_view.png: bytes differ"
    (trial / "fuse-abc" / "DONE.json").unlink()
    assert faults.compare_outputs(reference, trial).startswith("fuse-abc missing or unfinished")
    (trial / "results.json").unlink()
    assert faults.compare_results(reference, trial) == "results.json missing"


def test_new_timing_fields_are_flagged(faults):
    results = {"table3": {"rows": [{"mean": 0.9, "paper_std": 0.01}]}, "theorem2": {"rows": [{"l_g": 1e-3}]},
               "latency": {"link": {"round_trip_s": 0.005}, "series": [{"warmup_seconds": 1.0}]}}
    assert faults.unlisted_timing_keys(results, faults.timing_patterns("results.json")) == [
        "latency.series[].warmup_seconds"]


def test_where_a_kill_landed(faults):
    events = [(5.0, "data", "running"), (40.0, "data", "done"), (40.2, "train_ground", "running")]
    assert faults.landed(events, 3.0) == ("startup", 3.0)
    assert faults.landed(events, 12.5) == ("data", 7.5)
    assert faults.landed(events, 40.1)[0] == "after data"
    assert faults.landed(events, 41.2) == ("train_ground", pytest.approx(1.0))


def test_datasets_and_parameters_are_compared_decoded(faults):
    assert faults._decoded("data/paired_trails/synthetic_quick/1.0.0/paired_trails-test.array_record-00000-of-00001") \
        == ("data", "data/paired_trails/synthetic_quick/1.0.0")
    assert faults._decoded("params/d/7cd8d3d9d82a266dc9fc4857f3276965") == ("params", "params")
    assert faults._decoded("data/paired_trails/synthetic_quick/1.0.0/dataset_info.json") is None
    assert faults._decoded("metrics.json") is None


FAKE_RUN = r"""
import subprocess, sys, time
child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
print(f"grandchild-pid={child.pid}", flush=True)
for stage, seconds in (("data", 0.3), ("fuse", 3.0)):
    print(f"[{stage}] running -> here", flush=True)
    time.sleep(seconds)
    print(f"[{stage}] done in {seconds} s", flush=True)
"""


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/status") as handle:
            return "\nState:\tZ" not in handle.read()
    except FileNotFoundError:
        return False


@pytest.mark.slow
def test_a_kill_lands_in_its_stage_and_takes_the_process_group(faults, tmp_path):
    log = tmp_path / "run.log"
    attempt = faults.run_attempt([sys.executable, "-c", FAKE_RUN], log, target="fuse", delay=0.5, timeout=60)
    assert attempt.rc == -9 and attempt.landed == "fuse" and 0.5 <= attempt.into < 1.5
    assert [(s, w) for _, s, w in attempt.events] == [("data", "running"), ("data", "done"), ("fuse", "running")]
    child = int(log.read_text().split("grandchild-pid=")[-1].split()[0])
    deadline = time.monotonic() + 5
    while _alive(child) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(child)  # the whole group got SIGKILL
    finished = faults.run_attempt([sys.executable, "-c", FAKE_RUN.replace("60", "0")], log, target="report",
                                  delay=0.0, timeout=60)
    assert finished.rc == 0 and finished.killed_at is None and finished.ran() == ["data", "fuse"]
