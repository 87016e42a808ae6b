"""npz reads never unpickle: a user's file is data only."""

import numpy as np
import pytest

from jaxtrail.atomic import read_npz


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
