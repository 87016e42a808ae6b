"""A straightforward NumPy rendering of one pair: the baseline for the JAX renderer.

It runs the very same shading code (``render.render_view`` with ``xp = numpy``), one pair
at a time, eagerly. ``experiments/bench_world.py`` times it against the jitted, vmapped
renderer, and the tests check that both give the same images.
"""

from __future__ import annotations

import numpy as np

from jaxtrail.labels import label_from_angle
from jaxtrail.world.config import WorldConfig
from jaxtrail.world.geometry import interpolate_polyline
from jaxtrail.world.pairs import _WINDOW_SEGMENTS, trail_window_start
from jaxtrail.world.render import pair_cameras, pair_occluders, render_view, to_uint8


def pose_geometry_numpy(scene, pose, config: WorldConfig):
    """NumPy twin of ``pairs.pose_geometry`` for one pose."""
    i = int(np.clip(np.floor(pose.s), 0, config.trail_segments - 1))
    trail_dir = scene.heading[i]
    normal = np.array([-np.sin(trail_dir), np.cos(trail_dir)], np.float32)
    position = interpolate_polyline(np, scene.centreline, np.float32(pose.s)) + pose.lateral * normal
    yaw = trail_dir + pose.yaw_offset
    target = interpolate_polyline(np, scene.centreline, np.float32(pose.s + config.lookahead_m))
    bearing = np.arctan2(target[1] - position[1], target[0] - position[0])
    alpha = np.mod(np.rad2deg(trail_dir + pose.aerial_yaw_offset - bearing) + 180.0, 360.0) - 180.0
    return position.astype(np.float32), np.float32(yaw), np.float32(alpha)


def render_pair_numpy(scene, pose, noise: np.ndarray, config: WorldConfig) -> dict:
    """Renders one pair with NumPy.

    Args:
      scene: a ``Scene`` of NumPy arrays (one location).
      pose: a ``Pose`` of NumPy scalars.
      noise: ``Float[Array, "2 h w 3"]`` standard normal noise (ground, aerial).
      config: the world config.

    Returns:
      dict with ``ground``, ``aerial`` (uint8 [h, w, 3]), ``alpha_deg``, ``label``,
      ``ground_trail_pixels`` (trail pixels in the ground image, see ``render_view``).
    """
    position, yaw, alpha = pose_geometry_numpy(scene, pose, config)
    start = int(np.asarray(trail_window_start(np.float32(pose.s), config)))
    scene = scene._replace(centreline=scene.centreline[start:start + _WINDOW_SEGMENTS + 1])
    aerial_yaw = np.float32(yaw + (pose.aerial_yaw_offset - pose.yaw_offset))
    ground_cam, aerial_cam = pair_cameras(np, position, yaw, np.float32(pose.aerial_height),
                                          np.float32(pose.aerial_back), config, aerial_yaw=aerial_yaw)
    occluders = pair_occluders(np, pose, ground_cam, aerial_cam).astype(np.float32)
    gain = np.asarray(pose.gain, np.float32)
    ground, trail_pixels = render_view(np, scene, ground_cam, noise[0], config, gain[0], occluders)
    aerial, _ = render_view(np, scene, aerial_cam, noise[1], config, gain[1], occluders)
    return {"ground": to_uint8(np, ground), "aerial": to_uint8(np, aerial), "alpha_deg": alpha,
            "label": int(label_from_angle(alpha, config.beta_deg)), "ground_trail_pixels": int(trail_pixels)}
