"""Hilly terrain: a height field of Gaussian hills, its ray intersection and the cameras on it.

Model. A terrain is ``hills``, a ``Float[Array, "H 4"]`` of rows ``(cx, cy, amplitude_m,
sigma_m)``; the ground's height at a world point is

    h(x, y) = sum_k a_k exp(-((x - cx_k)^2 + (y - cy_k)^2) / (2 sigma_k^2))

metres above the flat world's z = 0 plane (a negative amplitude is a hollow). A row of
amplitude 0 is no hill, so a fixed ``H`` can be padded and one compiled program serves
every terrain: ``hills`` is an ordinary traced array (``jit`` and ``vmap`` over it never
recompile for new values). Sigma is floored at 1 mm so that a padding row of zeros stays
finite. Every function takes the array module ``xp`` first (``numpy`` or ``jax.numpy``),
like the rest of ``jaxtrail.world``.

Ray intersection (``intersect_ground``). Along a unit ray ``o + t d`` the height above the
terrain is ``f(t) = o_z + t d_z - h(o_xy + t d_xy)``, positive at the camera (the origin
must lie above the terrain). The ray is marched at ``_MARCH_STEPS`` distances spaced
geometrically from ``_MARCH_FIRST_M`` to ``_MARCH_MAX_M`` (ratio about 1.23 per step: fine
near the camera, where a pixel covers centimetres of ground, coarse far off, where it
covers metres), all samples at once (one ``[P, N+1]`` array per hill, no loop). The first sample
with ``f <= 0`` and its predecessor bracket the hit, which ``_REFINE_STEPS`` steps of the
Illinois variant of false position (a secant that keeps the bracket and halves a
stagnant end's value) then refine. Measured against a dense float64 march refined by
bisection (``tests/test_world_terrain.py`` asserts 1 cm), on rays from ground- and
aerial-camera heights over hills of 3 m / sigma 35-45 m and 5 m / 15 m, half of them
grazing (within 6 deg of level), the hit lies at most 0.8 mm from the true first hit,
typically a few hundredths of a millimetre. Fewer steps cost accuracy on grazing rays:
on that set, 3 refinement steps leave 7 % of the rays over 1 cm off, and 24 march steps
let about 1 in 900 pass through a crest. Cost: 16 pairs at 48x48 over 2 hills render in about 1.25x
the flat world's time (XLA:CPU, 2 cores).

Two approximations: a ray that only grazes a crest between two samples (in and out of
the hill within one step) passes through it, and beyond ``_MARCH_MAX_M`` the ground is
the z = 0 plane (the hills' far field), so a flat terrain (amplitudes 0) hits exactly
where the flat renderer's plane does.

Cameras (``terrain_cameras``): the ground camera rides the terrain and pitches with the
slope along its heading; the aerial camera holds its height above the ground beneath
itself and is pitched so that the robot's ground point projects to
``config.aerial_robot_row``, as ``render.pair_cameras`` does on flat ground.

Rendering (``render.render_view(..., hills=...)``): the ground hit is
``intersect_ground``'s; a tree stands on the terrain at its centre (trunk from just below
``h(tree_xy)``, canopy raised by ``h(tree_xy)``); its canopy's shadow is the canopy centre
projected along the sun onto the level plane at ``h(tree_xy)`` rather than onto the
terrain (an approximation: on a slope the shadow lands off by about the slope times its
offset from the tree); occluders keep their world z; the sky is unchanged.
"""

from __future__ import annotations

import numpy as np

from jaxtrail.world.config import WorldConfig
from jaxtrail.world.geometry import Camera, make_camera

_INF = 1e9  # the renderer's "no hit" distance
_MARCH_STEPS = 32
_MARCH_FIRST_M = 0.5
_MARCH_MAX_M = 300.0
_REFINE_STEPS = 5
_MIN_SIGMA_M = 1e-3
# Sample distances along a ray: 0 (the camera) then geometric steps out to the max distance.
_MARCH_T = np.concatenate([[0.0], np.geomspace(_MARCH_FIRST_M, _MARCH_MAX_M, _MARCH_STEPS)]).astype(np.float32)


