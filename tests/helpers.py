"""Shared helpers for the jaxtrail.data tests: a fake world and tiny image trees on disk.

The fake world follows the ``jaxtrail.world`` contract (docs/CONTRACTS.md): ``PRESETS``
with ``.world.image_size`` and ``.splits``, ``iter_split(preset, split, seed,
batch_size)`` yielding dicts of NumPy arrays, and ``split_size``.
"""

from __future__ import annotations

import hashlib
import json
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


# Frame names in both styles, deliberately out of string order.
FRAMES = {"lc": ["frame10", "frame9", "frame100"], "sc": ["00000002", "00000010", "00000001"],
          "rc": ["frame2", "frame1"]}


def make_idsia_tree(root: Path, runs=("001", "002", "003")) -> Path:
    """Each frame's grey value encodes (run, camera, frame number) so order is checkable."""
    for r, run in enumerate(runs):
        for c, (camera, names) in enumerate(FRAMES.items()):
            for name in names:
                number = int("".join(ch for ch in name if ch.isdigit()))
                value = 40 * r + 12 * c + {1: 0, 2: 1, 9: 2, 10: 3, 100: 4}[number]
                write_image(root / run / "videos" / camera / "clip_a" / name, value, (24, 32), ".png")
    return root


def run_data_command(argv: list[str]) -> int:
    """Runs a ``jaxtrail data ...`` line through the data command alone (its errors raised, not reported)."""
    from jaxtrail.cli import data as data_command

    assert argv[0] == "data", argv
    return data_command.main(argv[1:])


def write_predictions(folder: Path) -> dict:
    """A fusion stage's PRED_DIR (test.npz, manifest.json) of two combos, 90 pairs; returns test.npz's arrays."""
    rng = np.random.default_rng(5)
    n = 90
    label = rng.integers(0, 3, n).astype(np.int32)
    limited_view = np.arange(n) >= 60
    location = np.where(limited_view, 100 + (np.arange(n) % 3), 7).astype(np.int32)
    ground_probs = rng.dirichlet(np.ones(3), n).astype(np.float32)
    arrays = dict(
        label=label, location=location, limited_view=limited_view, ground_probs=ground_probs,
        aerial_probs=rng.dirichlet(np.ones(3), n).astype(np.float32),
        ground_confidence=ground_probs.max(1), index=np.arange(n, dtype=np.int32),
        pred__svm_decision=np.where(rng.random((2, n)) < 0.9, label, 0).astype(np.int32),
        scores__svm_decision=rng.random((2, n, 3)).astype(np.float32),
        pred__dnn_feature=np.where(rng.random((3, n)) < 0.8, label, 1).astype(np.int32),
        scores__dnn_feature=rng.random((3, n, 3)).astype(np.float32),
    )
    folder.mkdir(parents=True, exist_ok=True)
    np.savez(folder / "test.npz", **arrays)
    manifest = {"combos": [{"name": "svm_decision", "head": "svm", "input": "decision", "seeds": 2},
                           {"name": "dnn_feature", "head": "dnn", "input": "feature", "seeds": 3}],
                "features_dir": "unused"}
    (folder / "manifest.json").write_text(json.dumps(manifest))
    return arrays


# ----------------------------------------------------------------------------- features for the fusion heads
#
# Built with contradicting labels: in fusion.npz and test.npz the label is the class both robots see,
# in train.npz the next class, (seen + 1) % 3; whichever split the heads fitted shows in the test
# predictions.

WIDTH = 4  # feature-vector width (unused by --inputs decision, but part of the contract)


