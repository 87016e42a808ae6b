"""The paired_trails builder on synthetic data: round trip, determinism, atomicity."""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

import jaxtrail.data as data
from jaxtrail.data.builder import SUMMARY_FILE
from helpers import FAKE_SPLITS, fake_split_arrays, install_fake_world


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _visible(root: Path) -> list[str]:
    return sorted(p.name for p in root.iterdir() if not p.name.startswith("."))


@pytest.mark.parametrize("compress", [False, True])
def test_round_trip_gives_identical_arrays(tmp_path, monkeypatch, compress):
    install_fake_world(monkeypatch)
    path = data.build("synthetic", tmp_path, preset="tiny", seed=3, compress=compress)
    assert path == tmp_path / "paired_trails" / "synthetic_tiny" / "1.0.0"
    for split, n in FAKE_SPLITS.items():
        expected = fake_split_arrays(split, 3)
        got = data.load_arrays(tmp_path, split)
        assert set(got) == set(expected)
        for key, value in expected.items():
            assert got[key].dtype == value.dtype, key
            np.testing.assert_array_equal(got[key], value, err_msg=f"{split}/{key}")
        source = data.load(tmp_path, split)
        assert len(source) == n
        example = source[-1]
        assert example["label"].dtype == np.int32 and example["location"].dtype == np.int32
        assert example["limited_view"].dtype == np.bool_ and example["alpha_deg"].dtype == np.float32
        np.testing.assert_array_equal(example["aerial"], expected["aerial"][-1])


def test_a_build_leaves_nothing_in_the_temporary_folder(tmp_path, monkeypatch):
    """TFDS's GCS lookup for a new builder made an empty folder there and never removed it."""
    install_fake_world(monkeypatch)
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    data.build("synthetic", tmp_path / "data", preset="tiny", seed=3)
    data.load_arrays(tmp_path / "data", "train")
    assert list(scratch.iterdir()) == []


def test_same_seed_gives_byte_identical_dataset(tmp_path, monkeypatch):
    install_fake_world(monkeypatch)
    first = data.build("synthetic", tmp_path / "a", preset="tiny", seed=5)
    second = data.build("synthetic", tmp_path / "b", preset="tiny", seed=5)
    other = data.build("synthetic", tmp_path / "c", preset="tiny", seed=6)
    files = _files(first)
    assert any(name.endswith("array_record-00000-of-00001") for name in files)
    assert files == _files(second)
    assert files != _files(other)


_BUILD_IN_A_PROCESS = """
import sys
import helpers
sys.modules["jaxtrail.world"] = helpers.make_fake_world()
import jaxtrail.data as data
data.build("synthetic", sys.argv[1], preset="tiny", seed=5)
"""


@pytest.mark.slow
def test_same_seed_gives_the_same_bytes_in_another_process(tmp_path):
    """Every file, record files included, is the same in two builds by two processes.

    (A protobuf map is serialized in an order seeded per process: within one process two
    builds agree even without the fix, so the builds must run in separate processes.)
    """
    tests_dir = Path(__file__).resolve().parent
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(tests_dir.parent), str(tests_dir), os.environ.get("PYTHONPATH", "")]))
    digests = []
    for name in ("one", "two"):
        subprocess.run([sys.executable, "-c", _BUILD_IN_A_PROCESS, str(tmp_path / name)],
                       check=True, env=env, cwd=tmp_path, capture_output=True)
        root = data.dataset_path(tmp_path / name, "synthetic_tiny")
        digests.append({p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.iterdir())})
    assert sum(".array_record-" in name for name in digests[0]) == 3
    assert digests[0] == digests[1]