def check_hills(hills):
    """Raises ``ValueError`` naming ``hills`` unless it has shape ``[H, 4]``; returns it."""
    shape = getattr(hills, "shape", None)
    if shape is None or len(shape) != 2 or shape[1] != 4:
        raise ValueError(f"hills: expected an [H, 4] array of rows (cx, cy, amplitude_m, sigma_m), got shape {shape}")
    return hills


def _bumps(xp, hills, points):
    """Offsets ``dx``, ``dy`` from each hill's centre, its ``1 / sigma^2`` and each hill's
    height contribution, all ``[..., H]`` for ``points`` ``[..., 2]``."""
    check_hills(hills)
    if points.shape[-1] != 2:
        raise ValueError(f"points: expected [..., 2] world (x, y), got shape {points.shape}")
    lead = (1,) * (points.ndim - 1)
    cx, cy, amp = (hills[:, j].reshape(lead + (-1,)) for j in range(3))
    inv_s2 = (1.0 / xp.maximum(hills[:, 3], _MIN_SIGMA_M) ** 2).reshape(lead + (-1,))
    dx = points[..., 0:1] - cx
    dy = points[..., 1:2] - cy
    bump = amp * xp.exp(-0.5 * (dx * dx + dy * dy) * inv_s2)
    return dx, dy, inv_s2, bump


def height_at(xp, hills, points):
    """Terrain height (m) at world points ``points`` ``[..., 2]``: ``[...]``."""
    return xp.sum(_bumps(xp, hills, points)[3], axis=-1)


def gradient_at(xp, hills, points):
    """Terrain gradient ``(dh/dx, dh/dy)`` (m per m) at world points ``[..., 2]``: ``[..., 2]``."""
    dx, dy, inv_s2, bump = _bumps(xp, hills, points)
    return xp.stack([xp.sum(-bump * dx * inv_s2, axis=-1), xp.sum(-bump * dy * inv_s2, axis=-1)], axis=-1)


def intersect_ground(xp, hills, origin, dirs):
    """Distance along each unit ray to its first hit of the terrain (module docstring).

    Args:
      xp: ``jax.numpy`` or ``numpy``.
      hills: ``Float[Array, "H 4"]`` the terrain.
      origin: ``Float[Array, "3"]`` the rays' common origin, above the terrain.
      dirs: ``Float[Array, "p 3"]`` unit directions.

    Returns:
      ``Float[Array, "p"]``: metres to the hit; within ``_MARCH_MAX_M`` from the march,
      beyond it the z = 0 plane's distance, and ``_INF`` for a ray that never comes down.
    """
    check_hills(hills)
    if dirs.ndim != 2 or dirs.shape[-1] != 3:
        raise ValueError(f"dirs: expected [P, 3] unit directions, got shape {dirs.shape}")
    # Along the ray a hill's exponent is a quadratic in t: per hill and ray three
    # coefficients, then two multiply-adds and one exp per sample. The hills are summed
    # one after another (H is static and small): that keeps every array [P, n], which
    # XLA:CPU runs about twice as fast as a trailing hill axis of [P, n, H].
    dxy = dirs[:, 0:2]
    terms = []
    for k in range(hills.shape[0]):
        cx, cy, amp, sigma = hills[k, 0], hills[k, 1], hills[k, 2], hills[k, 3]
        g = -0.5 / xp.maximum(sigma, _MIN_SIGMA_M) ** 2
        ex, ey = origin[0] - cx, origin[1] - cy
        along = ex * dxy[:, 0:1] + ey * dxy[:, 1:2]  # [P, 1]
        terms.append((amp, g * (ex * ex + ey * ey), 2.0 * g * along, g * xp.sum(dxy * dxy, axis=-1, keepdims=True)))

    def above(s):  # height (m) above the terrain at distances s [P, n]
        f = origin[2] + s * dirs[:, 2:3]
        for amp, c0, c1, c2 in terms:
            f = f - amp * xp.exp(c0 + s * (c1 + s * c2))
        return f

    t = xp.asarray(_MARCH_T)
    f = above(t[None, :])  # [P, N+1]
    below = f[:, 1:] <= 0.0
    hit = xp.any(below, axis=-1)
    i = xp.argmax(below, axis=-1)[:, None]  # first sample under the terrain is i + 1
    a, b = t[i], t[i + 1]  # [P, 1]
    fa = xp.take_along_axis(f, i, axis=-1)
    # A ray that misses gets the bracket (0, first step) with a root inside, so that its
    # (discarded) refinement stays finite.
    fb = xp.where(hit[:, None], xp.take_along_axis(f, i + 1, axis=-1), -fa)
    side = xp.zeros_like(fa)  # +1: a moved last, -1: b moved last (Illinois)
    c = b
    for _ in range(_REFINE_STEPS):
        c = (a * fb - b * fa) / xp.minimum(fb - fa, -1e-20)  # fa > 0 >= fb
        fc = above(c)
        up = fc > 0.0
        fb = xp.where(up & (side > 0), 0.5 * fb, fb)
        fa = xp.where(~up & (side < 0), 0.5 * fa, fa)
        a, fa = xp.where(up, c, a), xp.where(up, fc, fa)
        b, fb = xp.where(up, b, c), xp.where(up, fb, fc)
        side = xp.where(up, 1.0, -1.0)
    dz = dirs[:, 2]
    far = xp.where(dz < -1e-4, xp.maximum(-origin[2] / xp.minimum(dz, -1e-4), _MARCH_MAX_M), _INF)
    return xp.where(hit, c[:, 0], far)


