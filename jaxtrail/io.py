"""The project's file helpers: the one atomic writer (a temporary file beside the target,
then ``os.replace``), one JSON style, and pickle-free reads.

A reader sees either the old file or the complete new one, never half a file, and a
write that fails midway leaves the old file as it was (the temporary file is removed).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Any, BinaryIO, Callable, Iterator, Sequence


def _umask() -> int:
    umask = os.umask(0)  # reading the umask means setting it: put it back at once
    os.umask(umask)
    return umask


def file_mode() -> int:
    """The mode ``open`` gives a new file under the current umask (0644 under umask 022)."""
    return 0o666 & ~_umask()


def folder_mode() -> int:
    """The mode ``os.makedirs`` gives a new folder under the current umask (0755 under umask 022)."""
    return 0o777 & ~_umask()


def sha256_file(path: str | os.PathLike) -> str:
    """The SHA-256 of a file's bytes (hex), read a MiB at a time."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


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


def _json_default(value):
    """Paths and NumPy scalars and arrays as JSON values; anything else is an error."""
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if hasattr(value, "tolist"):  # NumPy scalars and arrays
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


#: The key a JSON object written by :func:`dumps` gains when some of its numbers were NaN
#: or infinite: their paths (``points.3.best_accuracy_mean``), each written as ``null``.
NON_FINITE_KEY = "non_finite_fields"


def _finite(value, path: str, found: list):
    """``value`` as plain JSON values with every NaN or infinite float replaced by None
    (its path appended to ``found``)."""
    if not isinstance(value, (dict, list, tuple, str, int, float, bool, type(None))):
        value = _json_default(value)  # paths and NumPy values, as the strict path writes them
    if isinstance(value, float):
        if value != value or value in (float("inf"), float("-inf")):
            found.append(path or "(the value)")
            return None
        return value
    if isinstance(value, dict):
        return {k: _finite(v, f"{path}.{k}" if path else str(k), found) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v, f"{path}.{i}" if path else str(i), found) for i, v in enumerate(value)]
    return value


def dumps(payload: Any, *, compact: bool = False) -> str:
    """The project's one JSON style: 2-space indents (``compact``: none), keys in the
    order given, strict JSON, paths and NumPy values as plain values.

    A NaN or infinite number (a diverged fit's loss, an accuracy of an empty set) is written
    as ``null``, and an object payload gains :data:`NON_FINITE_KEY`: the paths of those
    values, so a reader tells a missing value from a non-finite one. Strict JSON has no NaN.
    """
    options = {"separators": (",", ":")} if compact else {"indent": 2}
    try:
        text = json.dumps(payload, allow_nan=False, default=_json_default, **options)
    except ValueError:  # a NaN or inf somewhere: written as null, and named
        found: list = []
        clean = _finite(payload, "", found)
        if isinstance(clean, dict):
            clean[NON_FINITE_KEY] = found
        text = json.dumps(clean, allow_nan=False, default=_json_default, **options)
    return text if compact else text + "\n"


def write_json(path: str | os.PathLike, payload: Any, *, compact: bool = False) -> str:
    """Writes ``payload`` atomically in the project's JSON style (:func:`dumps`), UTF-8."""
    return write_bytes(path, dumps(payload, compact=compact).encode())


def read_json(path: str | os.PathLike, what: str = "") -> Any:
    """Reads a JSON file.

    Raises:
      FileNotFoundError: ``path`` does not exist (the message names it, and ``what`` it is).
      ValueError: the file is not valid UTF-8 JSON, naming the file and the position; an
        object that gives one key twice (which value is meant is ambiguous: Python's reader
        silently keeps the last), or nesting deeper than Python's parser reads.
    """
    path = os.fspath(path)
    label = f"{what} {path}" if what else path
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{label}: no such file")
    try:
        with open(path, "rb") as handle:
            text = handle.read().decode("utf-8")
        return json.loads(text, object_pairs_hook=_unique_keys)
    except UnicodeDecodeError as err:
        raise ValueError(f"{label}: not UTF-8 ({err})") from None
    except json.JSONDecodeError as err:
        raise ValueError(f"{label}: not valid JSON ({err})") from None
    except _DuplicateKey as err:
        raise ValueError(f"{label}: the key {err.args[0]!r} is given twice in one object") from None
    except RecursionError:
        raise ValueError(f"{label}: nested too deeply to read") from None


class _DuplicateKey(Exception):
    pass


def _unique_keys(pairs):
    seen = {}
    for key, value in pairs:
        if key in seen:
            raise _DuplicateKey(key)
        seen[key] = value
    return seen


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


