"""The data stage's cache key holds the input's content: a changed input is never served cached."""

import cv2
import pytest

from jaxtrail import configs, data, pipeline
from jaxtrail.stages import data as data_stage
from helpers import make_folder_tree

SIZE = (12, 16)


@pytest.fixture()
def tree(tmp_path):
    return make_folder_tree(tmp_path / "src")


def _key(**overrides) -> str:
    cfg = configs.replace(configs.quick(), {"data.image_size": SIZE, "progress": False,
                                            **{f"data.{k}": v for k, v in overrides.items()}})
    return pipeline._key(data_stage.config_key(cfg))


def _invert(path):
    image = cv2.imread(str(path))
    assert cv2.imwrite(str(path), 255 - image)


def test_manual_dir_key_follows_every_change(tree):
    keys = {"original": _key(manual_dir=str(tree))}
    assert _key(manual_dir=str(tree)) == keys["original"]  # the same input: the same key (cached)
    _invert(tree / "test" / "lake" / "ground" / "c1.jpg")
    keys["inverted image"] = _key(manual_dir=str(tree))
    labels_csv = tree / "train" / "park" / "labels.csv"
    text = labels_csv.read_text()
    swapped = text.replace("a1.jpg,ML", "a1.jpg,GS").replace("a2,GS", "a2,ML")  # two labels swapped
    assert swapped != text and len(swapped) == len(text)
    labels_csv.write_text(swapped)
    keys["swapped labels"] = _key(manual_dir=str(tree))
    extra = tree / "train" / "creek"
    make_folder_tree(tree / "more", {"train": {"creek": [("e1", "ML", 0)]}})
    (tree / "more" / "train" / "creek").rename(extra)
    keys["added location"] = _key(manual_dir=str(tree))
    assert len(set(keys.values())) == len(keys), keys
    # Hidden folders (an unfinished build's scratch) do not count.
    (tree / ".scratch").mkdir()
    (tree / ".scratch" / "x").write_bytes(b"partial")
    assert _key(manual_dir=str(tree)) == keys["added location"]


def test_data_dir_key_follows_a_rebuild(tree, tmp_path):
    built = tmp_path / "dd"
    data.build("folder", built, manual_dir=tree, image_size=SIZE)
    before = _key(data_dir=str(built))
    assert _key(data_dir=str(built)) == before
    _invert(tree / "train" / "park" / "ground" / "a1.jpg")
    data.build("folder", built, manual_dir=tree, image_size=SIZE, overwrite=True)
    assert _key(data_dir=str(built)) != before
    fingerprint = data_stage.content_fingerprint(built)
    assert fingerprint["files"] > 0 and fingerprint["bytes"] > 0
    assert len(fingerprint["sha256"]) == 16
