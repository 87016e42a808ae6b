"""The paired folder layout: round trip, untouched source, and every bad-input case."""

from __future__ import annotations

import codecs
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

import jaxtrail.data as data
from jaxtrail.data import images
from jaxtrail.labels import GS, ML, MR
from helpers import make_folder_tree, tree_digest, write_image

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


@pytest.mark.parametrize("name, hint", [("Fusion", "rename it to 'fusion'"), ("val", "rename it to 'fusion'"),
                                        ("extra", "or move it out")])
def test_an_unknown_split_folder_is_named_not_dropped(tmp_path, tree, name, hint):
    """A ``Fusion/`` or ``val/`` folder was built and never read: the heads then trained on
    the classifiers' own training split without a word."""
    shutil.move(str(tree / "fusion"), str(tree / name))
    _expect_error(tmp_path, tree, rf"{name}: unknown split folder '{name}': the splits are \['train', 'fusion', "
                                  rf"'test'\].*{hint}")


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


# -- issue 13: bad input is named, good input accepted -----------------------------------

def _labels(tmp_path, name="dd"):
    arrays = data.load_arrays(tmp_path / name, "train")
    return arrays["label"].tolist(), arrays["limited_view"].tolist()


@pytest.mark.parametrize("encode", [
    lambda text: codecs.BOM_UTF8 + text.encode("utf-8"),                     # Excel "CSV UTF-8"
    lambda text: codecs.BOM_UTF16_LE + text.encode("utf-16-le"),
    lambda text: codecs.BOM_UTF16_BE + text.encode("utf-16-be"),
    lambda text: codecs.BOM_UTF16_LE + text.replace(",", "\t").encode("utf-16-le"),  # "Unicode text"
    lambda text: text.replace(",", ";").replace("\n", "\r\n").encode("utf-8"),  # ; and CRLF
    lambda text: (text + ",,\n\n,,\n").encode("utf-8"),                        # trailing empty rows
    lambda text: text.replace("\n", ",\n").encode("utf-8"),                    # empty trailing cells
], ids=["utf-8-sig", "utf-16-le", "utf-16-be", "utf-16-tabs", "semicolons-crlf", "empty-rows",
        "empty-cells"])
def test_labels_csv_from_a_spreadsheet_is_read(tmp_path, tree, encode):
    data.build("folder", tmp_path / "plain", manual_dir=tree, image_size=SIZE)
    for location in ("park", "hill"):
        path = tree / "train" / location / "labels.csv"
        path.write_bytes(encode(path.read_text()))
    data.build("folder", tmp_path / "dd", manual_dir=tree, image_size=SIZE)
    assert _labels(tmp_path) == _labels(tmp_path, "plain")


def test_labels_csv_that_is_not_utf8_is_named(tmp_path, tree):
    path = tree / "train" / "park" / "labels.csv"
    text = path.read_text()
    # Latin-1 (a legacy spreadsheet export): the e-acute is byte 0xE9.
    path.write_bytes((text + "caf\u00e9,ML,0\n").encode("latin-1"))
    at = len(text.encode()) + 3
    _expect_error(tmp_path, tree, rf"park.labels\.csv: not UTF-8 at byte {at} .*save it as UTF-8")
    path.write_bytes(text.encode("utf-16-le"))  # UTF-16 without its byte-order mark
    _expect_error(tmp_path, tree, r"park.labels\.csv: a NUL byte at byte 1 .*save it as UTF-8")
    path.write_bytes(codecs.BOM_UTF16_LE + text.encode("utf-16-le")[:-1])  # odd length
    _expect_error(tmp_path, tree, r"park.labels\.csv: not valid UTF-16 LE at byte \d+")


def test_labels_csv_row_with_extra_cells_is_named(tmp_path, tree):
    path = tree / "train" / "park" / "labels.csv"
    path.write_text(path.read_text().replace("a2,GS,0", "a2,GS,0,MR"))
    _expect_error(tmp_path, tree, r"park.labels\.csv:3: 4 cells but the header has 3 columns "
                                  r"\(name,label,limited_view\); extra cells \['MR'\]")
    # Line numbers count blank lines and multi-line quoted cells.
    path.write_text('name,label,limited_view\n\n"a1\nx",ML,0\na2,GS,0,1\n')
    _expect_error(tmp_path, tree, r"park.labels\.csv:5: 4 cells")
    path.write_text("name,label,label\na1,ML,GS\n")
    _expect_error(tmp_path, tree, r"park.labels\.csv:1: header names column\(s\) \['label'\] twice")
    path.write_text("\n,,\n")
    _expect_error(tmp_path, tree, r"park.labels\.csv: empty labels file")


def test_symlink_out_of_the_source_folder_is_refused_unless_allowed(tmp_path, tree):
    outside = write_image(tmp_path / "elsewhere" / "x", 77, ext=".jpg")
    link = tree / "train" / "park" / "ground" / "a1.jpg"
    link.unlink()
    link.symlink_to(outside)
    _expect_error(tmp_path, tree, rf"ground.a1\.jpg: symlink leaves the source folder .*-> {outside}\).*"
                                  r"follow_external_links=True \(--follow-external-links\)")
    data.build("folder", tmp_path / "dd", manual_dir=tree, image_size=SIZE, follow_external_links=True)
    assert data.info(tmp_path / "dd")["follow_external_links"] is True
    np.testing.assert_array_equal(data.load_arrays(tmp_path / "dd", "train")["ground"][3],
                                  images.read_image(outside, SIZE))
    # A whole location folder linked from elsewhere, through the command line.
    link.unlink()
    shutil.copy(outside, link)
    shutil.move(tree / "test" / "lake", tmp_path / "lake")
    (tree / "test" / "lake").symlink_to(tmp_path / "lake")
    _expect_error(tmp_path / "x", tree, r"test.lake: symlink leaves the source folder")
    # Through the command line: tests/cli/test_cli_data.py.