def check_output_folder(folder: str | os.PathLike, outputs: Sequence[str], what: str) -> Path:
    """``folder`` as the output of a command that writes ``outputs`` (file and folder names):
    new, empty, or holding a previous output of that command only.

    Raises:
      ValueError: ``folder`` is a file, or holds anything else (naming the first few), so
        that replacing it (:func:`output_unit`) would lose a file of the user's.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{what}: {folder} is a file, not a folder")
    if folder.is_dir():
        foreign = sorted(p.name for p in folder.iterdir() if p.name not in outputs)
        if foreign:
            raise ValueError(f"{what}: {folder} holds {foreign[:5]}, which are not this command's output "
                             f"({list(outputs)}); name a new or empty folder")
    return folder


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def recover_output_unit(folder: str | os.PathLike) -> list[str]:
    """Tidies what killed :func:`output_unit` calls left beside ``folder``; returns what it did.

    A kill between the unit's two renames leaves no ``folder`` and the previous output at
    ``.<name>-old-*/previous``: it is moved back (the previous complete output, as if the
    killed command never ran). A kill while the previous output was being removed leaves
    ``.<name>-old-*`` beside the new ``folder``: removed. A scratch folder
    ``.<name>-<pid>-*.tmp`` whose process is no longer alive is removed (a live one is
    another command's, writing now, and is left alone).
    """
    folder = Path(os.path.abspath(os.fspath(folder)))
    done = []
    if not folder.parent.is_dir():
        return done
    # mkdtemp's names: the prefix, 8 characters of [a-z0-9_], the suffix (exactly, so that a
    # sibling output such as ``<name>-old``'s own files never match).
    name = re.escape(folder.name)
    old_name = re.compile(rf"\.{name}-old-[a-z0-9_]{{8}}")
    scratch_name = re.compile(rf"\.{name}-(\d+)-[a-z0-9_]{{8}}\.tmp")
    for path in sorted(folder.parent.iterdir()):
        if old_name.fullmatch(path.name):
            previous = path / "previous"
            if not folder.exists() and previous.is_dir():
                os.replace(previous, folder)
                done.append(f"restored the previous output from {path.name}")
            shutil.rmtree(path, ignore_errors=True)
            done.append(f"removed {path.name}")
        elif (match := scratch_name.fullmatch(path.name)) and not _pid_alive(int(match.group(1))):
            shutil.rmtree(path, ignore_errors=True)
            done.append(f"removed {path.name} (its process {match.group(1)} is gone)")
    return done


@contextlib.contextmanager
def output_unit(folder: str | os.PathLike, outputs: Sequence[str], what: str) -> Iterator[Path]:
    """A command's several outputs written as a unit: yields a scratch folder beside ``folder``
    to write them into; when the block ends, the scratch folder is renamed into place (a
    previous output moved aside first, then removed). An error or a kill inside the block
    leaves ``folder`` as it was (the scratch folder is removed on an error), and one between
    the two renames leaves the previous output beside it as ``.<name>-old-*``: never a mix of
    two runs' files. What a killed call left beside ``folder`` is tidied first
    (:func:`recover_output_unit`: the previous output moved back, dead scratch removed), then
    ``folder`` is checked (:func:`check_output_folder`).
    """
    folder = Path(os.path.abspath(os.fspath(folder)))  # '.' has no name
    recover_output_unit(folder)
    check_output_folder(folder, outputs, what)
    with _swapped_in(folder) as scratch:
        yield scratch


@contextlib.contextmanager
def replaced_folder(folder: str | os.PathLike) -> Iterator[Path]:
    """:func:`output_unit` for a folder that only its writer ever writes (``tb/`` inside a
    stage's own folder, say): the same scratch folder, renames and tidying of what a killed
    call left, without the check of what the folder holds, whose names the writer does not
    choose (a library's event files)."""
    folder = Path(os.path.abspath(os.fspath(folder)))
    recover_output_unit(folder)
    with _swapped_in(folder) as scratch:
        yield scratch


@contextlib.contextmanager
def _swapped_in(folder: Path) -> Iterator[Path]:
    """The scratch folder of :func:`output_unit`, renamed into ``folder``'s place at the end."""
    folder.parent.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=f".{folder.name}-{os.getpid()}-", suffix=".tmp", dir=folder.parent))
    try:
        yield scratch
        os.chmod(scratch, folder_mode())  # mkdtemp's folders are private (0700)
        if folder.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{folder.name}-old-", dir=folder.parent))
            os.replace(folder, old / "previous")
            os.replace(scratch, folder)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(scratch, folder)
    except BaseException:
        shutil.rmtree(scratch, ignore_errors=True)
        raise

