"""The IDSIA forest-trail layout: camera -> label, numeric frame order, split by run."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

import jaxtrail.data as data
from jaxtrail.data import idsia
from jaxtrail.labels import GS, ML, MR
from helpers import make_idsia_tree, tree_digest, write_image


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


# -- issue 13: nothing silently dropped -------------------------------------------------

def test_a_class_missing_in_every_run_is_named_unless_allowed(tmp_path):
    root = make_idsia_tree(tmp_path / "idsia")
    for run in ("001", "002", "003"):
        shutil.rmtree(root / run / "videos" / "rc")
    with pytest.raises(ValueError, match=r"idsia: no run has frames of class ML \(camera rc\).*"
                                         r"allow_missing_classes=True \(--allow-missing-classes\)"):
        data.build("idsia", tmp_path / "dd", manual_dir=root, image_size=(8, 8))
    assert data.find_datasets(tmp_path / "dd") == {}
    data.build("idsia", tmp_path / "dd", manual_dir=root, image_size=(8, 8), allow_missing_classes=True)
    summary = data.info(tmp_path / "dd")
    assert summary["allow_missing_classes"] is True
    assert summary["splits"]["train"]["label_counts"] == {"ML": 0, "GS": 6, "MR": 6}
    # Only one class left: both missing ones are named.
    for run in ("001", "002", "003"):
        shutil.rmtree(root / run / "videos" / "lc")
    with pytest.raises(ValueError, match=r"class ML \(camera rc\), MR \(camera lc\)"):
        data.build("idsia", tmp_path / "d2", manual_dir=root, image_size=(8, 8))


def test_a_split_of_one_class_is_named(tmp_path):
    root = make_idsia_tree(tmp_path / "idsia")
    for camera in ("lc", "rc"):
        shutil.rmtree(root / "003" / "videos" / camera)  # the test run: sc only
    with pytest.raises(ValueError, match=r"split 'test' \(runs \['003'\]\) has frames of class GS only; "
                                         r"missing ML \(rc\), MR \(lc\)"):
        data.build("idsia", tmp_path / "dd", manual_dir=root, image_size=(8, 8))
    with pytest.raises(ValueError, match="applies to source 'idsia' only"):
        data.build("folder", tmp_path / "dd", manual_dir=root, allow_missing_classes=True)


def test_frames_directly_in_a_camera_folder_are_read(tmp_path):
    root = make_idsia_tree(tmp_path / "idsia")
    reference = make_idsia_tree(tmp_path / "reference")
    for run in ("001", "002", "003"):
        clip = root / run / "videos" / "lc" / "clip_a"
        for frame in clip.iterdir():
            frame.rename(clip.parent / frame.name)
        clip.rmdir()
    data.build("idsia", tmp_path / "dd", manual_dir=root, image_size=(8, 8))
    data.build("idsia", tmp_path / "ref", manual_dir=reference, image_size=(8, 8))
    got, want = data.load_arrays(tmp_path / "dd", "train"), data.load_arrays(tmp_path / "ref", "train")
    for key in ("ground", "label", "location"):
        np.testing.assert_array_equal(got[key], want[key])
    # Loose frames are one clip, read before the clip folders.
    write_image(root / "001" / "videos" / "lc" / "clip_b" / "frame1", 200, (24, 32), ".png")
    records = idsia.scan_idsia(root)["train"]
    lc = [(r.clip, r.frame) for r in records if r.run == "001" and r.camera == "lc"]
    assert lc == [("", 9), ("", 10), ("", 100), ("clip_b", 1)]


def test_stray_files_links_and_other_files_in_idsia(tmp_path):
    root = make_idsia_tree(tmp_path / "idsia")
    clip = root / "002" / "videos" / "sc" / "clip_a"
    for name in ("Thumbs.db", ".DS_Store", "desktop.ini"):
        (clip / name).write_bytes(b"junk")
    (root / "001" / "videos" / ".hidden").mkdir()
    data.build("idsia", tmp_path / "dd", manual_dir=root, image_size=(8, 8))
    summary = data.info(tmp_path / "dd")
    assert summary["skipped_files"] == 4
    assert "002/videos/sc/clip_a/Thumbs.db" in summary["skipped_examples"]
    assert "skipped 4 stray or loose file(s)" in data.format_info(summary)
    # A frame that is a dangling link, or a frame in another format, is not dropped silently.
    frame = clip / "00000002.png"
    frame.unlink()
    frame.symlink_to(tmp_path / "nowhere.png")
    with pytest.raises(ValueError, match=r"00000002\.png: dangling symlink"):
        data.build("idsia", tmp_path / "d2", manual_dir=root, image_size=(8, 8))
    frame.unlink()
    write_image(frame, 9, ext=".png")
    outside = write_image(tmp_path / "elsewhere" / "frame7", 9, ext=".png")
    (clip / "frame7.png").symlink_to(outside)
    with pytest.raises(ValueError, match=r"frame7\.png: symlink leaves the source folder"):
        data.build("idsia", tmp_path / "d2", manual_dir=root, image_size=(8, 8))
    data.build("idsia", tmp_path / "d3", manual_dir=root, image_size=(8, 8), follow_external_links=True)
    (clip / "frame7.png").unlink()
    (clip / "frame8.bmp").write_bytes(b"BM")
    with pytest.raises(ValueError, match=r"frame8\.bmp: not a frame \(\.jpg, \.jpeg or \.png expected\)"):
        data.build("idsia", tmp_path / "d4", manual_dir=root, image_size=(8, 8))
