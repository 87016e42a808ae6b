"""The data stage: the dataset every other stage reads (docs/DATA.md).

Run by ``jaxtrail reproduce``. Three sources, by the ``data`` section: an existing dataset
(``data.data_dir``, read where it is, never copied), a folder of images in the documented
layout (``data.manual_dir``, built into ``<stage folder>/data``) or the synthetic world
(``data.preset`` with the ``world`` section, rendered into ``<stage folder>/data``). The
stage's cache key hashes the source, its settings and, for files on disk, every byte of
them (:func:`content_fingerprint`): an edited image or a rebuilt dataset is never served
from the cache.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from pathlib import Path

from jaxtrail.configs import RunConfig

#: The stage reads no other stage.
INPUTS: tuple[str, ...] = ()
#: What its key hashes of the config (with the content of the files, :func:`config_key`).
SECTIONS = ("data", "world")


def content_fingerprint(root: str | os.PathLike) -> dict:
    """Names, sizes and content hashes of every file under ``root`` (hidden files and
    folders, such as a build's lock or an unfinished build's scratch, left out), as
    ``{"files", "bytes", "sha256"}``. Reads every byte once per run.
    """
    root = Path(root)
    digest, count, total = hashlib.sha256(), 0, 0
    for folder, dirs, files in os.walk(root):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        for name in sorted(f for f in files if not f.startswith(".")):
            path = Path(folder) / name
            payload = path.read_bytes()
            relative = path.relative_to(root).as_posix()
            digest.update(f"{relative}\0{len(payload)}\0".encode() + hashlib.sha256(payload).digest())
            count, total = count + 1, total + len(payload)
    return {"files": count, "bytes": total, "sha256": digest.hexdigest()[:16]}


def config_key(cfg: RunConfig) -> dict:
    """What the stage's cache key hashes: the source, its settings and its content."""
    data_cfg = cfg.data
    if data_cfg.data_dir:
        from jaxtrail import data

        summary = data.info(data_cfg.data_dir)  # raises a clear error for a bad or unfinished dataset
        return {"source": "data_dir", "summary": summary, "content": content_fingerprint(data_cfg.data_dir)}
    if data_cfg.manual_dir:
        return {"source": "folder", "manual_dir": os.path.abspath(data_cfg.manual_dir),
                "image_size": list(data_cfg.image_size or cfg.classifier.train.model.image_size),
                "content": content_fingerprint(data_cfg.manual_dir)}
    from jaxtrail import world

    preset = world.get_preset(data_cfg.preset)
    # The world's knobs and splits are part of the key: a changed world is rebuilt.
    return {"source": "synthetic", "preset": data_cfg.preset, "seed": data_cfg.seed,
            "world": dataclasses.asdict(cfg.world),
            "splits": {k: dataclasses.asdict(v) for k, v in preset.splits.items()}}


def world_overrides(cfg: RunConfig) -> dict:
    """The world section's fields that differ from the data preset's world."""
    from jaxtrail import world

    base = world.get_preset(cfg.data.preset).world
    return {f.name: getattr(cfg.world, f.name) for f in dataclasses.fields(cfg.world)
            if getattr(cfg.world, f.name) != getattr(base, f.name)}


def existing(cfg: RunConfig) -> Path | None:
    """The dataset the run reads where it is (``data.data_dir``), or None: the stage builds one."""
    return Path(cfg.data.data_dir) if cfg.data.data_dir else None


def output(folder: Path) -> Path:
    """Where a built dataset lies in the stage folder (what the other stages read)."""
    return Path(folder) / "data"


def run(cfg: RunConfig, inputs: dict, out: Path, ctx) -> None:
    """Builds the dataset into ``output(out)`` (a build that finished before the stage did is kept)."""
    from jaxtrail import data

    target = output(out)
    if target.exists():  # an earlier attempt may have finished the build but not the stage
        try:
            data.info(target)
            return
        except (ValueError, FileNotFoundError):
            pass
    if cfg.data.manual_dir:
        size = tuple(cfg.data.image_size or cfg.classifier.train.model.image_size)
        data.build("folder", target, manual_dir=cfg.data.manual_dir, image_size=size)
    else:
        overrides = world_overrides(cfg)
        data.build("synthetic", target, preset=cfg.data.preset, seed=cfg.data.seed,
                   **({"world": overrides} if overrides else {}))


__all__ = ["INPUTS", "SECTIONS", "config_key", "content_fingerprint", "existing", "output", "run", "world_overrides"]
