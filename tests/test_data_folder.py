"""The paired folder layout: round trip, untouched source, and every bad-input case."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

import jaxtrail.data as data
from jaxtrail.data import images
from jaxtrail.labels import GS, ML, MR
from test_data_fixtures import make_folder_tree, tree_digest, write_image

SIZE = (12, 16)


@pytest.fixture
def tree(tmp_path) -> Path:
    return make_folder_tree(tmp_path / "pairs")


def test_folder_round_trip_and_source_untouched(tmp_path, tree):
    before = tree_digest(tree)
    data.build("folder", tmp_path / "dd", manual_dir=tree, image_size=SIZE, num_workers=2)
    assert tree_digest(tree) == before
    summary = data.info(tmp_path / "dd")
    assert summary["location_names"] == ["hill", "lake", "park", "wood"]
    assert summary["config"] == "folder" and summary["has_aerial"]
    train = data.load_arrays(tmp_path / "dd", "train")
    # Order: location name, then natural order of names (b2 before b10).
    order = [("hill", "b1"), ("hill", "b2"), ("hill", "b10"), ("park", "a1"), ("park", "a2"), ("park", "a3")]
    np.testing.assert_array_equal(train["label"], [MR, GS, ML, ML, GS, MR])
    np.testing.assert_array_equal(train["limited_view"], [0, 0, 0, 0, 0, 1])
    np.testing.assert_array_equal(train["location"], [0, 0, 0, 2, 2, 2])
    assert np.isnan(train["alpha_deg"]).all() and train["alpha_deg"].dtype == np.float32
    for row, (location, name) in enumerate(order):
        ground_file = next((tree / "train" / location / "ground").glob(name + ".*"))
        aerial_file = next((tree / "train" / location / "aerial").glob(name + ".*"))
        np.testing.assert_array_equal(train["ground"][row], images.read_image(ground_file, SIZE))
        np.testing.assert_array_equal(train["aerial"][row], images.read_image(aerial_file, SIZE))
    assert train["ground"].shape == (6, *SIZE, 3)
    test = data.load_arrays(tmp_path / "dd", "test")
    np.testing.assert_array_equal(test["limited_view"], [False, True])
    assert len(data.load(tmp_path / "dd", "fusion")) == 1


def _expect_error(tmp_path, tree, match):
    before = tree_digest(tree)
    with pytest.raises(ValueError, match=match):
        data.build("folder", tmp_path / "dd", manual_dir=tree, image_size=SIZE)
    assert tree_digest(tree) == before
    assert data.find_datasets(tmp_path / "dd") == {}
    with pytest.raises(ValueError):
        data.load(tmp_path / "dd", "train")


def test_truncated_jpeg(tmp_path, tree):
    path = tree / "train" / "park" / "aerial" / "a2.jpg"
    path.write_bytes(path.read_bytes()[:-200])
    _expect_error(tmp_path, tree, r"a2\.jpg: truncated JPEG")


def test_truncated_png(tmp_path, tree):
    path = tree / "train" / "park" / "ground" / "a2.png"
    path.write_bytes(path.read_bytes()[:-30])
    _expect_error(tmp_path, tree, r"a2\.png: truncated PNG")


def test_undecodable_image(tmp_path, tree):
    (tree / "test" / "lake" / "ground" / "c1.jpg").write_bytes(b"this is not a picture at all")
    _expect_error(tmp_path, tree, r"c1\.jpg: not a JPEG or PNG")


def test_ground_without_aerial_partner(tmp_path, tree):
    (tree / "train" / "hill" / "aerial" / "b2.png").unlink(missing_ok=True)
    (tree / "train" / "hill" / "aerial" / "b2.jpg").unlink(missing_ok=True)
    _expect_error(tmp_path, tree, r"ground.b2\.\w+: ground image has no aerial partner")


def test_aerial_without_ground_partner(tmp_path, tree):
    write_image(tree / "test" / "lake" / "aerial" / "c9", 50)
    _expect_error(tmp_path, tree, r"c9\.jpg: aerial image has no ground partner")


def test_unknown_label(tmp_path, tree):
    csv_path = tree / "train" / "park" / "labels.csv"
    csv_path.write_text(csv_path.read_text().replace("a2,GS", "a2,left-ish"))
    _expect_error(tmp_path, tree, r"park.labels\.csv:3: unknown label 'left-ish'")


def test_limited_view_go_straight_is_an_error(tmp_path, tree):
    csv_path = tree / "train" / "park" / "labels.csv"
    csv_path.write_text(csv_path.read_text().replace("a2,GS,0", "a2,GS,1"))
    _expect_error(tmp_path, tree, r"labels\.csv:3: 'a2' is limited_view with label GS")


def test_image_without_label_row(tmp_path, tree):
    write_image(tree / "train" / "park" / "ground" / "a4", 40)
    write_image(tree / "train" / "park" / "aerial" / "a4", 41)
    _expect_error(tmp_path, tree, r"a4\.jpg: no row for 'a4'")


def test_empty_split(tmp_path, tree):
    shutil.rmtree(tree / "fusion" / "wood")
    _expect_error(tmp_path, tree, r"fusion: split 'fusion' is empty")


def test_missing_test_split(tmp_path, tree):
    shutil.rmtree(tree / "test")
    _expect_error(tmp_path, tree, r"test: missing split folder")


def test_location_in_train_and_test(tmp_path, tree):
    shutil.copytree(tree / "test" / "lake", tree / "train" / "lake")
    _expect_error(tmp_path, tree, r"test.lake: location 'lake' is in both split 'train' and split 'test'")


def test_image_checks_accept_good_files_and_name_the_problem(tmp_path):
    jpeg = write_image(tmp_path / "x", 90, (9, 11), ".jpg")
    png = write_image(tmp_path / "y", 90, (9, 11), ".png")
    # Bytes after the end-of-image marker (padding some cameras write) are fine.
    jpeg.write_bytes(jpeg.read_bytes() + b"\x00" * 16)
    for path in (jpeg, png):
        image = images.read_image(path, (5, 7))
        assert image.shape == (5, 7, 3) and image.dtype == np.uint8
    big = images.read_image(png, (30, 20))
    assert big.shape == (30, 20, 3)
    # OpenCV decodes BGR; we store RGB.
    bgr = np.zeros((4, 6, 3), np.uint8)
    bgr[...] = (200, 100, 7)
    assert cv2.imwrite(str(tmp_path / "colour.png"), bgr)
    np.testing.assert_array_equal(images.read_image(tmp_path / "colour.png", (4, 6))[0, 0], [7, 100, 200])
    ok, encoded = cv2.imencode(".jpg", np.zeros((40, 40, 3), np.uint8))
    encoded = encoded.tobytes()
    assert ok and images.check_image_bytes(encoded, ".jpg") is None
    for cut in (1, 50, len(encoded) // 2, len(encoded) - 2):
        assert images.check_image_bytes(encoded[:cut], ".jpg") is not None, cut
    assert images.check_image_bytes(b"", ".jpg") == "empty file"
    with pytest.raises(ValueError, match=r"missing\.jpg: cannot read"):
        images.read_image(tmp_path / "missing.jpg", (4, 4))
    with pytest.raises(ValueError, match="image_size"):
        images.check_image_size((0, 3))
