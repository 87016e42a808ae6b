"""The ``jaxtrail`` command line: one subcommand per stage.

Each command lives in ``jaxtrail/cli/<name>.py`` and exposes ``main(argv)`` (its return
value is the exit code) and ``register(subparsers)``, which lists it in ``jaxtrail --help``.
A command parses its own arguments through tyro, one flag per config field by its dotted
path (``--fusion.heads``, ``--analysis.eq7-min-count``; :mod:`jaxtrail.cli.flags`), and
makes one call into the library. :data:`TYRO_COMMANDS` maps each command to its module.

Compiled programs are kept across commands in JAX's persistent compilation cache:
``jaxtrail reproduce`` in the run folder (``RUN/.xla-cache``, :func:`jaxtrail.pipeline.reproduce`),
every other command in ``~/.cache/jaxtrail/xla`` (``JAXTRAIL_COMPILE_CACHE=DIR`` moves it,
``=''`` turns it off; ``train`` and ``extract`` also take ``--compile-cache``; a
``JAX_COMPILATION_CACHE_DIR`` of one's own wins), so a second command compiles only what is new
(:func:`default_compile_cache`).

Messages go through :mod:`logging` (logger ``jaxtrail``) to stderr, written through
tqdm so that they never break a progress bar; ``-q/--quiet`` shows warnings only,
``-v/--verbose`` adds debug messages. Both may stand anywhere on the line.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

# Order is the order shown in ``jaxtrail --help``.
COMMAND_MODULES = (
    "jaxtrail.cli.reproduce",
    "jaxtrail.cli.world",
    "jaxtrail.cli.data",
    "jaxtrail.cli.train",
    "jaxtrail.cli.extract",
    "jaxtrail.cli.fuse",
    "jaxtrail.cli.analyze",
    "jaxtrail.cli.sweep",
    "jaxtrail.cli.drive",
)
#: Every command, and its module (each parses its own arguments through tyro in ``main(argv)``).
TYRO_COMMANDS = {module.rpartition(".")[2]: module for module in COMMAND_MODULES}
QUIET, VERBOSE = ("-q", "--quiet"), ("-v", "--verbose")


class TqdmHandler(logging.Handler):
    """Writes records with ``tqdm.write`` (to stderr), above any progress bar."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            from tqdm import tqdm

            tqdm.write(self.format(record), file=sys.stderr)
        except Exception:  # noqa: BLE001  (logging's contract: report, never raise)
            self.handleError(record)


def setup_logging(level: int = logging.INFO) -> None:
    """Routes the ``jaxtrail`` logger to stderr through tqdm at ``level`` (idempotent)."""
    logger = logging.getLogger("jaxtrail")
    logger.setLevel(level)
    if not any(isinstance(h, TqdmHandler) for h in logger.handlers):
        handler = TqdmHandler()
        handler.setFormatter(logging.Formatter("%(message)s"))
        logger.addHandler(handler)
    logger.propagate = False


def build_parser() -> argparse.ArgumentParser:
    from jaxtrail import __version__

    parser = argparse.ArgumentParser(
        prog="jaxtrail",
        description="Cooperative ground/aerial trail following (DL-Cooper, SF-Cooper) in JAX.",
    )
    parser.add_argument("--version", action="version", version=f"jaxtrail {__version__}")
    parser.add_argument(*QUIET, action="store_true", help="warnings and errors only")
    parser.add_argument(*VERBOSE, action="store_true", help="debug messages too")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    subparsers.required = True
    for module_name in COMMAND_MODULES:
        importlib.import_module(module_name).register(subparsers)
    return parser


def default_compile_cache(command: str | None) -> str | None:
    """Turns JAX's persistent compilation cache on for ``command`` (module docstring) through
    JAX's own environment variables, read when JAX is first imported; a process that imported
    JAX already (a notebook, a test calling :func:`main`) keeps its own settings. Returns the
    folder, or None where nothing was set."""
    import os

    from jaxtrail.cli import flags

    if command in (None, "reproduce") or "jax" in sys.modules or "JAX_COMPILATION_CACHE_DIR" in os.environ:
        return None
    folder = os.environ.get("JAXTRAIL_COMPILE_CACHE", flags.DEFAULT_CACHE)
    if not folder:
        return None
    os.environ["JAX_COMPILATION_CACHE_DIR"] = folder
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1.0")
    return folder


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    quiet = any(a in QUIET for a in argv)
    verbose = any(a in VERBOSE for a in argv)
    argv = [a for a in argv if a not in QUIET + VERBOSE]
    setup_logging(logging.WARNING if quiet else logging.DEBUG if verbose else logging.INFO)
    command = next((a for a in argv if not a.startswith("-")), None)
    try:
        if command in TYRO_COMMANDS:  # the command parses its own line (tyro: jaxtrail.cli.flags)
            default_compile_cache(command)
            module = importlib.import_module(TYRO_COMMANDS[command])
            index = argv.index(command)
            return int(module.main(argv[index + 1:]) or 0)
        build_parser().parse_args(argv)  # --help, --version, or an error naming the commands
        return 2
    except (ValueError, OSError) as err:  # OSError: a missing file, a read-only folder, a full disk, ...
        print(f"jaxtrail{' ' + command if command else ''}: error: {_one_line(err)}", file=sys.stderr)
        return 2


def _one_line(err: Exception) -> str:
    """The error as one line: an operating system's error as ``path: cause`` (``[Errno 28] No
    space left on device: 'runs/x'`` becomes ``runs/x: No space left on device``)."""
    if isinstance(err, OSError) and err.strerror and err.filename is not None:
        target = f" -> {err.filename2}" if err.filename2 else ""
        return f"{err.filename}{target}: {err.strerror}"
    return str(err)


__all__ = ["COMMAND_MODULES", "TYRO_COMMANDS", "TqdmHandler", "build_parser", "default_compile_cache", "main",
           "setup_logging"]


if __name__ == "__main__":
    sys.exit(main())