def test_summary_counts_match_the_data(tmp_path, monkeypatch):
    install_fake_world(monkeypatch)
    data.build("synthetic", tmp_path, preset="tiny", seed=0)
    summary = data.info(tmp_path)
    assert summary["source"] == "synthetic" and summary["seed"] == 0
    assert list(summary["splits"]) == list(FAKE_SPLITS)  # generation order
    for split, stats in summary["splits"].items():
        arrays = fake_split_arrays(split, 0)
        assert stats["num_examples"] == FAKE_SPLITS[split]
        assert [stats["label_counts"][c] for c in ("ML", "GS", "MR")] == np.bincount(
            arrays["label"], minlength=3).tolist()
        assert stats["limited_view"] == int(arrays["limited_view"].sum())
        assert stats["limited_view_label_counts"]["GS"] == 0
        assert stats["locations"] == sorted(set(arrays["location"].tolist()))
    text = data.format_info(summary)
    assert "synthetic_tiny" in text and "fusion" in text


def test_failure_midway_leaves_nothing_readable(tmp_path, monkeypatch):
    install_fake_world(monkeypatch, fail_after_batches=2)
    with pytest.raises(RuntimeError, match="midway"):
        data.build("synthetic", tmp_path, preset="tiny", seed=0)
    assert data.find_datasets(tmp_path) == {}
    assert _visible(tmp_path) == []
    with pytest.raises(ValueError, match="no complete paired_trails dataset"):
        data.load(tmp_path, "train")


def test_failed_overwrite_keeps_the_old_dataset(tmp_path, monkeypatch):
    install_fake_world(monkeypatch)
    data.build("synthetic", tmp_path, preset="tiny", seed=1)
    before = _files(tmp_path / "paired_trails")
    with pytest.raises(FileExistsError, match="overwrite"):
        data.build("synthetic", tmp_path, preset="tiny", seed=2)
    install_fake_world(monkeypatch, fail_after_batches=1)
    with pytest.raises(RuntimeError):
        data.build("synthetic", tmp_path, preset="tiny", seed=2, overwrite=True)
    assert _files(tmp_path / "paired_trails") == before
    install_fake_world(monkeypatch)
    data.build("synthetic", tmp_path, preset="tiny", seed=2, overwrite=True)
    np.testing.assert_array_equal(data.load_arrays(tmp_path, "test")["ground"],
                                  fake_split_arrays("test", 2)["ground"])


def test_a_folder_without_summary_is_not_a_dataset(tmp_path, monkeypatch):
    install_fake_world(monkeypatch)
    path = data.build("synthetic", tmp_path, preset="tiny")
    (path / SUMMARY_FILE).unlink()  # what an interrupted rename-less copy would look like
    with pytest.raises(ValueError, match="no complete"):
        data.load(tmp_path, "train")


def test_location_in_two_splits_is_an_error(tmp_path, monkeypatch):
    install_fake_world(monkeypatch, location_offsets={"train": 0, "fusion": 50, "test": 2})
    with pytest.raises(ValueError, match=r"both split 'train' and split 'test'"):
        data.build("synthetic", tmp_path, preset="tiny")
    assert data.find_datasets(tmp_path) == {}


def test_empty_split_is_an_error(tmp_path, monkeypatch):
    install_fake_world(monkeypatch, splits={"train": 4, "test": 0})
    with pytest.raises(ValueError, match="split 'test' is empty"):
        data.build("synthetic", tmp_path, preset="tiny")
    assert data.find_datasets(tmp_path) == {}


def test_discovery_and_bad_arguments(tmp_path, monkeypatch):
    install_fake_world(monkeypatch)
    data.build("synthetic", tmp_path, preset="tiny")
    assert len(data.load(tmp_path, "train")) == FAKE_SPLITS["train"]
    # A version folder may be passed directly.
    assert len(data.load(data.dataset_path(tmp_path, "synthetic_tiny"), "test")) == FAKE_SPLITS["test"]
    with pytest.raises(ValueError, match=r"no split 'val'.*fusion"):
        data.load(tmp_path, "val")
    with pytest.raises(ValueError, match="preset"):
        data.build("synthetic", tmp_path / "x", preset="nope")
    with pytest.raises(ValueError, match="source"):
        data.build("pictures", tmp_path / "x")
    with pytest.raises(ValueError, match="seed"):
        data.build("synthetic", tmp_path / "x", preset="tiny", seed=-1)
    with pytest.raises(ValueError, match="manual_dir"):
        data.build("folder", tmp_path / "x")
    with pytest.raises(ValueError, match="does not exist"):
        data.load(tmp_path / "missing", "train")
    # A second dataset in the same data dir: name the config.
    install_fake_world(monkeypatch, name="small")
    data.build("synthetic", tmp_path, preset="small")
    with pytest.raises(ValueError, match="several datasets"):
        data.load(tmp_path, "train")
    assert data.load(tmp_path, "train", config="synthetic_small").summary["preset"] == "small"


