"""The command line's conventions: ``--version`` from the package metadata, ``python -m jaxtrail``."""

import subprocess
import sys
from importlib.metadata import version

import pytest

import jaxtrail
from jaxtrail import cli


def test_version_has_one_source(capsys):
    assert jaxtrail.__version__ == version("jaxtrail")
    with pytest.raises(SystemExit) as stop:
        cli.main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"jaxtrail {version('jaxtrail')}"


def test_python_dash_m_runs_the_same_command_line():
    out = subprocess.run([sys.executable, "-m", "jaxtrail", "--help"], capture_output=True, text=True, check=True)
    for command in ("reproduce", "world", "data", "train", "fuse", "analyze"):
        assert command in out.stdout


@pytest.mark.parametrize("error, line", [
    (OSError(28, "No space left on device", "runs/x/sweep.csv"), "runs/x/sweep.csv: No space left on device"),
    (OSError(30, "Read-only file system", "/mnt/ro/run"), "/mnt/ro/run: Read-only file system"),
    (NotADirectoryError(20, "Not a directory", "notes.txt/run"), "notes.txt/run: Not a directory"),
    (FileExistsError(17, "File exists", "runs/a", None, "runs/b"), "runs/a -> runs/b: File exists"),
    (FileNotFoundError("--config: x.json does not exist"), "--config: x.json does not exist"),
])
def test_the_operating_systems_errors_are_one_line_naming_the_path(monkeypatch, capsys, error, line):
    """EROFS, ENOSPC, ENOTDIR and EEXIST ended in raw tracebacks from six commands."""
    from jaxtrail.cli import analyze

    def fail(argv):
        raise error

    monkeypatch.setattr(analyze, "main", fail)
    assert cli.main(["analyze", "--predictions", "p", "--out", "o"]) == 2
    err = capsys.readouterr().err
    assert err == f"jaxtrail analyze: error: {line}\n"