def test_dangling_symlink_is_named_and_links_inside_are_read(tmp_path, tree):
    ground = tree / "train" / "park" / "ground"
    shutil.move(ground / "a1.jpg", tree / "train" / "park" / "a1-original.jpg")
    (ground / "a1.jpg").symlink_to(Path("..") / "a1-original.jpg")  # inside the tree: fine
    data.build("folder", tmp_path / "ok", manual_dir=tree, image_size=SIZE)
    assert len(data.load(tmp_path / "ok", "train")) == 6
    (ground / "a2.png").unlink()
    (ground / "a2.png").symlink_to(tmp_path / "gone.png")
    _expect_error(tmp_path, tree, r"ground.a2\.png: dangling symlink \(-> .*gone\.png")


def _noise_jpeg(seed=0) -> bytes:
    rng = np.random.default_rng(seed)
    ok, encoded = cv2.imencode(".jpg", rng.integers(0, 256, (48, 64, 3), dtype=np.uint8))
    assert ok
    return encoded.tobytes()


@pytest.mark.parametrize("damage", ["overwrite", "cut", "zeros"])
def test_jpeg_with_a_corrupt_middle_is_named(tmp_path, tree, capfd, damage):
    good = _noise_jpeg()
    start = good.index(b"\xff\xda") + 20  # inside the entropy-coded data
    middle = (start + len(good)) // 2
    bad = bytearray(good)
    if damage == "overwrite":
        bad[middle:middle + 40] = np.random.default_rng(1).integers(0, 255, 40, dtype=np.uint8).tobytes()
    elif damage == "cut":
        del bad[middle:middle + 300]
    else:
        bad[middle:middle + 64] = bytes(64)
    assert bytes(bad).endswith(b"\xff\xd9")  # the end-of-image marker check alone passes it
    assert images.check_image_bytes(bytes(bad), ".jpg") is None
    (tree / "train" / "park" / "aerial" / "a2.jpg").write_bytes(bytes(bad))
    capfd.readouterr()
    _expect_error(tmp_path, tree, r"aerial.a2\.jpg: corrupt JPEG data \(the decoder says: Corrupt JPEG data")
    assert "Corrupt JPEG" not in capfd.readouterr().err  # the warning became the error
    # The same file through read_image, and an intact noise JPEG is fine.
    with pytest.raises(ValueError, match="corrupt JPEG data"):
        images.read_image(tree / "train" / "park" / "aerial" / "a2.jpg", SIZE)
    (tmp_path / "good.jpg").write_bytes(good)
    assert images.read_image(tmp_path / "good.jpg", SIZE).shape == (*SIZE, 3)


def test_png_with_a_corrupt_chunk_is_named(tmp_path, tree):
    path = tree / "train" / "park" / "ground" / "a2.png"
    content = bytearray(path.read_bytes())
    at = content.index(b"IDAT") + 8
    content[at:at + 4] = b"\x13\x13\x13\x13"
    path.write_bytes(bytes(content))
    _expect_error(tmp_path, tree, r"a2\.png: corrupt PNG \(CRC mismatch in chunk b'IDAT' at byte \d+\)")
    png = cv2.imencode(".png", np.zeros((5, 5, 3), np.uint8))[1].tobytes()
    assert images.check_image_bytes(png, ".png") is None
    assert "after the IEND" in images.check_image_bytes(png + b"junk", ".png")


def test_loose_files_at_every_level_are_listed_not_dropped_silently(tmp_path, tree, caplog):
    """A loose image beside the splits, beside the locations or beside ground/ was ignored
    without a word."""
    loose = ["stray.jpg", "train/notes.txt", "train/park/extra.jpg", "train/park/old_labels.csv"]
    for name in loose:
        (tree / name).write_bytes(b"\x00junk")
    with caplog.at_level("WARNING"):
        data.build("folder", tmp_path / "dd", manual_dir=tree, image_size=(4, 4))
    summary = data.info(tmp_path / "dd")
    assert summary["skipped_files"] == 4 and sorted(summary["skipped_examples"]) == sorted(loose)
    assert "skipped 4 stray or loose file(s)" in caplog.text
    assert "skipped 4 stray or loose file(s)" in data.format_info(summary)


def test_stray_files_are_skipped_and_counted(tmp_path, tree):
    strays = ["train/park/ground/Thumbs.db", "train/park/aerial/desktop.ini", "train/park/.DS_Store",
              "test/lake/ground/._c1.jpg", "train/.hidden-notes", ".DS_Store"]
    for name in strays:
        (tree / name).write_bytes(b"\x00junk")
    data.build("folder", tmp_path / "dd", manual_dir=tree, image_size=(4, 4))  # the CLI's report: tests/cli
    summary = data.info(tmp_path / "dd")
    assert summary["skipped_files"] == 6
    assert sorted(summary["skipped_examples"]) == sorted(strays)
    assert len(data.load(tmp_path / "dd", "train")) == 6
    # A folder inside ground/ is not skipped without a word.
    (tree / "train" / "park" / "ground" / "more").mkdir()
    _expect_error(tmp_path / "x", tree, r"ground.more: a folder inside ground/")