def make_split(seed, n, *, shift):
    """A features split (docs/CONTRACTS.md keys) whose label is ``(seen class + shift) % 3``."""
    rng = np.random.default_rng(seed)
    seen = rng.integers(0, 3, n)

    def probs():
        logits = 3.0 * np.eye(3)[seen] + 0.5 * rng.standard_normal((n, 3))
        p = np.exp(logits)
        return (p / p.sum(1, keepdims=True)).astype(np.float32)

    ground, aerial = probs(), probs()
    split = {
        "ground_probs": ground,
        "aerial_probs": aerial,
        "ground_confidence": ground.max(1),
        "ground_features": rng.random((n, WIDTH), dtype=np.float32),
        "aerial_features": rng.random((n, WIDTH), dtype=np.float32),
        "label": ((seen + shift) % 3).astype(np.int32),
        "location": (np.arange(n) // 10).astype(np.int32),
        "limited_view": np.zeros(n, bool),
        "index": np.arange(n, dtype=np.int32) + 1000 * seed,
    }
    from jaxtrail import contracts

    assert set(split) == set(contracts.FEATURE_KEYS)
    return split, seen


def write_shifted_features(root: Path):
    """FEATURES_DIR ``root`` with train (shifted labels: the next class), fusion and test (the class
    both robots see), from :func:`make_split`; returns ``(root, test split, seen classes of test)``."""
    root.mkdir(parents=True, exist_ok=True)
    np.savez(root / "train.npz", **make_split(1, 150, shift=1)[0])
    np.savez(root / "fusion.npz", **make_split(2, 120, shift=0)[0])
    test, seen = make_split(3, 90, shift=0)
    np.savez(root / "test.npz", **test)
    return root, test, seen


def read_outputs(out):
    """A PRED_DIR's manifest and test.npz arrays."""
    manifest = json.loads((out / "manifest.json").read_text())
    with np.load(out / "test.npz", allow_pickle=False) as pred:
        arrays = {k: pred[k] for k in pred.files}
    return manifest, arrays


def agreement(pred, expected):
    """The share of ``pred`` [S, N] equal to ``expected`` [N]."""
    return float(np.mean(pred == expected[None, :]))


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


def features_split(seed, n, width=5):
    """A features split (docs/CONTRACTS.md keys) of :func:`decision_data`'s views, ``width`` feature values each."""
    (ground, aerial), labels = decision_data(seed, n)
    rng = np.random.default_rng(seed)
    return {
        "ground_probs": ground, "aerial_probs": aerial, "ground_confidence": ground.max(1),
        "ground_features": rng.random((n, width), dtype=np.float32),
        "aerial_features": rng.random((n, width), dtype=np.float32),
        "label": labels, "location": np.arange(n, dtype=np.int32) // 10,
        "limited_view": np.zeros(n, bool), "index": np.arange(n, dtype=np.int32),
    }


# ----------------------------------------------------------------------------- tiny classifier runs
#
# Random 16x16 pairs and two one-epoch tiny classifiers (the extraction's and the train and
# extract commands' tests).

TINY_SIZE = 16


def image_pairs(n, seed):
    """``n`` random pairs of TINY_SIZE images with labels, locations and limited-view flags."""
    rng = np.random.default_rng(seed)
    label = rng.integers(0, 3, n).astype(np.int32)
    return {
        "ground": rng.integers(0, 256, (n, TINY_SIZE, TINY_SIZE, 3)).astype(np.uint8),
        "aerial": rng.integers(0, 256, (n, TINY_SIZE, TINY_SIZE, 3)).astype(np.uint8),
        "label": label,
        "location": (np.arange(n) // 5).astype(np.int32),
        "limited_view": (np.arange(n) % 4 == 0) & (label != 1),
        "alpha_deg": np.zeros(n, np.float32),
    }


def as_source(arrays):
    """An in-memory random-access source following docs/CONTRACTS.md."""
    n = len(arrays["label"])
    return [{k: v[i] for k, v in arrays.items()} for i in range(n)]


def tiny_train_config():
    """One epoch of the tiny CNN at TINY_SIZE, batch 16, no augmentation."""
    from jaxtrail import augment, models, train

    return train.TrainConfig(models.ModelConfig("tiny", image_size=(TINY_SIZE, TINY_SIZE)), epochs=1, batch_size=16,
                             augment=augment.NO_AUGMENT)


def train_tiny_runs(root: Path) -> tuple[str, str]:
    """A ground and an aerial run folder under ``root``, each trained on the same 32 pairs."""
    from jaxtrail import train
    from jaxtrail.stages import classifier as classifier_stage

    data = image_pairs(32, 0)
    for view in ("ground", "aerial"):
        classifier_stage.fit(tiny_train_config(), train.view_data(data, view), str(root / view), seed=1, view=view,
                             progress=False)
    return str(root / "ground"), str(root / "aerial")


def install_fake_data(monkeypatch, splits: dict) -> types.ModuleType:
    """Replaces ``jaxtrail.data`` by a module whose ``load`` serves ``splits`` (name -> arrays) from memory."""
    import jaxtrail

    def load(data_dir, split):
        if split not in splits:
            raise ValueError(f"{data_dir}: no split {split!r}")
        return as_source(splits[split])

    fake = types.ModuleType("jaxtrail.data")
    fake.load = load
    fake.load_arrays = lambda data_dir, split: splits[split]
    monkeypatch.setitem(sys.modules, "jaxtrail.data", fake)
    # `from jaxtrail import data` reads the package attribute once jaxtrail.data was imported.
    monkeypatch.setattr(jaxtrail, "data", fake, raising=False)
    return fake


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
