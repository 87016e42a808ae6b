"""Courses: a trail's centreline on the ground plane, resampled to 1 m segments.

The papers' field tests (docs/METHOD.md, control and platform) as fixed, documented
centrelines, built from legs (length, heading) joined by circular arcs:

* ``straight100``: 100 m straight along +x.
* ``zigzag300``: 300 m, five legs of 61 m alternating between +30 and -30 degrees of heading,
  hence four turns of 60 degrees, each an arc of radius 8 m.
* ``zigzag500``: 500 m, seven legs of 72 m alternating between +25 and -25 degrees (six turns
  of 50 degrees, radius 10 m) over hilly terrain: two Gaussian hills, 3 m high, centred on
  the centreline at 140 m (sigma 35 m) and 360 m (sigma 45 m) of the course. ``hills``
  holds them as the renderer's terrain (:mod:`jaxtrail.world.terrain`), ``heights`` the
  ground's height at each vertex; the robot's kinematics stay in the ground plane (a slope
  of at most 3 degrees changes a metre's travel by 0.1%).

``random_course(key, length_m)`` draws a smooth centreline (heading a random walk with a
bounded curvature) from a seed. Width: ``width_m`` (2 m by default, inside the synthetic
world's 1.2 to 3 m trails).

``course_key(key, course)`` is the course's own key under a run's key (its scenery and its
episodes are drawn from it), fixed by the course alone: a named course folds in its index
in ``COURSES``, any other its name and centreline, never its place among the courses
driven with it (docs/METHOD.md, control and platform).
"""

from __future__ import annotations

import math
import zlib
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxtrail import specs
from jaxtrail.world import terrain


class Course(NamedTuple):
    """A centreline of 1 m segments.

    Attributes:
      name: the course's name.
      vertices: ``Float[Array, "S+1 2"]`` the centreline, one vertex per metre from the start.
      heights: ``Float[Array, "S+1"]`` the ground's height at each vertex (0: flat).
      width_m: the trail's width.
      hills: ``Float[Array, "H 4"]`` the terrain, Gaussian hills ``(x, y, height, sigma)``
        (``H = 0``: flat).
    """

    name: str
    vertices: jax.Array
    heights: jax.Array
    width_m: float
    hills: jax.Array = np.zeros((0, 4), np.float32)

    @property
    def length_m(self) -> int:
        return int(self.vertices.shape[0]) - 1

    @property
    def hilly(self) -> bool:
        """Whether any hill of its terrain has a height (else the flat renderer serves)."""
        return bool(np.any(np.asarray(self.hills).reshape(-1, 4)[:, 2] != 0))


def _resample(points: np.ndarray, step: float = 1.0) -> np.ndarray:
    """Points every ``step`` metres of arclength along a dense polyline."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    targets = np.arange(0.0, s[-1] + 1e-9, step)
    return np.stack([np.interp(targets, s, points[:, 0]), np.interp(targets, s, points[:, 1])], axis=1)


def _legs(legs, radius: float) -> np.ndarray:
    """A dense polyline of straight legs ``[(length, heading_deg), ...]`` joined by circular arcs
    of ``radius`` (each arc replaces the two tangent lengths at its corner)."""
    heading = math.radians(legs[0][1])
    position = np.zeros(2)
    points = [position.copy()]
    for i, (length, _) in enumerate(legs):
        tangent = lambda j: radius * math.tan(abs(math.radians(legs[j + 1][1]) - math.radians(legs[j][1])) / 2)
        straight = length - (tangent(i - 1) if i > 0 else 0.0) - (tangent(i) if i + 1 < len(legs) else 0.0)
        if straight < 0:
            raise ValueError(f"course legs: leg {i} ({length} m) is shorter than its arcs")
        direction = np.array([math.cos(heading), math.sin(heading)])
        for t in np.linspace(0.0, straight, max(int(straight * 4), 2))[1:]:
            points.append(position + direction * t)
        position = position + direction * straight
        if i + 1 < len(legs):
            target = math.radians(legs[i + 1][1])
            sign = 1.0 if target > heading else -1.0  # +1: a left (counter-clockwise) turn
            left = lambda angle: np.array([-math.sin(angle), math.cos(angle)])
            centre = position + radius * sign * left(heading)
            for a in np.linspace(0.0, abs(target - heading), 24)[1:]:
                points.append(centre - radius * sign * left(heading + sign * a))
            position, heading = points[-1], target
    return np.asarray(points)


def _named(name: str) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices, hills)`` of a named course."""
    flat = np.zeros((0, 4))
    if name == "straight100":
        return _resample(np.array([[0.0, 0.0], [100.0, 0.0]])), flat
    if name == "zigzag300":
        legs = [(61.0, 30.0 if i % 2 == 0 else -30.0) for i in range(5)]
        return _resample(_legs(legs, radius=8.0))[:301], flat
    if name == "zigzag500":
        legs = [(72.0, 25.0 if i % 2 == 0 else -25.0) for i in range(7)]
        vertices = _resample(_legs(legs, radius=10.0))[:501]
        hills = np.array([[*vertices[140], 3.0, 35.0], [*vertices[360], 3.0, 45.0]])
        return vertices, hills
    raise ValueError(f"course: unknown course {name!r}; choose one of {sorted(COURSES)} or random_course()")


COURSES = specs.COURSES  # the names live in jaxtrail.specs, where configs check them without JAX


def course(name: str, width_m: float = 2.0) -> Course:
    """A named course (see the module docstring)."""
    if not (isinstance(width_m, (int, float)) and width_m > 0):
        raise ValueError(f"width_m: must be a positive number of metres, got {width_m!r}")
    vertices, hills = _named(name)
    heights = terrain.height_at(np, hills, vertices)
    return Course(name, jnp.asarray(vertices, jnp.float32), jnp.asarray(heights, jnp.float32), float(width_m),
                  jnp.asarray(hills, jnp.float32))


def random_course(key, length_m: int = 200, *, max_curvature: float = 0.05, width_m: float = 2.0) -> Course:
    """A smooth random centreline: the heading changes by at most ``max_curvature`` rad per metre."""
    if int(length_m) != length_m or length_m < 10:
        raise ValueError(f"length_m: must be an integer >= 10, got {length_m!r}")
    turns = np.asarray(jax.random.uniform(key, (int(length_m),), minval=-1.0, maxval=1.0))
    curvature = np.convolve(turns, np.ones(15) / 15, mode="same") * max_curvature * 3
    heading = np.cumsum(np.clip(curvature, -max_curvature, max_curvature))
    steps = np.stack([np.cos(heading), np.sin(heading)], axis=1)
    vertices = np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)], axis=0)
    return Course("random", jnp.asarray(vertices, jnp.float32), jnp.zeros(len(vertices), jnp.float32), float(width_m))


def course_key(key, course: Course):
    """``course``'s own key under ``key`` (see the module docstring): ``fold_in(key, i)``
    for the named course ``COURSES[i]`` (so the default three keep the keys of their places
    in ``COURSES``), else ``key`` folded with ``len(COURSES)`` and then a CRC-32 of the
    name, the width and the vertices (float32 bytes)."""
    if course.name in COURSES:
        return jax.random.fold_in(key, COURSES.index(course.name))
    data = course.name.encode() + np.float32(course.width_m).tobytes() + np.asarray(course.vertices, np.float32).tobytes()
    return jax.random.fold_in(jax.random.fold_in(key, len(COURSES)), zlib.crc32(data) & 0x7FFFFFFF)


__all__ = ["COURSES", "Course", "course", "course_key", "random_course"]
