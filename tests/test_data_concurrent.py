"""Two builds into one data dir cannot replace each other silently; a failed build leaves no folder."""

import fcntl

import pytest

import jaxtrail.data as data
from jaxtrail.data import builder
from helpers import make_folder_tree, tree_digest

SIZE = (12, 16)


@pytest.fixture()
def tree(tmp_path):
    return make_folder_tree(tmp_path / "src")


def test_a_second_build_while_one_runs_fails_clearly(tmp_path, tree):
    data_dir = tmp_path / "dd"
    data_dir.mkdir()
    name = builder.make_config("folder", image_size=SIZE).name
    with open(builder._lock_path(data_dir, name), "a+b") as other:  # another build holds the lock
        fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(data.DatasetBusyError, match="another build of this dataset is running"):
            data.build("folder", data_dir, manual_dir=tree, image_size=SIZE)
        assert not builder.dataset_path(data_dir, name).exists()
    data.build("folder", data_dir, manual_dir=tree, image_size=SIZE)  # released: the build runs
    assert data.info(data_dir)["config"] == "folder"


def test_a_dataset_that_appears_during_the_build_is_kept(tmp_path, tree, monkeypatch):
    data_dir = tmp_path / "dd"
    first = data.build("folder", data_dir, manual_dir=tree, image_size=SIZE)
    before = tree_digest(first)
    # Another build finishes while ours runs: the final folder reappears just before our rename.
    real_write = builder._write_json_atomic

    def write_then_another_build_lands(path, payload):
        real_write(path, payload)
        if path.name == builder.SUMMARY_FILE:
            (tmp_path / "parked").rename(first)

    first.rename(tmp_path / "parked")
    monkeypatch.setattr(builder, "_write_json_atomic", write_then_another_build_lands)
    with pytest.raises(FileExistsError, match="appeared there while this build ran"):
        data.build("folder", data_dir, manual_dir=tree, image_size=SIZE)
    assert tree_digest(first) == before
    assert not [p for p in data_dir.iterdir() if p.name.startswith(".paired_trails-build-")]  # scratch gone


def test_a_failed_build_removes_the_folder_it_created(tmp_path, tree):
    (tree / "test" / "lake" / "labels.csv").write_text("name,label,limited_view\nc1.jpg,UP,0\n")
    data_dir = tmp_path / "new" / "dd"
    with pytest.raises(ValueError, match="UP"):
        data.build("folder", data_dir, manual_dir=tree, image_size=SIZE)
    assert not data_dir.exists()
