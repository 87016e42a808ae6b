"""The synthetic paired ground/aerial trail world: a pure JAX renderer.

A scene (``sample_scene``) is a trail on flat ground with an optional branch, trees, a
palette and lighting. A pair (``sample_pairs``, ``iter_split``) is the ground robot's and
the aerial robot's view of one pose in a scene, with the exact label from the geometry.
"""

from jaxtrail.world.config import PRESETS, SPLITS, Preset, SplitSpec, WorldConfig, get_preset, validate
from jaxtrail.world.geometry import Camera, make_camera, project, ray_directions
from jaxtrail.world.pairs import (
    OUTPUT_KEYS,
    SWEEPABLE_KNOBS,
    Pose,
    default_config,
    iter_split,
    labels_from_alpha,
    pose_geometry,
    render_pair,
    render_pairs,
    sample_pairs,
    sample_pairs_over,
    sample_pose,
    split_size,
)
from jaxtrail.world.render import pair_cameras, render_view
from jaxtrail.world.scene import Scene, sample_scene

__all__ = [
    "Camera", "OUTPUT_KEYS", "PRESETS", "Pose", "Preset", "SPLITS", "Scene", "SplitSpec",
    "WorldConfig", "default_config", "get_preset", "iter_split", "labels_from_alpha", "make_camera", "pair_cameras",
    "pose_geometry", "project", "ray_directions", "render_pair", "render_pairs", "render_view",
    "SWEEPABLE_KNOBS", "sample_pairs", "sample_pairs_over", "sample_pose", "sample_scene", "split_size", "validate",
]