def _real_world():
    try:
        world = importlib.import_module("jaxtrail.world")
    except ImportError:
        return None
    needed = ("PRESETS", "iter_split", "split_size", "SplitSpec")
    if not all(hasattr(world, name) for name in needed) or "quick" not in world.PRESETS:
        return None
    return world


@pytest.mark.slow
@pytest.mark.slow
def test_real_world_small_quick_preset(tmp_path, monkeypatch):
    """The real renderer, through the builder: the quick world with a few pairs per split.

    (The full quick preset renders 5,240 pairs; that is a job for the command line.)
    """
    world = _real_world()
    if world is None:
        pytest.skip("jaxtrail.world (PRESETS, iter_split, split_size) is not there yet")
    quick = world.PRESETS["quick"]
    small = dataclasses.replace(quick, name="quick_small", splits={
        "train": world.SplitSpec(2, 3, 1, 2),
        "fusion": world.SplitSpec(1, 3, 0, 2),
        "test": world.SplitSpec(1, 3, 1, 2),
    })
    monkeypatch.setitem(world.PRESETS, "quick_small", small)
    first = data.build("synthetic", tmp_path / "a", preset="quick_small", seed=0)
    second = data.build("synthetic", tmp_path / "b", preset="quick_small", seed=0)
    assert _files(first) == _files(second)
    summary = data.info(tmp_path / "a")
    assert list(summary["splits"]) == ["train", "fusion", "test"]
    height, width = quick.world.image_size
    for split, stats in summary["splits"].items():
        assert stats["num_examples"] == world.split_size("quick_small", split)
        arrays = data.load_arrays(tmp_path / "a", split)
        assert arrays["ground"].shape == arrays["aerial"].shape == (stats["num_examples"], height, width, 3)
        assert not np.isnan(arrays["alpha_deg"]).any()
        expected = next(iter(world.iter_split("quick_small", split, seed=0, batch_size=64)))
        for key in ("ground", "aerial", "label", "location", "limited_view", "alpha_deg"):
            np.testing.assert_array_equal(arrays[key], np.asarray(expected[key]), err_msg=f"{split}/{key}")
    assert summary["splits"]["test"]["limited_view"] == 2


def _tamper_json(path: Path, change):
    payload = json.loads(path.read_text())
    change(payload)
    path.write_text(json.dumps(payload, indent=4))


