"""Scenery along a course, and the two robots' camera views of it.

A course's scenery is one :class:`jaxtrail.world.Scene` whose trail is the whole course
(its vertices, 1 m apart, and its width) with no branch, and whose palette, lighting and
texture seed come from :func:`jaxtrail.world.sample_scene` of the scenery's key, so a
course looks like one location of the synthetic world. The forest is the world's:
``tree_density`` trees per square metre, uniform over every point within
``forest_margin_m`` of the centreline (a corridor, wide enough that the renderer's
``trees_per_camera`` nearest trees always lie inside it), trunk sizes and canopies drawn
from the same ranges, none on the trail.

Rendering a decision (:func:`render_views`) windows the scene around the robot, as the
data splits' renders do (the trail's 40 m around its arclength; the nearest trees are
picked by the renderer), and draws each camera's own exposure gain and the close
occluders (a bush before the ground camera, foliage by the drone's lens) per decision,
as for the splits' pairs (:func:`jaxtrail.world.sample_pose`), so the classifiers see the
conditions of their test split.

Cameras: the ground camera rides the robot at ``ground_height``, pitched
``ground_pitch_deg``; the aerial camera flies at the drone's pose and height, facing its
yaw, pitched so that the ground robot's point projects onto the row
``aerial_robot_row`` when the drone is on its station (as the data's pairs).
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxtrail.drive.courses import Course
from jaxtrail.world import terrain
from jaxtrail.world.config import WorldConfig, validate
from jaxtrail.world.geometry import polyline_distance
from jaxtrail.world.pairs import sample_pose
from jaxtrail.world.render import pair_occluders, render_view, to_uint8
from jaxtrail.world.scene import Scene, sample_scene

_WINDOW_BEHIND = 10  # trail metres drawn behind the robot (as the data splits' renders)
_WINDOW_SEGMENTS = 40  # trail metres drawn in all


class Scenery(NamedTuple):
    """A course's world: ``scene`` (its trail is the course, padded past the end with a
    straight extension), ``hills`` ``[H, 4]`` (the terrain, :mod:`jaxtrail.world.terrain`)
    and the course's ``length_m`` []."""

    scene: Scene
    hills: jax.Array
    length_m: jax.Array


def _pad_vertices(vertices: np.ndarray, count: int) -> np.ndarray:
    """The polyline continued straight, 1 m at a time, to ``count`` vertices."""
    extra = count - vertices.shape[0]
    if extra <= 0:
        return vertices
    direction = vertices[-1] - vertices[-2]
    direction = direction / max(np.linalg.norm(direction), 1e-9)
    steps = np.arange(1, extra + 1, dtype=np.float64)[:, None] * direction[None, :]
    return np.concatenate([vertices, vertices[-1][None] + steps], axis=0)


def course_scenery(key, course: Course, config: WorldConfig, *, vertices: int | None = None,
                   trees: int | None = None) -> Scenery:
    """The scenery of ``course`` (see the module docstring), built on the host once.

    Args:
      key: its seed: palette, lighting, textures and the forest.
      course: the course.
      config: the world whose look and forest it takes.
      vertices, trees: pad the trail and the forest to these counts (``None``: as needed),
        so that sceneries of several courses share one compiled episode.

    Raises:
      ValueError: a pad smaller than the course needs, naming it.
    """
    config = validate(config)
    k_look, k_trees = jax.random.split(key)
    look = sample_scene(k_look, config)
    line = np.asarray(course.vertices, np.float64)
    count = vertices or line.shape[0] + _WINDOW_SEGMENTS
    if count < line.shape[0] + _WINDOW_SEGMENTS:
        raise ValueError(f"vertices: the course needs at least {line.shape[0] + _WINDOW_SEGMENTS}, got {count}")
    padded = _pad_vertices(line, count)
    margin = config.forest_margin_m
    lo, hi = line.min(axis=0) - margin, line.max(axis=0) + margin
    n_box = int(math.ceil(config.tree_density * float(np.prod(hi - lo))))
    u = np.asarray(jax.random.uniform(k_trees, (n_box, 5)), np.float64)
    xy = lo + (hi - lo) * u[:, :2]
    trunk_radius = 0.12 + (0.35 - 0.12) * u[:, 2]
    base_lo, base_hi = config.canopy_base_range
    radius_lo, radius_hi = config.canopy_radius_range
    distance = np.concatenate([polyline_distance(np, xy[i:i + 4096], line) for i in range(0, n_box, 4096)])
    keep = (distance <= margin) & (distance > course.width_m / 2 + trunk_radius + 0.3)
    n_keep = int(keep.sum())
    total = trees or n_keep
    if total < n_keep:
        raise ValueError(f"trees: the course's forest has {n_keep} trees, got a pad of {total}")
    pad = lambda a, fill: np.concatenate([a[keep], np.full((total - n_keep,) + a.shape[1:], fill)]).astype(np.float32)
    heading = np.arctan2(np.diff(padded[:, 1]), np.diff(padded[:, 0]))
    scene = look._replace(
        centreline=jnp.asarray(padded, jnp.float32),
        heading=jnp.asarray(heading, jnp.float32),
        half_width=jnp.float32(course.width_m / 2),
        branch=jnp.zeros_like(look.branch) + jnp.asarray(line[0], jnp.float32)[None, :],
        branch_on=jnp.bool_(False),
        tree_xy=jnp.asarray(pad(xy, 0.0)),
        trunk_radius=jnp.asarray(pad(trunk_radius, 0.2)),
        trunk_height=jnp.asarray(pad(base_lo + (base_hi - base_lo) * u[:, 3], base_lo)),
        canopy_radius=jnp.asarray(pad(radius_lo + (radius_hi - radius_lo) * u[:, 4], radius_lo)),
        tree_on=jnp.asarray(np.arange(total) < n_keep),
    )
    return Scenery(scene, jnp.asarray(course.hills, jnp.float32), jnp.float32(course.length_m))


