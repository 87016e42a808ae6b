"""Every command's ``--help`` shows each of its fields with the field's own docstring (jaxtrail.cli.flags)."""

import dataclasses
import re
import typing

import pytest

from jaxtrail import cli, configs, specs, world
from jaxtrail.cli import analyze, data, drive, extract, fuse, reproduce, sweep, train
from jaxtrail.cli import world as world_command

#: Each command line (a command, or a command and its action) and the dataclass its options are.
COMMANDS = {
    ("reproduce",): configs.RunConfig,
    ("world", "preview"): world_command.PreviewArgs,
    ("data", "build"): data.BuildArgs,
    ("data", "info"): data.InfoArgs,
    ("train",): train.TrainArgs,
    ("extract",): extract.ExtractArgs,
    ("fuse",): fuse.FuseArgs,
    ("analyze",): analyze.AnalyzeArgs,
    ("sweep",): sweep.SweepArgs,
    ("drive",): drive.DriveArgs,
}


def _help(capsys, argv) -> str:
    with pytest.raises(SystemExit) as stop:
        cli.main([*argv, "--help"])
    assert stop.value.code == 0
    return capsys.readouterr().out


def _entries(text: str) -> dict[str, str]:
    """``{flag: help}`` of a tyro help text: a flag line (its metavar, and its help where the
    help fits beside it), then its indented help lines."""
    entries, flag = {}, None
    for line in text.splitlines():
        match = re.match(r"^\s{2}(--[\w.-]+)(.*)$", line)
        if match:
            flag = match.group(1)
            entries[flag] = match.group(2)
        elif flag and line.startswith(" " * 8) and line.strip():
            entries[flag] += " " + line.strip()
        else:
            flag = None
    return {k: " ".join(v.split()) for k, v in entries.items()}


def _first_line(cls, name: str) -> str:
    import inspect
    import ast

    source = inspect.getsource(cls)
    body = ast.parse(source).body[0].body
    for node, after in zip(body, body[1:]):
        if isinstance(node, ast.AnnAssign) and node.target.id == name and isinstance(after, ast.Expr):
            return after.value.value.strip().splitlines()[0]
    raise AssertionError(f"{cls.__name__}.{name} has no docstring")


@pytest.mark.parametrize("argv, fields", [
    (["reproduce"], {"--world.beta-deg": (world.WorldConfig, "beta_deg"),
                     "--world.trail-contrast": (world.WorldConfig, "trail_contrast"),
                     "--fusion.seeds": (configs.FusionConfig, "seeds"),
                     "--drive.episodes": (configs.DriveConfig, "episodes"),
                     "--classifier.momentum": (configs.ClassifierConfig, "momentum")}),
    (["train"], {"--classifier.train.epochs": (specs.TrainConfig, "epochs"),
                 "--classifier.train.model.name": (specs.ModelConfig, "name"),
                 "--classifier.train.augment.mirror-prob": (specs.AugmentConfig, "mirror_prob")}),
    (["drive"], {"--drive.courses": (configs.DriveConfig, "courses"),
                 "--drive.heading-hold-s": (configs.DriveConfig, "heading_hold_s")}),
])
def test_help_shows_each_fields_docstring(capsys, argv, fields):
    entries = _entries(_help(capsys, argv))
    for flag, (cls, name) in fields.items():
        assert flag in entries, flag
        assert " ".join(_first_line(cls, name).split()) in entries[flag], (flag, entries[flag])


def _flags(cls, prefix="") -> dict[str, tuple[type, str]]:
    """``{flag: (class, field)}`` of every leaf field of dataclass ``cls``, nested sections by dotted path."""
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            out.update(_flags(hints[f.name], f"{prefix}{f.name}."))
        else:
            out["--" + prefix + f.name.replace("_", "-")] = (cls, f.name)
    return out


def test_every_command_is_checked():
    commands = {line[0] for line in COMMANDS}
    assert commands == set(cli.TYRO_COMMANDS)
    for name, module in (("data", data), ("world", world_command)):
        assert {line[1] for line in COMMANDS if line[0] == name} == set(module.ACTIONS)
    assert reproduce.SHORT_FLAGS  # the module is the reproduce command's


@pytest.mark.parametrize("argv", list(COMMANDS), ids=" ".join)
def test_every_field_is_listed_with_its_own_docstring(capsys, argv):
    entries = _entries(_help(capsys, list(argv)))
    flags = _flags(COMMANDS[argv])
    assert flags
    for flag, (cls, name) in flags.items():
        assert flag in entries, (flag, sorted(entries))
        assert " ".join(_first_line(cls, name).split()) in entries[flag], (flag, entries[flag])


def test_no_two_world_fields_share_a_help_text(capsys):
    entries = _entries(_help(capsys, ["reproduce"]))
    helps = {}
    for f in dataclasses.fields(world.WorldConfig):
        flag = "--world." + f.name.replace("_", "-")
        text = entries[flag].split(" (default")[0]
        assert text, flag
        helps.setdefault(text, []).append(flag)
    assert not {text: flags for text, flags in helps.items() if len(flags) > 1}


def test_every_run_config_field_has_a_docstring():
    def walk(cls):
        for f in dataclasses.fields(cls):
            _first_line(cls, f.name)
            if dataclasses.is_dataclass(f.type if not isinstance(f.type, str) else None):
                walk(f.type)
    for cls in (configs.RunConfig, configs.DataConfig, configs.ClassifierConfig, configs.FusionConfig,
                configs.SVMConfig, configs.SoftmaxConfig, configs.DNNSection, configs.AnalysisConfig,
                configs.LatencyConfig, configs.DriveConfig, world.WorldConfig, specs.TrainConfig,
                specs.ModelConfig, specs.AugmentConfig):
        walk(cls)


def test_train_accepts_every_profile(capsys):
    for name in configs.PROFILES:
        entries = _entries(_help(capsys, ["train", "--profile", name]))
        epochs = configs.profile(name).classifier.train.epochs
        assert f"(default: {epochs})" in entries["--classifier.train.epochs"]