@pytest.mark.parametrize("tamper, match", [
    (lambda f: f["featuresDict"]["features"]["ground"].update(pythonClassName="jaxtrail_planted.Tensor"),
     r"features\.json: field featuresDict\.features\.ground\.pythonClassName is 'jaxtrail_planted\.Tensor'"),
    (lambda f: f.clear() or f.update(type="jaxtrail_planted.Tensor", content={}),
     r"features\.json: field content is \{\}, expected <no such field>"),
    (lambda f: f["featuresDict"]["features"].update(extra=f["featuresDict"]["features"]["ground"]),
     r"features\.json: field featuresDict\.features\.extra is .*expected <no such field>"),
    (lambda f: f["featuresDict"]["features"]["ground"]["tensor"].update(dtype="float64"),
     r"features\.json: field featuresDict\.features\.ground\.tensor\.dtype is 'float64', expected 'uint8'"),
])
def test_a_tampered_features_file_is_refused_before_tfds_reads_it(tmp_path, monkeypatch, tamper, match):
    """A dataset folder from elsewhere cannot make TFDS import a module it names."""
    install_fake_world(monkeypatch)
    path = data.build("synthetic", tmp_path / "dd", preset="tiny", seed=0)
    planted = tmp_path / "planted"
    planted.mkdir()
    marker = tmp_path / "IMPORTED"
    (planted / "jaxtrail_planted.py").write_text(
        f"open({str(marker)!r}, 'w').write('imported')\nTensor = None\n")
    monkeypatch.syspath_prepend(str(planted))
    _tamper_json(path / "features.json", tamper)
    for read in (lambda: data.load(tmp_path / "dd", "train"), lambda: data.info(tmp_path / "dd"),
                 lambda: data.load_arrays(tmp_path / "dd", "test")):
        with pytest.raises(ValueError, match=match):
            read()
    assert not marker.exists()
    assert "jaxtrail_planted" not in sys.modules


def test_tampered_dataset_info_labels_and_summary_are_refused(tmp_path, monkeypatch):
    install_fake_world(monkeypatch)
    path = data.build("synthetic", tmp_path, preset="tiny", seed=0)
    pristine = {name: (path / name).read_bytes() for name in
                ("dataset_info.json", "label.labels.txt", SUMMARY_FILE, "features.json")}

    def restore():
        for name, content in pristine.items():
            (path / name).write_bytes(content)

    features = json.loads(pristine["features.json"])["featuresDict"]
    cases = [
        ("dataset_info.json", lambda d: d.update(features=features), r"dataset_info\.json: field features"),
        ("dataset_info.json", lambda d: d.update(fileFormat="tfrecord"), r"dataset_info\.json: field fileFormat is 'tfrecord'"),
        ("dataset_info.json", lambda d: d["splits"][0].update(filepathTemplate="../../x-{SHARD_X_OF_Y}"),
         r"dataset_info\.json: field splits\[0\]\.filepathTemplate"),
        (SUMMARY_FILE, lambda d: d.update(image_size=[6, "8"]), r"jaxtrail_summary\.json: field 'image_size'"),
        (SUMMARY_FILE, lambda d: d.update(has_aerial=False), r"jaxtrail_summary\.json: field 'has_aerial'"),
        # The summary says 8x8 images, features.json (untouched) says 6x8.
        (SUMMARY_FILE, lambda d: d.update(image_size=[8, 8]), r"features\.json: field featuresDict\.features\.aerial"),
    ]
    for name, change, match in cases:
        _tamper_json(path / name, change)
        with pytest.raises(ValueError, match=match):
            data.load(tmp_path, "train")
        restore()
    (path / "label.labels.txt").write_text("ML\nGS\nMR\nos.system\n")
    with pytest.raises(ValueError, match=r"label\.labels\.txt: class names"):
        data.info(tmp_path)
    restore()
    (path / "features.json").write_text("{not json")
    with pytest.raises(ValueError, match=r"features\.json: not a JSON file"):
        data.info(tmp_path)
    restore()
    assert len(data.load(tmp_path, "train")) == FAKE_SPLITS["train"]


def test_a_truncated_record_file_is_named_with_the_fix(tmp_path, monkeypatch):
    """A truncated or bit-flipped array_record ended in a bare RuntimeError from Riegeli."""
    install_fake_world(monkeypatch)
    path = data.build("synthetic", tmp_path, preset="tiny", seed=3)
    record = sorted(path.glob("*-train.array_record*"))[0]
    record.write_bytes(record.read_bytes()[: record.stat().st_size // 2])
    with pytest.raises(ValueError, match=r"the 'train' records \[.*array_record.*\] cannot be read.*build the dataset again"):
        data.load_arrays(tmp_path, "train")
    assert data.load_arrays(tmp_path, "test")["label"].shape[0] == FAKE_SPLITS["test"]  # the other splits read
