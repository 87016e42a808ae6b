"""File helpers: atomic writes (a temporary file beside the target, then ``os.replace``)
and pickle-free npz reads.

A reader sees either the old file or the complete new one, never half a file, and a
write that fails midway leaves the old file as it was (the temporary file is removed).
"""

from __future__ import annotations

import json
import os
import tempfile
from typing import Any, BinaryIO, Callable


def file_mode() -> int:
    """The mode ``open`` gives a new file under the current umask (0644 under umask 022)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def write_with(path: str | os.PathLike, write: Callable[[BinaryIO], Any]) -> str:
    """Calls ``write(handle)`` on a binary temporary file, then renames it to ``path``.

    The file gets the mode the umask allows (:func:`file_mode`), like any file ``open``
    creates, not the private 0600 of a temporary file: others can read what a run writes.
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{os.path.basename(path)}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
        os.chmod(tmp, file_mode())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_bytes(path: str | os.PathLike, payload: bytes) -> str:
    """Writes ``payload`` to ``path`` atomically."""
    return write_with(path, lambda handle: handle.write(payload))


def write_json(path: str | os.PathLike, payload: Any, **dumps_kwargs) -> str:
    """Writes ``json.dumps(payload, **dumps_kwargs)`` atomically (UTF-8)."""
    return write_bytes(path, json.dumps(payload, **dumps_kwargs).encode())


def read_npz(path: str | os.PathLike) -> dict:
    """Reads every array of an ``.npz`` file, never unpickling (a user's file is data only).

    Raises:
      FileNotFoundError: ``path`` does not exist.
      ValueError: the file is not an npz archive, or an array needs pickles (object dtype).
    """
    import numpy as np

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as archive:
            return {name: np.asarray(archive[name]) for name in archive.files}
    except (ValueError, OSError) as err:
        raise ValueError(f"{path}: cannot be read as an npz archive without pickles ({err})") from None
