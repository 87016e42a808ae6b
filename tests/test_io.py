"""npz reads never unpickle: a user's file is data only; writes are readable as the umask allows."""

import os
import stat

import numpy as np
import pytest

from jaxtrail import io
from jaxtrail.io import read_npz


def test_read_npz_returns_plain_arrays(tmp_path):
    path = tmp_path / "plain.npz"
    np.savez(path, a=np.arange(4, dtype=np.int32), b=np.ones((2, 3), np.float32))
    arrays = read_npz(path)
    assert sorted(arrays) == ["a", "b"]
    np.testing.assert_array_equal(arrays["a"], np.arange(4))


def test_read_npz_refuses_pickled_object_arrays(tmp_path):
    path = tmp_path / "objects.npz"
    np.savez(path, bad=np.array([{"x": 1}, None], dtype=object))  # stored as a pickle
    with pytest.raises(ValueError, match=r"objects\.npz.*without pickles"):
        read_npz(path)


def test_read_npz_names_a_missing_or_broken_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.npz"):
        read_npz(tmp_path / "missing.npz")
    broken = tmp_path / "broken.npz"
    broken.write_bytes(b"not a zip archive")
    with pytest.raises(ValueError, match="broken.npz"):
        read_npz(broken)


@pytest.mark.parametrize("umask, expected", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_written_files_get_the_mode_the_umask_allows(tmp_path, umask, expected):
    previous = os.umask(umask)
    try:
        written = [io.write_json(tmp_path / "a.json", {"x": 1}), io.write_bytes(tmp_path / "b.bin", b"x"),
                   io.write_with(tmp_path / "c.npz", lambda f: np.savez(f, x=np.zeros(2)))]
        plain = tmp_path / "plain.txt"
        plain.write_text("x")  # what open() gives, for comparison
    finally:
        os.umask(previous)
    assert stat.S_IMODE(plain.stat().st_mode) == expected
    for path in written:
        assert stat.S_IMODE(os.stat(path).st_mode) == expected, path


def _tree(root):
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_an_output_unit_replaces_the_previous_output_whole_or_not_at_all(tmp_path):
    out = tmp_path / "sweep"
    outputs = ("a.csv", "b.json", "figures")
    with io.output_unit(out, outputs, "sweep --out") as scratch:
        (scratch / "a.csv").write_text("first")
        (scratch / "figures").mkdir()
        (scratch / "figures" / "f.png").write_text("first figure")
    assert _tree(out) == {"a.csv": b"first", "figures/f.png": b"first figure"}
    assert stat.S_IMODE(out.stat().st_mode) == io.folder_mode()
    with pytest.raises(RuntimeError, match="killed"):  # a failure midway: the first output stays, whole
        with io.output_unit(out, outputs, "sweep --out") as scratch:
            (scratch / "a.csv").write_text("second")
            raise RuntimeError("killed while writing b.json")
    assert _tree(out) == {"a.csv": b"first", "figures/f.png": b"first figure"}
    with io.output_unit(out, outputs, "sweep --out") as scratch:
        (scratch / "b.json").write_text("{}")
    assert _tree(out) == {"b.json": b"{}"}  # the second output alone, nothing of the first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweep"]  # no scratch or old folder left


def test_what_a_killed_output_unit_left_is_tidied_by_the_next_one(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "drive"
    # Killed between the two renames: no output folder, the previous one moved aside.
    (tmp_path / ".drive-old-abcd1234" / "previous").mkdir(parents=True)
    (tmp_path / ".drive-old-abcd1234" / "previous" / "a.csv").write_text("previous")
    # A dead process's scratch (a pid that has exited), a live one's (this process), and a
    # sibling output's own hidden folder, which must not be touched.
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    (tmp_path / f".drive-{int(dead.stdout)}-abcd1234.tmp").mkdir()
    (tmp_path / f".drive-{os.getpid()}-live0000.tmp").mkdir()
    (tmp_path / ".drive-x-old-abcd1234").mkdir()
    done = io.recover_output_unit(out)
    assert _tree(out) == {"a.csv": b"previous"}  # the previous complete output is back
    assert any("restored" in line for line in done)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        f".drive-{os.getpid()}-live0000.tmp", ".drive-x-old-abcd1234", "drive"]
    # Killed while the previous output was being removed: the new output stays, the rest goes.
    (tmp_path / ".drive-old-efgh5678" / "previous").mkdir(parents=True)
    with io.output_unit(out, ("a.csv",), "drive --out") as scratch:
        (scratch / "a.csv").write_text("new")
    assert _tree(out) == {"a.csv": b"new"}
    assert not (tmp_path / ".drive-old-efgh5678").exists()


def test_an_output_unit_refuses_a_folder_holding_other_files(tmp_path):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep")
    with pytest.raises(ValueError, match=r"drive --out: .*mine holds \['notes.txt'\], which are not"):
        with io.output_unit(tmp_path / "mine", ("drive.json",), "drive --out"):
            raise AssertionError("never reached")
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep"
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="is a file, not a folder"):
        io.check_output_folder(tmp_path / "file", ("drive.json",), "drive --out")


def test_an_output_unit_into_the_current_folder(tmp_path, monkeypatch):
    out = tmp_path / "here"
    out.mkdir()
    monkeypatch.chdir(out)
    with io.output_unit(".", ("a.csv",), "sweep --out") as scratch:
        (scratch / "a.csv").write_text("x")
    assert (out / "a.csv").read_text() == "x" and sorted(p.name for p in tmp_path.iterdir()) == ["here"]


def test_json_with_a_key_given_twice_or_nested_too_deep_is_named(tmp_path):
    from jaxtrail import configs

    twice = tmp_path / "config.json"
    values = configs.quick().to_dict()
    text = io.dumps(values).replace('"C": ', '"C": 1.0, "C": ', 1)  # which C is meant?
    twice.write_text(text)
    with pytest.raises(ValueError, match=r"config\.json: the key 'C' is given twice in one object"):
        configs.load(twice)
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(ValueError, match=r"deep\.json: nested too deeply to read"):
        io.read_json(deep)


def test_non_finite_numbers_are_written_as_null_and_named(tmp_path):
    """A diverging DNN member's NaN loss ended a sweep in "Out of range float values are not
    JSON compliant", after the fit, with a partial folder."""
    payload = {"points": [{"best": 0.5}, {"best": np.float32("nan")}], "loss": np.array([1.0, np.inf])}
    io.write_json(tmp_path / "s.json", payload)
    back = io.read_json(tmp_path / "s.json")
    assert back["points"] == [{"best": 0.5}, {"best": None}] and back["loss"] == [1.0, None]
    assert back[io.NON_FINITE_KEY] == ["points.1.best", "loss.1"]
    io.write_json(tmp_path / "t.json", {"ok": 1.5})
    assert io.read_json(tmp_path / "t.json") == {"ok": 1.5}  # no flag where every number is finite
