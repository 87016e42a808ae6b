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
