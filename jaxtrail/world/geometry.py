"""Plane geometry of trails and pinhole cameras, for NumPy and jax.numpy alike.

World frame: x, y on the flat ground, z up; yaw is counter-clockwise from +x. A camera
has an ``origin`` [3], unit ``forward``, ``right`` and ``up`` vectors [3], and the
tangents of its half fields of view.
"""

from __future__ import annotations

from typing import NamedTuple


class Camera(NamedTuple):
    origin: object  # [3]
    forward: object  # [3]
    right: object  # [3]
    up: object  # [3]
    tan_half_w: object  # []
    tan_half_h: object  # []


def polyline_distance(xp, points, vertices):
    """Distance from each point to a polyline.

    Args:
      points: ``Float[Array, "p 2"]`` query points.
      vertices: ``Float[Array, "s+1 2"]`` polyline vertices.

    Returns:
      ``Float[Array, "p"]`` Euclidean distance to the nearest segment.
    """
    a = vertices[:-1]
    ab = vertices[1:] - a
    ab_len2 = xp.maximum(xp.sum(ab * ab, axis=-1), 1e-12)
    px = points[:, 0:1] - a[None, :, 0]
    py = points[:, 1:2] - a[None, :, 1]
    t = xp.clip((px * ab[None, :, 0] + py * ab[None, :, 1]) / ab_len2[None, :], 0.0, 1.0)
    dx = px - t * ab[None, :, 0]
    dy = py - t * ab[None, :, 1]
    return xp.sqrt(xp.min(dx * dx + dy * dy, axis=-1))


def polyline_distance_xy(xp, x, y, vertices):
    """``polyline_distance`` of points given as coordinate arrays ``x``, ``y`` (any one
    shape), one segment after another (the segment count is static).

    The same distance, up to float rounding, but every array is the shape of ``x``: no
    ``[p, s]`` array and no reduction over its short trailing axis, which XLA:CPU runs
    about 50x slower than this loop's one elementwise pass (the renderer's trail distance,
    docs/PERF.md). The loop is unrolled: meant for the few dozen segments of a trail
    window, not for long polylines.

    Returns:
      The Euclidean distance to the nearest segment, shaped like ``x``.
    """
    ax, ay = vertices[:-1, 0], vertices[:-1, 1]
    abx, aby = vertices[1:, 0] - ax, vertices[1:, 1] - ay
    inv_len2 = 1.0 / xp.maximum(abx * abx + aby * aby, 1e-12)
    best = None
    for s in range(vertices.shape[0] - 1):
        px = x - ax[s]
        py = y - ay[s]
        t = xp.clip((px * abx[s] + py * aby[s]) * inv_len2[s], 0.0, 1.0)
        dx = px - t * abx[s]
        dy = py - t * aby[s]
        d2 = dx * dx + dy * dy
        best = d2 if best is None else xp.minimum(best, d2)
    return xp.sqrt(best)


def interpolate_polyline(xp, vertices, s):
    """Point at arclength ``s`` along a polyline whose segments are 1 m long."""
    n_segments = vertices.shape[0] - 1
    i = xp.clip(xp.floor(s), 0, n_segments - 1).astype(xp.int32)
    frac = xp.clip(s - i, 0.0, 1.0)[..., None]
    return vertices[i] * (1.0 - frac) + vertices[i + 1] * frac


def make_camera(xp, origin, yaw, pitch_down, hfov_rad, height: int, width: int) -> Camera:
    """A pinhole camera at ``origin`` facing ``yaw``, pitched ``pitch_down`` radians."""
    cp, sp = xp.cos(pitch_down), xp.sin(pitch_down)
    cy, sy = xp.cos(yaw), xp.sin(yaw)
    zero = xp.zeros_like(cy)
    forward = xp.stack([cy * cp, sy * cp, -sp])
    right = xp.stack([sy, -cy, zero])
    up = xp.stack([cy * sp, sy * sp, cp])  # right x forward
    tan_half_w = xp.tan(hfov_rad / 2.0)
    tan_half_h = tan_half_w * (height / width)
    return Camera(origin, forward, right, up, tan_half_w, tan_half_h)


def ray_directions(xp, camera: Camera, height: int, width: int):
    """Unit ray directions through the pixel centres, row-major: ``[height*width, 3]``."""
    cols = (xp.arange(width, dtype=xp.float32) + 0.5) / width * 2.0 - 1.0
    rows = 1.0 - (xp.arange(height, dtype=xp.float32) + 0.5) / height * 2.0
    x = xp.tile(cols[None, :], (height, 1)).reshape(-1, 1) * camera.tan_half_w
    y = xp.tile(rows[:, None], (1, width)).reshape(-1, 1) * camera.tan_half_h
    d = camera.forward[None, :] + x * camera.right[None, :] + y * camera.up[None, :]
    # The squared norm written out: XLA:CPU's reduction over a trailing axis of 3 is slow.
    norm2 = d[:, 0:1] * d[:, 0:1] + d[:, 1:2] * d[:, 1:2] + d[:, 2:3] * d[:, 2:3]
    return d / xp.sqrt(norm2)


def project(xp, camera: Camera, point, height: int, width: int):
    """Pixel (row, col) of a world point, and its depth along the optical axis."""
    v = point - camera.origin
    depth = xp.sum(v * camera.forward)
    x = xp.sum(v * camera.right) / (depth * camera.tan_half_w)
    y = xp.sum(v * camera.up) / (depth * camera.tan_half_h)
    col = (x + 1.0) / 2.0 * width
    row = (1.0 - y) / 2.0 * height
    return row, col, depth
