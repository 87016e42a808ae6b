"""Shared helpers for the jaxtrail.data tests: a fake world and tiny image trees on disk.

The fake world follows the ``jaxtrail.world`` contract (docs/CONTRACTS.md): ``PRESETS``
with ``.world.image_size`` and ``.splits``, ``iter_split(preset, split, seed,
batch_size)`` yielding dicts of NumPy arrays, and ``split_size``.
"""

from __future__ import annotations

import hashlib
import sys
import types
from pathlib import Path

import cv2
import numpy as np

from jaxtrail.labels import GS, MR

FAKE_SPLITS = {"train": 10, "fusion": 5, "test": 7}
FAKE_SIZE = (6, 8)


def fake_split_arrays(split: str, seed: int, splits=None, image_size=FAKE_SIZE,
                      location_offsets=None) -> dict[str, np.ndarray]:
    """The whole split the fake world yields, as arrays (the build's expected content)."""
    splits = splits or FAKE_SPLITS
    names = list(splits)
    n = splits[split]
    rng = np.random.default_rng([seed, names.index(split)])
    offsets = location_offsets or {s: 100 * i for i, s in enumerate(names)}
    limited = np.arange(n) % 4 == 3
    label = rng.integers(0, 3, n).astype(np.int32)
    label = np.where(limited & (label == GS), MR, label).astype(np.int32)
    return {
        "ground": rng.integers(0, 256, (n, *image_size, 3), dtype=np.uint8),
        "aerial": rng.integers(0, 256, (n, *image_size, 3), dtype=np.uint8),
        "label": label,
        "alpha_deg": rng.uniform(-80, 80, n).astype(np.float32),
        "location": (offsets[split] + np.arange(n) // 3).astype(np.int32),
        "limited_view": limited,
    }


def make_fake_world(splits=None, image_size=FAKE_SIZE, fail_after_batches=None,
                    location_offsets=None, name="tiny") -> types.ModuleType:
    """A module standing in for ``jaxtrail.world`` with one preset, ``name``."""
    splits = splits or FAKE_SPLITS
    module = types.ModuleType("jaxtrail.world")
    module.PRESETS = {
        name: types.SimpleNamespace(
            name=name, world=types.SimpleNamespace(image_size=image_size),
            splits={s: types.SimpleNamespace(size=n) for s, n in splits.items()})
    }
    calls = {"batches": 0}

    def iter_split(preset, split, seed=0, batch_size=64):
        arrays = fake_split_arrays(split, seed, splits, image_size, location_offsets)
        for start in range(0, splits[split], batch_size):
            if fail_after_batches is not None and calls["batches"] >= fail_after_batches:
                raise RuntimeError("fake world failed midway")
            calls["batches"] += 1
            yield {k: v[start:start + batch_size] for k, v in arrays.items()}

    module.iter_split = iter_split
    module.split_size = lambda preset, split: splits[split]
    return module


def install_fake_world(monkeypatch, **kwargs) -> types.ModuleType:
    world = make_fake_world(**kwargs)
    monkeypatch.setitem(sys.modules, "jaxtrail.world", world)
    return world


def tree_digest(root: Path) -> dict[str, str]:
    """``{relative path: sha256}`` of every file under ``root`` (and its mtimes unchanged)."""
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() + f"@{p.stat().st_mtime_ns}"
        for p in sorted(root.rglob("*")) if p.is_file()
    }


def write_image(path: Path, value: int, size=(20, 30), ext=".jpg") -> Path:
    """Writes an image (H, W = size) of grey ``value`` with a coloured top row."""
    path = path.with_suffix(ext)
    path.parent.mkdir(parents=True, exist_ok=True)
    image = np.full((*size, 3), value, np.uint8)
    image[0, :] = (value, 255 - value, 7)  # a coloured top row: not a flat grey
    assert cv2.imwrite(str(path), image)
    return path


def make_folder_tree(root: Path, layout=None) -> Path:
    """A paired folder layout; ``layout[split][location] = [(name, label, limited), ...]``."""
    layout = layout or {
        "train": {"park": [("a1", "ML", 0), ("a2", "GS", 0), ("a3", "MR", 1)],
                  "hill": [("b1", "move right", 0), ("b10", "0", 0), ("b2", "gs", 0)]},
        "test": {"lake": [("c1", "MR", 0), ("c2", "ML", "yes")]},
        "fusion": {"wood": [("d1", "GS", 0)]},
    }
    value = 10
    for split, locations in layout.items():
        for location, rows in locations.items():
            base = root / split / location
            lines = ["name,label,limited_view"]
            for i, (name, label, limited) in enumerate(rows):
                # Mixed sizes and formats: the build resizes them all.
                size = (20 + 4 * i, 30 + 2 * i)
                ext = ".png" if i % 2 else ".jpg"
                write_image(base / "ground" / name, value, size, ext)
                write_image(base / "aerial" / name, value + 1, (size[1], size[0]), ".jpg")
                lines.append(f"{name}.jpg,{label},{limited}" if i == 0 else f"{name},{label},{limited}")
                value += 7
            (base / "labels.csv").write_text("\n".join(lines) + "\n")
    return root


