"""The synthetic paired ground/aerial trail world: a pure JAX renderer.

A scene (``sample_scene``) is a trail on flat ground with an optional branch, trees, a
palette and lighting. A pair (``sample_pairs``, ``iter_split``) is the ground robot's and
the aerial robot's view of one pose in a scene, with the exact label from the geometry.

The names below are loaded from their submodules on first use, so that reading the
world's config (``jaxtrail.world.config``, which ``jaxtrail.configs`` imports) starts no
renderer and no JAX.
"""

from __future__ import annotations

import importlib

_SOURCES = {
    "config": ("PRESETS", "SPLITS", "Preset", "SplitSpec", "WorldConfig", "get_preset", "validate"),
    "geometry": ("Camera", "make_camera", "project", "ray_directions"),
    "pairs": ("OUTPUT_KEYS", "SWEEPABLE_KNOBS", "Pose", "default_config", "iter_split", "labels_from_alpha",
              "pose_geometry", "render_pair", "render_pairs", "sample_pairs", "sample_pairs_over", "sample_pose",
              "split_size"),
    "render": ("pair_cameras", "render_view"),
    "scene": ("Scene", "sample_scene"),
}
_WHERE = {name: module for module, names in _SOURCES.items() for name in names}


def __getattr__(name: str):
    if name in _WHERE:
        value = getattr(importlib.import_module(f"jaxtrail.world.{_WHERE[name]}"), name)
        globals()[name] = value
        return value
    try:  # a submodule (jaxtrail.world.terrain, ...) read as an attribute
        return importlib.import_module(f"jaxtrail.world.{name}")
    except ModuleNotFoundError as err:
        if err.name != f"jaxtrail.world.{name}":
            raise
    raise AttributeError(f"module 'jaxtrail.world' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_WHERE))


__all__ = sorted(_WHERE)
