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
