"""The IDSIA forest-trail layout: camera -> label, numeric frame order, split by run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import jaxtrail.data as data
from jaxtrail.data import idsia
from jaxtrail.labels import GS, ML, MR
from test_data_fixtures import tree_digest, write_image

# Frame names in both styles, deliberately out of string order.
FRAMES = {"lc": ["frame10", "frame9", "frame100"], "sc": ["00000002", "00000010", "00000001"],
          "rc": ["frame2", "frame1"]}


def make_idsia_tree(root: Path, runs=("001", "002", "003")) -> Path:
    """Each frame's grey value encodes (run, camera, frame number) so order is checkable."""
    for r, run in enumerate(runs):
        for c, (camera, names) in enumerate(FRAMES.items()):
            for name in names:
                number = int("".join(ch for ch in name if ch.isdigit()))
                value = 40 * r + 12 * c + {1: 0, 2: 1, 9: 2, 10: 3, 100: 4}[number]
                write_image(root / run / "videos" / camera / "clip_a" / name, value, (24, 32), ".png")
    return root


def test_idsia_labels_order_and_split(tmp_path):
    root = make_idsia_tree(tmp_path / "idsia")
    before = tree_digest(root)
    data.build("idsia", tmp_path / "dd", manual_dir=root, image_size=(8, 8))
    assert tree_digest(root) == before
    summary = data.info(tmp_path / "dd")
    assert summary["runs"] == {"train": ["001", "002"], "test": ["003"]}
    assert not summary["has_aerial"]
    train = data.load_arrays(tmp_path / "dd", "train")
    assert "aerial" not in train and "aerial" not in data.load(tmp_path / "dd", "test")[0]
    # lc: trail to the right -> MR; sc -> GS; rc -> ML. Frames in numeric order.
    per_run = [MR] * 3 + [GS] * 3 + [ML] * 2
    np.testing.assert_array_equal(train["label"], per_run * 2)
    np.testing.assert_array_equal(train["location"], [1] * 8 + [2] * 8)
    assert not train["limited_view"].any() and np.isnan(train["alpha_deg"]).all()
    grey = train["ground"][:, 4, 4, 0].astype(int)
    expected = [12 * c + k for c, ks in ((0, (2, 3, 4)), (1, (0, 1, 3)), (2, (0, 1))) for k in ks]
    np.testing.assert_allclose(grey, expected + [40 + v for v in expected], atol=1)


def test_configured_runs_and_fusion_split(tmp_path):
    root = make_idsia_tree(tmp_path / "idsia", runs=("001", "002", "003", "004"))
    data.build("idsia", tmp_path / "dd", manual_dir=root, image_size=(8, 8),
               test_runs=["1"], fusion_runs=["004"])
    summary = data.info(tmp_path / "dd")
    assert summary["runs"] == {"train": ["002", "003"], "test": ["001"], "fusion": ["004"]}
    assert summary["splits"]["test"]["locations"] == [1]


def test_default_run_assignment():
    runs = [f"{i:03d}" for i in range(1, 13)]
    split = idsia.assign_runs(runs)
    assert split["train"] == runs[:9] and split["test"] == ["010", "011", "012"]
    assert idsia.assign_runs(["001", "002"]) == {"train": ["001"], "test": ["002"]}
    with pytest.raises(ValueError, match="at least 2 runs"):
        idsia.assign_runs(["001"])
    with pytest.raises(ValueError, match="test_runs: no run '7'"):
        idsia.assign_runs(runs[:3], test_runs=["7"])
    with pytest.raises(ValueError, match="both test_runs and fusion_runs"):
        idsia.assign_runs(runs[:3], test_runs=["2"], fusion_runs=["002"])
    with pytest.raises(ValueError, match="split 'train' gets no run"):
        idsia.assign_runs(runs[:2], test_runs=["1"], fusion_runs=["2"])


def test_frame_numbers_and_bad_layouts(tmp_path):
    assert idsia.frame_number(Path("00000001.jpg")) == 1
    assert idsia.frame_number(Path("frame123.jpg")) == 123
    with pytest.raises(ValueError, match="has no number"):
        idsia.frame_number(Path("frame.jpg"))
    root = make_idsia_tree(tmp_path / "idsia", runs=("001", "002"))
    write_image(root / "001" / "videos" / "sc" / "clip_a" / "frame0002", 5, ext=".png")
    with pytest.raises(ValueError, match=r"frame0002\.png: same frame number 2"):
        data.build("idsia", tmp_path / "dd", manual_dir=root, image_size=(8, 8))
    (root / "001" / "videos" / "sc" / "clip_a" / "frame0002.png").unlink()
    (root / "002" / "videos" / "xc").mkdir()
    with pytest.raises(ValueError, match=r"xc: unknown camera folder"):
        data.build("idsia", tmp_path / "dd", manual_dir=root, image_size=(8, 8))
    (root / "002" / "videos" / "xc").rmdir()
    (root / "notes").mkdir()
    with pytest.raises(ValueError, match=r"notes: IDSIA run folders are named by number"):
        data.build("idsia", tmp_path / "dd", manual_dir=root, image_size=(8, 8))
    (root / "notes").rmdir()
    bad = root / "002" / "videos" / "lc" / "clip_a" / "frame9.png"
    bad.write_bytes(bad.read_bytes()[:40])
    with pytest.raises(ValueError, match=r"frame9\.png: truncated PNG"):
        data.build("idsia", tmp_path / "dd", manual_dir=root, image_size=(8, 8))
    assert data.find_datasets(tmp_path / "dd") == {}