def pad_hills(hills, count: int) -> jax.Array:
    """``hills`` ``[H, 4]`` padded with zero-height hills (sigma 1 m) to ``count`` rows."""
    hills = jnp.asarray(hills, jnp.float32).reshape(-1, 4)
    if count < hills.shape[0]:
        raise ValueError(f"hills: {hills.shape[0]} hills do not fit a pad of {count}")
    pad = jnp.tile(jnp.asarray([[0.0, 0.0, 0.0, 1.0]], jnp.float32), (count - hills.shape[0], 1))
    return jnp.concatenate([hills, pad], axis=0)


def sceneries(key, courses: Sequence[Course], config: WorldConfig, hills: int | None = None) -> list[Scenery]:
    """One scenery per course (keys folded from ``key`` by position), padded to common
    shapes (trail vertices, trees, hills) so that every course runs in one compiled episode."""
    courses = list(courses)
    if not courses:
        raise ValueError("courses: need at least one course")
    keys = [jax.random.fold_in(key, i) for i in range(len(courses))]
    first = [course_scenery(k, c, config) for k, c in zip(keys, courses)]
    n_vertices = max(int(s.scene.centreline.shape[0]) for s in first)
    n_trees = max(int(s.scene.tree_xy.shape[0]) for s in first)
    n_hills = hills or max(int(c.hills.shape[0]) for c in courses)
    out = []
    for k, c in zip(keys, courses):
        scenery = course_scenery(k, c, config, vertices=n_vertices, trees=n_trees)
        out.append(scenery._replace(hills=pad_hills(scenery.hills, n_hills)))
    return out


def window(scene: Scene, s) -> Scene:
    """The scene with only the trail's 40 m around arclength ``s``."""
    n = scene.centreline.shape[0]
    start = jnp.clip(jnp.floor(s).astype(jnp.int32) - _WINDOW_BEHIND, 0, n - 1 - _WINDOW_SEGMENTS)
    return scene._replace(centreline=jax.lax.dynamic_slice_in_dim(scene.centreline, start, _WINDOW_SEGMENTS + 1))


def render_views(scenery: Scenery, robot_xy, robot_yaw, drone_xy, drone_yaw, drone_height, s, key,
                 config: WorldConfig, *, flat: bool = False):
    """Both cameras' images of one decision: ``UInt8[Array, "2 H W 3"]`` (ground, aerial).

    ``s`` is the robot's arclength (the trail window's centre), ``drone_height`` the
    drone's height above the ground beneath it. ``flat`` (static): the terrain is known to
    be flat (all hills of zero height), and the flat renderer runs.
    """
    height, width = config.image_size
    k_pose, k_noise = jax.random.split(key)
    scene = window(scenery.scene, s)
    nuisance = sample_pose(k_pose, scene, config, False, 1.0)
    hills = None if flat else scenery.hills
    flat_ground = jnp.zeros((0, 4), jnp.float32)
    ground, aerial = terrain.terrain_cameras(jnp, flat_ground if flat else hills, robot_xy, robot_yaw, drone_xy,
                                             drone_yaw, drone_height, config)
    occluders = pair_occluders(jnp, nuisance, ground, aerial)
    if hills is not None:  # occluders rest on the terrain
        lift = jnp.stack([terrain.height_at(jnp, hills, occluders[0, :2]), jnp.float32(0.0)])
        occluders = occluders.at[:, 2].add(lift)
    cameras = jax.tree.map(lambda g, a: jnp.stack([g, a]), ground, aerial)
    noise = jax.random.normal(k_noise, (2, height, width, 3))
    render = lambda camera, n, gain: render_view(jnp, scene, camera, n, config, gain, occluders, hills=hills)[0]
    rgb = jax.vmap(render)(cameras, noise, nuisance.gain)
    return to_uint8(jnp, rgb)


__all__ = ["Scenery", "course_scenery", "pad_hills", "render_views", "sceneries", "window"]