def terrain_cameras(xp, hills, ground_xy, yaw, aerial_xy, aerial_yaw, aerial_height,
                    config: WorldConfig) -> tuple[Camera, Camera]:
    """The ground and aerial cameras of one pair on a terrain.

    The ground camera sits ``config.ground_height`` over the terrain at ``ground_xy``
    facing ``yaw``, pitched down ``config.ground_pitch_deg`` less the slope angle of the
    terrain along its heading: uphill it looks up with the ground, downhill down. The
    aerial camera at ``aerial_xy`` holds ``aerial_height`` metres over the ground beneath
    itself, faces ``aerial_yaw``, and is pitched so that the robot's ground point (on the
    terrain) projects onto the row ``config.aerial_robot_row``: the pitch is that of the
    line from the drone down to the robot's ground point (horizontal distance along the
    drone's heading, vertical drop) less the row's angle below the optical axis, as in
    ``render.pair_cameras``, which this equals on flat ground with the drone
    ``aerial_back`` behind the robot facing ``yaw``.

    Returns ``(ground, aerial)`` ``Camera``s.
    """
    check_hills(hills)
    height, width = config.image_size
    ground_z = height_at(xp, hills, ground_xy)
    heading = xp.stack([xp.cos(yaw), xp.sin(yaw)])
    slope = xp.sum(gradient_at(xp, hills, ground_xy) * heading)  # dh per metre along the heading
    ground_origin = xp.stack([ground_xy[0], ground_xy[1], ground_z + config.ground_height])
    ground_pitch = np.deg2rad(config.ground_pitch_deg) - xp.arctan(slope)
    ground = make_camera(xp, ground_origin, yaw, ground_pitch, np.deg2rad(config.ground_hfov_deg), height, width)

    aerial_z = height_at(xp, hills, aerial_xy) + aerial_height
    aerial_origin = xp.stack([aerial_xy[0], aerial_xy[1], aerial_z])
    along = xp.sum((ground_xy - aerial_xy) * xp.stack([xp.cos(aerial_yaw), xp.sin(aerial_yaw)]))
    tan_half_h = np.tan(np.deg2rad(config.aerial_hfov_deg) / 2.0) * height / width
    row_ndc = 2.0 * config.aerial_robot_row - 1.0  # distance below the centre, in NDC
    below_axis = np.arctan(row_ndc * tan_half_h)
    pitch = xp.arctan2(aerial_z - ground_z, along) - below_axis
    aerial = make_camera(xp, aerial_origin, aerial_yaw, pitch, np.deg2rad(config.aerial_hfov_deg), height, width)
    return ground, aerial
