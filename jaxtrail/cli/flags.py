"""One flag style for every command: tyro over the run config's own dataclasses.

A command's options are a frozen dataclass (its own fields plus the config sections it
uses, e.g. ``drive: configs.DriveConfig``), parsed by :func:`parse` with the defaults of a
profile or of a run's ``config.json``: every section field is a dotted flag
(``--drive.episodes``), its help text is the field's docstring, and its default is never
retyped here. The short forms kept from the argparse days (``--episodes``) are spelled out
per command as a ``{short: dotted}`` map and rewritten before tyro sees the line.
A command with actions (``jaxtrail data build``) parses through :func:`parse_action`, one
dataclass per action. An option's check that fails in its dataclass's ``__post_init__`` (a
config section's too) is a tyro error naming the field (exit code 2).
"""

from __future__ import annotations

import os
import textwrap

# Plain help text (no box drawing, no colours), set before anything imports tyro.
os.environ.setdefault("PYTHON_TYRO_UTF8_BOXES", "False")
os.environ.setdefault("PYTHON_TYRO_ANSI_CODES", "False")


#: The persistent XLA compilation cache of the commands that compile (``--compile-cache``).
DEFAULT_CACHE = os.path.join(os.path.expanduser("~"), ".cache", "jaxtrail", "xla")


def expand(argv: list[str], short_flags: dict[str, str]) -> list[str]:
    """``argv`` with each short flag (also ``--flag=value``) replaced by its dotted path."""
    out = []
    for arg in argv:
        name, eq, value = arg.partition("=")
        out.append(short_flags[name] + eq + value if name in short_flags else arg)
    return out


def describe(*parts: str, short_flags: dict[str, str] | None = None) -> str:
    """A help description: paragraphs wrapped at 80 columns, the short forms listed last."""
    parts = list(parts)
    if short_flags:
        parts.append("Short forms: " + ", ".join(f"{k} = {v}" for k, v in short_flags.items()) + ".")
    return "\n\n".join(textwrap.fill(part, 80) for part in parts)


def parse(cls, argv: list[str], *, prog: str, description: str, default=None,
          short_flags: dict[str, str] | None = None):
    """An instance of dataclass ``cls`` from ``argv`` (tyro; ``default``: the defaults shown)."""
    import tyro

    return tyro.cli(cls, default=default, args=expand(list(argv), short_flags or {}), prog=prog,
                    description=description)


def parse_action(actions: dict, argv: list[str], *, prog: str, description: str,
                 short_flags: dict[str, str] | None = None):
    """The dataclass instance of the action ``argv`` names (``{name: cls}``; tyro subcommands)."""
    import tyro

    return tyro.extras.subcommand_cli_from_dict(actions, args=expand(list(argv), short_flags or {}), prog=prog,
                                                description=description)


def run_config(run: str | None):
    """The config of run folder ``run`` (its ``config.json``), or the quick profile where it has none.

    The two may differ in ``out`` (where the run was written: a copied or moved run, or one
    continued into its new place with ``reproduce --config RUN/config.json``), which no stage
    reads.

    Raises:
      ValueError: ``config.json`` and the run's ``stages.json`` describe different configs: a
        reproduction of a new config started there and has not finished, so its stage folders
        are still the earlier run's (reading both would mix two runs).
    """
    from jaxtrail import configs, contracts

    path = os.path.join(run, "config.json") if run else ""
    if not (path and os.path.isfile(path)):
        return configs.RunConfig()
    cfg = configs.load(path)
    stages_path = os.path.join(run, contracts.STAGES_FILE)
    if os.path.isfile(stages_path):
        recorded = contracts.run_stages(run).get("config")
        try:
            same = recorded is None or configs.replace(configs.from_dict(recorded), out=cfg.out) == cfg
        except ValueError as err:
            raise ValueError(f"{stages_path}: 'config' is no config this version reads: {err}") from None
        if not same:
            raise ValueError(f"{run}: config.json and {contracts.STAGES_FILE} describe different runs (a reproduction "
                             f"of config.json started and has not finished, so the stage folders are still the "
                             f"earlier run's); finish it with `jaxtrail reproduce --config {path}`, or read another run")
    return cfg


def pre_parse(argv: list[str], name: str, default=None):
    """The value of option ``name`` on ``argv`` (``--run R`` or ``--run=R``), read before tyro parses the line."""
    import argparse

    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument(name, default=default)
    known, _ = pre.parse_known_args(argv)
    return getattr(known, name.lstrip("-").replace("-", "_"))


def use_compile_cache(directory: str) -> None:
    """Points JAX's persistent compilation cache at ``directory`` ('' leaves it off)."""
    if not directory:
        return
    import jax

    os.makedirs(directory, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", directory)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def passthrough(subparsers, name: str, help: str, main) -> None:
    """Lists command ``name`` in ``jaxtrail --help``; its arguments go to ``main(argv)`` unparsed."""
    import argparse

    parser = subparsers.add_parser(name, add_help=False, help=help)
    parser.add_argument("args", nargs=argparse.REMAINDER)
    parser.set_defaults(func=lambda args: main(args.args))


__all__ = ["DEFAULT_CACHE", "describe", "expand", "parse", "parse_action", "passthrough", "pre_parse", "run_config",
           "use_compile_cache"]