def run_data_command(argv: list[str]) -> int:
    """Parses with only the data command registered (other stages are not needed)."""
    import argparse

    from jaxtrail.cli import data as data_command

    parser = argparse.ArgumentParser(prog="jaxtrail")
    subparsers = parser.add_subparsers(dest="command", required=True)
    data_command.register(subparsers)
    args = parser.parse_args(argv)
    return args.func(args)


def decision_data(seed, n, noise=1.6, views=2):
    """Per-view probability triples of a noisy classifier (~80% accurate each), and the labels."""
    rng = np.random.default_rng(seed)
    labels = rng.integers(0, 3, n).astype(np.int32)
    out = []
    for _ in range(views):
        logits = 2.0 * np.eye(3)[labels] + noise * rng.standard_normal((n, 3))
        probs = np.exp(logits)
        out.append((probs / probs.sum(1, keepdims=True)).astype(np.float32))
    return tuple(out), labels


# ----------------------------------------------------------------------------- renders across machines
#
# The same code renders byte-identical images on one machine, but XLA:CPU generates other
# code on another CPU type (vector width, FMA), so float rounding differs and a golden of a
# render's bytes holds only where it was recorded (docs/DATA.md, "Which identity holds
# where"). Renders are compared with a tolerance instead. The numbers, from what pure float
# differences did to the 48x48 quick world (sample_pairs(PRNGKey(0), 8) and the quick test
# split's first batch, 64 pairs; tests/test_world_terrain.py):
#
# * a value moves by at most 1-2 grey levels: the NumPy reference renderer against the JAX
#   one, XLA:CPU with --xla_cpu_max_isa=SSE4_2 or AVX (no FMA), --xla_cpu_enable_fast_math,
#   without jax_disable_most_optimizations (as ``jaxtrail data build`` renders);
# * except at an edge that a ray grazes, where a pixel may flip to the other surface, by up
#   to 119 grey levels, seen in at most 0.0054% of a view's pixels (1 of 2,304 in one image);
# * the mean absolute difference over all values was at most 0.0068 grey levels.
#
# A real change moves far more: one degree of camera pitch or field of view changes 27-50%
# of the pixels by more than 2 levels (mean 3.4-6.7), a shift by one pixel over 99%.

RENDER_LEVELS = 2  # a pixel differs when any channel is off by more than this many grey levels
RENDER_SHARE = 1e-3  # at most this share of a view's pixels may differ (0.1%: ~20x the worst seen)
RENDER_MEAN = 0.05  # the mean absolute difference over all values stays below this (grey levels)


def image_difference(actual, expected, *, levels: int = RENDER_LEVELS) -> dict[str, float]:
    """How far two uint8 image arrays of one shape (``[..., H, W, C]``) are apart.

    Returns:
      ``share``: the share of pixels with some channel off by more than ``levels``;
      ``max``: the largest difference of a value; ``mean``: the mean absolute difference
      over all values (grey levels).
    """
    actual, expected = np.asarray(actual), np.asarray(expected)
    if actual.shape != expected.shape or actual.dtype != np.uint8 or expected.dtype != np.uint8:
        raise ValueError(f"image_difference: need uint8 arrays of one shape, got {actual.dtype}{actual.shape} "
                         f"and {expected.dtype}{expected.shape}")
    diff = np.abs(actual.astype(np.int16) - expected.astype(np.int16))
    return {"share": float(np.mean(diff.max(axis=-1) > levels)), "max": int(diff.max(initial=0)),
            "mean": float(diff.mean()) if diff.size else 0.0}


def assert_images_close(actual, expected, *, what: str, levels: int = RENDER_LEVELS,
                        share: float = RENDER_SHARE, mean: float = RENDER_MEAN) -> None:
    """Asserts that two renders agree up to float rounding across machines (numbers above).

    At most ``share`` of the pixels may have a channel off by more than ``levels`` grey
    levels (by any amount: an edge may flip), and the mean absolute difference stays
    below ``mean``. ``what`` names the view in the failure message, with the measured
    share of differing pixels and the max and mean difference.
    """
    got = image_difference(actual, expected, levels=levels)
    if got["share"] > share or got["mean"] >= mean:
        raise AssertionError(
            f"{what}: {100 * got['share']:.3f}% of pixels differ by more than {levels} grey levels "
            f"(allowed {100 * share:.3f}%), max difference {got['max']}, mean {got['mean']:.4f} "
            f"(allowed < {mean}), shape {np.shape(actual)}")
