"""Scenery along a course, and the two robots' camera views of it.

A course's scenery is one :class:`jaxtrail.world.Scene` whose trail is the whole course
(its vertices, 1 m apart, and its width) with no branch, and whose palette, lighting and
texture seed come from :func:`jaxtrail.world.sample_scene` of the scenery's key, so a
course looks like one location of the synthetic world. The forest is the world's:
``tree_density`` trees per square metre, uniform over every point within
``forest_margin_m`` of the centreline (a corridor, wide enough that the renderer's
``trees_per_camera`` nearest trees always lie inside it), trunk sizes and canopies drawn
from the same ranges, none on the trail.

Several courses driven in one call (:func:`sceneries`) each get the scenery of their own
key (:func:`jaxtrail.drive.courses.course_key`, not their place in the call) and are padded
to common shapes (:func:`pad`: the trail continued straight, absent trees, zero-height
hills), which changes nothing a camera or the robot's geometry sees: a course's scenery,
and so its episodes, are the same whichever courses are driven with it (docs/METHOD.md,
control and platform).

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

from jaxtrail.drive.courses import Course, course_key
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


#: The world's scene sampler compiled once per config: called op by op it compiled every
#: operation on its own (5.2 s on its first call against 1.0 s jitted, on 2 cores; the same bits).
_sample_scene = jax.jit(sample_scene, static_argnums=1)


def course_scenery(key, course: Course, config: WorldConfig) -> Scenery:
    """The scenery of ``course`` (see the module docstring), built on the host once; its
    trail continues straight past the end for the renderer's window (:func:`pad` makes
    several courses' sceneries the same shapes)."""
    config = validate(config)
    k_look, k_trees = jax.random.split(key)
    look = _sample_scene(k_look, config)
    line = np.asarray(course.vertices, np.float64)
    padded = _pad_vertices(line, line.shape[0] + _WINDOW_SEGMENTS)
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
    kept = lambda a: jnp.asarray(a[keep], jnp.float32)
    heading = np.arctan2(np.diff(padded[:, 1]), np.diff(padded[:, 0]))
    scene = look._replace(
        centreline=jnp.asarray(padded, jnp.float32),
        heading=jnp.asarray(heading, jnp.float32),
        half_width=jnp.float32(course.width_m / 2),
        branch=jnp.zeros_like(look.branch) + jnp.asarray(line[0], jnp.float32)[None, :],
        branch_on=jnp.bool_(False),
        tree_xy=kept(xy),
        trunk_radius=kept(trunk_radius),
        trunk_height=kept(base_lo + (base_hi - base_lo) * u[:, 3]),
        canopy_radius=kept(radius_lo + (radius_hi - radius_lo) * u[:, 4]),
        tree_on=jnp.ones(int(keep.sum()), bool),
    )
    return Scenery(scene, jnp.asarray(course.hills, jnp.float32), jnp.float32(course.length_m))


def pad(scenery: Scenery, vertices: int, trees: int, hills: int) -> Scenery:
    """``scenery`` with its trail continued straight to ``vertices`` vertices, its forest
    padded with absent trees to ``trees`` and its terrain with zero-height hills to ``hills``
    (the rendering is unchanged), so that several courses share one compiled episode.

    Raises:
      ValueError: a count smaller than the scenery's, naming it.
    """
    scene = scenery.scene
    have = {"vertices": scene.centreline.shape[0], "trees": scene.tree_xy.shape[0], "hills": scenery.hills.shape[0]}
    for name, count in (("vertices", vertices), ("trees", trees), ("hills", hills)):
        if count < have[name]:
            raise ValueError(f"{name}: the scenery has {have[name]}, got a pad of {count}")
    line = _pad_vertices(np.asarray(scene.centreline, np.float64), vertices)
    # The existing segments keep their headings; only the extension's are new.
    added = np.arctan2(np.diff(line[have["vertices"] - 1:, 1]), np.diff(line[have["vertices"] - 1:, 0]))
    extra = trees - have["trees"]
    # Absent trees (tree_on False, which the renderer masks) copy the first tree's sizes.
    first = lambda a: a[:1] if a.shape[0] else jnp.zeros((1,) + a.shape[1:], a.dtype)
    more = lambda a: jnp.concatenate([a, jnp.repeat(first(a), extra, axis=0)])
    scene = scene._replace(
        centreline=jnp.concatenate([scene.centreline, jnp.asarray(line[have["vertices"]:], jnp.float32)]),
        heading=jnp.concatenate([scene.heading, jnp.asarray(added, jnp.float32)]),
        tree_xy=more(scene.tree_xy), trunk_radius=more(scene.trunk_radius), trunk_height=more(scene.trunk_height),
        canopy_radius=more(scene.canopy_radius),
        tree_on=jnp.concatenate([scene.tree_on, jnp.zeros(extra, bool)]))
    return scenery._replace(scene=scene, hills=pad_hills(scenery.hills, hills))


def pad_hills(hills, count: int) -> jax.Array:
    """``hills`` ``[H, 4]`` padded with zero-height hills (sigma 1 m) to ``count`` rows."""
    hills = jnp.asarray(hills, jnp.float32).reshape(-1, 4)
    if count < hills.shape[0]:
        raise ValueError(f"hills: {hills.shape[0]} hills do not fit a pad of {count}")
    pad = jnp.tile(jnp.asarray([[0.0, 0.0, 0.0, 1.0]], jnp.float32), (count - hills.shape[0], 1))
    return jnp.concatenate([hills, pad], axis=0)


def sceneries(key, courses: Sequence[Course], config: WorldConfig, hills: int | None = None) -> list[Scenery]:
    """One scenery per course, each from the course's own key
    (:func:`jaxtrail.drive.courses.course_key` of ``key``, whatever its place in
    ``courses``), padded to common shapes (trail vertices, trees, hills: :func:`pad`) so
    that every course runs in one compiled episode per renderer."""
    courses = list(courses)
    if not courses:
        raise ValueError("courses: need at least one course")
    built = [course_scenery(course_key(key, c), c, config) for c in courses]
    n_vertices = max(int(s.scene.centreline.shape[0]) for s in built)
    n_trees = max(int(s.scene.tree_xy.shape[0]) for s in built)
    n_hills = hills or max(int(s.hills.shape[0]) for s in built)
    return [pad(s, n_vertices, n_trees, n_hills) for s in built]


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


__all__ = ["Scenery", "course_scenery", "pad", "pad_hills", "render_views", "sceneries", "window"]
