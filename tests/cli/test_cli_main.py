"""The command line's conventions: ``--version`` from the package metadata, ``python -m jaxtrail``."""

import os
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


def test_commands_keep_their_compiled_programs_in_the_persistent_cache(tmp_path):
    """Set through JAX's own variables before JAX is imported (a fresh process: a command line);
    reproduce keeps its cache in the run folder, and '' or one's own JAX setting wins."""
    base = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}

    def run(command, *, jax_too=False, **env):
        code = ("import os, sys; from jaxtrail import cli; print(cli.default_compile_cache(sys.argv[1]), "
                "os.environ.get('JAX_COMPILATION_CACHE_DIR'))")
        if jax_too:  # JAX itself reads the variables when it is first imported
            code += "; import jax; print(jax.config.jax_compilation_cache_dir, " \
                    "jax.config.jax_persistent_cache_min_compile_time_secs)"
        return subprocess.run([sys.executable, "-c", code, command], capture_output=True, text=True, check=True,
                              env={**base, **env}).stdout.split()

    cache, own = str(tmp_path / "xla"), str(tmp_path / "own")
    assert run("drive", jax_too=True, JAXTRAIL_COMPILE_CACHE=cache) == [cache, cache, cache, "1.0"]
    assert run("reproduce", JAXTRAIL_COMPILE_CACHE=cache) == ["None", "None"]
    assert run("sweep", JAXTRAIL_COMPILE_CACHE="") == ["None", "None"]
    assert run("drive", JAXTRAIL_COMPILE_CACHE=cache, JAX_COMPILATION_CACHE_DIR=own) == ["None", own]
