"""The ray-cast renderer: one camera view of a scene, for jax.numpy and NumPy alike.

Per pixel: the nearest of the ground plane, the trees' trunks (vertical cylinders) and
canopies (spheres), or the sky. Ground colour comes from the trail's distance field and
world-space noise; the trees' canopies cast shadows along the sun direction, and
dappled shadow (``shadow_density``) covers part of the rest. Lighting, haze and sensor
noise are applied last. The jitted renderer (``jaxtrail.world.pairs``) calls these with
``xp = jax.numpy`` under ``vmap``; ``experiments/bench_world.py`` calls them with NumPy
one pair at a time as the baseline.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jaxtrail.world.config import WorldConfig
from jaxtrail.world.geometry import Camera, make_camera, polyline_distance_xy, ray_directions
from jaxtrail.world.noise import fbm, smoothstep, value_noise
from jaxtrail.world.terrain import _INF, check_hills, height_at, intersect_ground

_TRUNK_SINK_M = 0.5  # trunks on a terrain reach this far below the ground at their centre
_SOFT_EDGE_M = 0.12


def _nearest_trees(xp, scene, camera: Camera, k: int):
    """Indices of the ``k`` active trees nearest to a point 8 m in front of the camera."""
    focus = camera.origin[:2] + 8.0 * camera.forward[:2]
    d2 = xp.sum((scene.tree_xy - focus[None, :]) ** 2, axis=-1) + xp.where(scene.tree_on, 0.0, _INF)
    if xp is np:
        return np.argsort(d2, kind="stable")[:k]
    import jax

    return jax.lax.top_k(-d2, k)[1]


def _tree_shadow(xp, gx, gy, shadow_x, shadow_y, radius, on, ragged):
    """1.0 where a ground point lies in some tree's canopy shadow, else 0.0: the shadow
    discs (centres ``shadow_x``, ``shadow_y``, radii ``radius``, ``on`` [T]) one after
    another, each disc's radius scaled by the point's ``ragged`` noise."""
    inside = None
    for k in range(shadow_x.shape[0]):  # static, small (trees_per_camera): unrolled
        dx = gx - shadow_x[k]
        dy = gy - shadow_y[k]
        r = radius[k] * ragged
        in_k = (dx * dx + dy * dy < r * r) & on[k]
        inside = in_k if inside is None else inside | in_k
    return inside.astype(xp.float32)


def ground_colour(xp, scene, gx, gy, config: WorldConfig, trees=None):
    """Lit ground colour at world points ``gx``, ``gy`` [P] and the trail weight [P].

    ``trees`` optionally restricts the canopy shadows to those tree indices (the
    renderer passes the trees nearest the camera's view, which cast the visible shadows;
    ``None``, every tree of the scene, one after another). On a terrain
    (``render_view``'s ``hills``) a tree stands at the terrain's height
    ``h`` at its centre, and its canopy's shadow is the canopy centre projected along the
    sun onto the level plane z = h, not onto the terrain itself: the same ground offset
    as on flat ground, an approximation that shifts a shadow on a slope by the slope
    times that offset.

    Every per-point array is [P] (the trail's segments and the shadowing trees are loops,
    not a trailing axis: docs/PERF.md, the renderer).
    """
    seed = scene.seed
    edge_jitter = (fbm(xp, seed + np.uint32(3), gx * 1.3, gy * 1.3, octaves=2) - 0.5) * 0.7
    d_main = polyline_distance_xy(xp, gx, gy, scene.centreline)
    trail = xp.clip((scene.half_width * (1.0 + edge_jitter) - d_main) / _SOFT_EDGE_M + 0.5, 0.0, 1.0)
    d_branch = polyline_distance_xy(xp, gx, gy, scene.branch)
    branch = xp.clip((scene.branch_half_width * (1.0 + edge_jitter) - d_branch) / _SOFT_EDGE_M + 0.5, 0.0, 1.0)
    trail = xp.maximum(trail, xp.where(scene.branch_on, branch, 0.0))

    patches = fbm(xp, seed + np.uint32(5), gx * 0.4, gy * 0.4)
    speckle = value_noise(xp, seed + np.uint32(6), gx * 6.0, gy * 6.0)
    dryness = smoothstep(xp, 0.45, 0.7, patches)[:, None]
    grass = (scene.grass_rgb[None, :] + (scene.dry_rgb - scene.grass_rgb)[None, :] * dryness) * (0.8 + 0.35 * speckle)[:, None]
    grain = fbm(xp, seed + np.uint32(7), gx * 2.5, gy * 2.5)
    dirt = scene.dirt_rgb[None, :] * (0.85 + 0.3 * grain)[:, None]
    litter = smoothstep(xp, 0.78, 0.9, value_noise(xp, seed + np.uint32(8), gx * 4.0, gy * 4.0))
    dirt = dirt + (grass - dirt) * (0.6 * litter)[:, None]
    albedo = grass + (dirt - grass) * trail[:, None]

    # Canopy shadows: each canopy centre projected to the ground away from the sun.
    tree_xy, canopy_radius, tree_on = scene.tree_xy, scene.canopy_radius, scene.tree_on
    canopy_z = scene.trunk_height + canopy_radius
    if trees is not None:
        tree_xy, canopy_radius, tree_on, canopy_z = (v[trees] for v in (tree_xy, canopy_radius, tree_on, canopy_z))
    sun_z = xp.maximum(scene.sun_dir[2], 0.15)
    shadow_xy = tree_xy - canopy_z[:, None] * scene.sun_dir[None, :2] / sun_z
    ragged = 0.8 + 0.4 * value_noise(xp, seed + np.uint32(9), gx * 1.7, gy * 1.7)
    tree_shadow = _tree_shadow(xp, gx, gy, shadow_xy[:, 0], shadow_xy[:, 1], canopy_radius, tree_on, ragged)
    # Dappled light: about ``shadow_density`` of the ground under a noise threshold.
    cut = 0.5 + 0.5 * (0.5 - config.shadow_density)
    dapple = smoothstep(xp, cut - 0.03, cut + 0.03, fbm(xp, seed + np.uint32(10), gx * 0.35, gy * 0.35))
    shadow = xp.maximum(tree_shadow, dapple)
    light = (0.55 + 0.45 * scene.sun_dir[2]) * (1.0 - scene.shadow_strength * shadow)
    return albedo * light[:, None], trail


class _Hits(NamedTuple):
    """Per ray [P]: the distance to the nearest trunk hit and the Lambert term
    ``normal . sun`` there, and the same for the nearest canopy hit. A distance of at
    least ``_INF`` is no hit (its Lambert term is then meaningless but finite)."""

    t_trunk: object
    trunk_facing: object
    t_canopy: object
    canopy_facing: object


def _tree_hits(xp, o, dx, dy, dz, sun, c, r, floor, trunk_top, trunk_on, centre_z, big_r, on) -> _Hits:
    """The first trunk and the first canopy hit of rays from ``o`` along unit ``(dx, dy, dz)``
    [P], over the objects ``c`` [K, 2] (trunk axes and canopy centres' x, y), trunk radii
    ``r``, trunk spans ``floor`` (a scalar or [K]) to ``trunk_top``, canopy centres' z
    ``centre_z`` and radii ``big_r``, masks ``trunk_on`` and ``on`` [K]; ``sun`` [3] lights them.

    Two passes over the objects, one after another (K is static and small), so that every
    array stays [P] (docs/PERF.md, the renderer):

    1. the nearest hit of each kind: the near root ``(-b - sqrt(b^2 - 4 a c)) / 2a`` of each
       trunk's and canopy's quadratic, keeping the nearest numerator (``2a`` is the same for
       every object of a kind, and positive) and dividing once at the end;
    2. the Lambert term at that hit point ``h``: the normal of the object on whose surface
       ``h`` lies (the object with the smallest ``| |h - centre|^2 - radius^2 |``, zero up
       to rounding for the object hit; two surfaces through one point only where they cut).

    XLA:CPU stores the result of a division or a square root that several computations
    read, but copies cheap elementwise work into each reader: ending each pass in a
    division stores its result once, where a loop ending in a select was copied into every
    reader and stored each object's square root instead (about 6x slower).
    """
    zeros = xp.zeros_like(dx)
    # 1. The nearest hits. Trunks: vertical cylinders from ``floor`` up to the canopy's middle.
    a = dx * dx + dy * dy + 1e-12
    two_a = 2.0 * a
    inv_two_a = 1.0 / two_a
    aa = dx * dx + dy * dy + dz * dz  # 1 up to rounding: canopies' quadratic, written in general form
    q_trunk = zeros + 4.0 * _INF  # no hit: q / 2a >= _INF
    q_canopy = zeros + 2.0 * _INF
    for k in range(c.shape[0]):  # static, small: unrolled
        ocx, ocy = o[0] - c[k, 0], o[1] - c[k, 1]
        b = 2.0 * (dx * ocx + dy * ocy)
        disc = b * b - 4.0 * a * (ocx * ocx + ocy * ocy - r[k] * r[k])
        q = -b - xp.sqrt(xp.maximum(disc, 0.0))
        t = q * inv_two_a
        z = o[2] + t * dz
        floor_k = floor if np.ndim(floor) == 0 else floor[k]
        hit = trunk_on[k] & (disc > 0) & (t > 0.05) & (z >= floor_k) & (z <= trunk_top[k] + 0.5 * big_r[k])
        q_trunk = xp.where(hit & (q < q_trunk), q, q_trunk)
        ocz = o[2] - centre_z[k]
        bb = dx * ocx + dy * ocy + dz * ocz
        c2 = ocx * ocx + ocy * ocy + ocz * ocz - big_r[k] * big_r[k]
        disc2 = bb * bb - aa * c2
        q = -bb - xp.sqrt(xp.maximum(disc2, 0.0))
        hit = on[k] & (disc2 > 0) & (q > 0.05 * aa) & (c2 > 0)
        q_canopy = xp.where(hit & (q < q_canopy), q, q_canopy)
    t_trunk = q_trunk / two_a
    t_canopy = q_canopy / aa

    # 2. The Lambert terms at the hit points (clamped: a far or missing hit stays finite).
    t = xp.minimum(t_trunk, 1e3)
    hx, hy = o[0] + t * dx, o[1] + t * dy
    t = xp.minimum(t_canopy, 1e3)
    px, py, pz = o[0] + t * dx, o[1] + t * dy, o[2] + t * dz
    inf = zeros + np.inf
    res_trunk, res_canopy = inf, inf
    lit_trunk, r_trunk, lit_canopy, r_canopy = zeros, zeros + 1.0, zeros, zeros + 1.0
    for k in range(c.shape[0]):
        ex, ey = hx - c[k, 0], hy - c[k, 1]
        res = xp.where(trunk_on[k], xp.abs(ex * ex + ey * ey - r[k] * r[k]), np.inf)
        closer = res < res_trunk
        res_trunk = xp.where(closer, res, res_trunk)
        lit_trunk = xp.where(closer, ex * sun[0] + ey * sun[1], lit_trunk)
        r_trunk = xp.where(closer, r[k], r_trunk)
        ex, ey, ez = px - c[k, 0], py - c[k, 1], pz - centre_z[k]
        res = xp.where(on[k], xp.abs(ex * ex + ey * ey + ez * ez - big_r[k] * big_r[k]), np.inf)
        closer = res < res_canopy
        res_canopy = xp.where(closer, res, res_canopy)
        lit_canopy = xp.where(closer, ex * sun[0] + ey * sun[1] + ez * sun[2], lit_canopy)
        r_canopy = xp.where(closer, big_r[k], r_canopy)
    return _Hits(t_trunk, lit_trunk / r_trunk, t_canopy, lit_canopy / xp.maximum(r_canopy, 1e-3))


def render_view(xp, scene, camera: Camera, noise, config: WorldConfig, gain=1.0, occluders=None, hills=None):
    """Renders one camera view.

    Args:
      xp: ``jax.numpy`` or ``numpy``.
      scene: a ``Scene`` (arrays of the same library).
      camera: the ``Camera``.
      noise: ``Float[Array, "h w 3"]`` standard normal sensor noise.
      config: the world config (static).
      gain: this camera's own exposure gain (multiplies the image before sensor noise).
      occluders: optional ``Float[Array, "o 4"]`` foliage spheres ``(x, y, z, radius)``
        near the robots (``pair_occluders``; radius 0 = none), drawn like canopies
        without trunks. They cast no shadows.
      hills: optional ``Float[Array, "H 4"]`` terrain (``jaxtrail.world.terrain``);
        ``None`` is the flat z = 0 ground, rendered by exactly the flat program. On a
        terrain the ground hit is ``terrain.intersect_ground``'s, each tree stands on
        the terrain at its centre (trunk from ``_TRUNK_SINK_M`` below it, so that no gap
        opens under the downhill side, canopy raised with it), occluders keep their
        world z, and canopy shadows fall as described in ``ground_colour``.

    Returns:
      ``(rgb, trail_pixels)``: ``Float[Array, "h w 3"]`` in [0, 1], and the number
      (int32) of pixels that show any trail (main trail or branch) ground: every pixel
      whose trail weight is above zero, soft edges included, so "no trail in view"
      means no trail colour at all, at any image size.
    """
    height, width = config.image_size
    dirs = ray_directions(xp, camera, height, width)  # [P, 3]
    dx, dy, dz = dirs[:, 0], dirs[:, 1], dirs[:, 2]
    o = camera.origin
    if hills is None:
        t_ground = xp.where(dz < -1e-4, -o[2] / xp.minimum(dz, -1e-4), _INF)
    else:
        t_ground = intersect_ground(xp, check_hills(hills), o, dirs)

    # Trees: trunks as vertical cylinders, canopies as spheres, the nearest k only.
    idx = _nearest_trees(xp, scene, camera, config.trees_per_camera)
    c = scene.tree_xy[idx]
    r = scene.trunk_radius[idx]
    top = scene.trunk_height[idx]
    big_r = scene.canopy_radius[idx]
    on = scene.tree_on[idx]
    trunk_on = on
    floor = 0.0  # the trunks' bottoms; ``top``, the canopies' bases, both in world z
    if hills is not None:
        base = height_at(xp, hills, c)
        floor = base - _TRUNK_SINK_M
        top = base + top
    if occluders is not None:  # trunk-less canopies: a unit trunk radius keeps the shading finite
        n_occ = occluders.shape[0]
        c = xp.concatenate([c, occluders[:, :2]], axis=0)
        r = xp.concatenate([r, xp.ones(n_occ, dtype=r.dtype)])
        top = xp.concatenate([top, occluders[:, 2] - occluders[:, 3]])
        if hills is not None:  # occluders have no trunk: any floor
            floor = xp.concatenate([floor, xp.zeros(n_occ, dtype=floor.dtype)])
        big_r = xp.concatenate([big_r, xp.maximum(occluders[:, 3], 1e-3)])
        on = xp.concatenate([on, occluders[:, 3] > 0])
        trunk_on = xp.concatenate([trunk_on, xp.zeros(n_occ, dtype=bool)])
    hits = _tree_hits(xp, o, dx, dy, dz, scene.sun_dir, c, r, floor, top, trunk_on, top + big_r, big_r, on)
    t_trunk_min, t_canopy_min = hits.t_trunk, hits.t_canopy
    t_tree = xp.minimum(t_trunk_min, t_canopy_min)
    hit_tree = t_tree < _INF
    is_ground = (t_ground < t_tree) & (t_ground < _INF)
    is_trunk = ~is_ground & (t_trunk_min <= t_canopy_min) & hit_tree
    is_canopy = ~is_ground & ~is_trunk & hit_tree
    is_sky = ~is_ground & ~is_trunk & ~is_canopy

    seed = scene.seed
    # Trunk shading: Lambert on the cylinder's normal, bark noise.
    t_tr = xp.minimum(t_trunk_min, 1e3)
    hx = o[0] + t_tr * dx
    hy = o[1] + t_tr * dy
    hz = o[2] + t_tr * dz
    bark = value_noise(xp, seed + np.uint32(11), (hx + hy) * 7.0, hz * 2.0)
    trunk_rgb = scene.trunk_rgb[None, :] * ((0.45 + 0.4 * xp.maximum(hits.trunk_facing, 0.0)) * (0.75 + 0.5 * bark))[:, None]

    # Canopy shading: Lambert on the sphere's normal, leafy noise.
    t_ca = xp.minimum(t_canopy_min, 1e3)
    px = o[0] + t_ca * dx
    py = o[1] + t_ca * dy
    pz = o[2] + t_ca * dz
    lambert = xp.maximum(hits.canopy_facing, 0.0)
    leaves = value_noise(xp, seed + np.uint32(12), px * 3.0 + pz, py * 3.0 - pz)
    canopy_rgb = scene.leaf_rgb[None, :] * ((0.4 + 0.6 * lambert) * (0.55 + 0.9 * leaves))[:, None]

    # Ground.
    t_gr = xp.minimum(t_ground, 1e3)
    gx = o[0] + t_gr * dx
    gy = o[1] + t_gr * dy
    ground_rgb, trail = ground_colour(xp, scene, gx, gy, config, trees=idx)

    # Sky: a gradient from the horizon up, with soft clouds.
    up = xp.clip(dz, 0.0, 1.0)
    sky = scene.horizon_rgb[None, :] + (scene.zenith_rgb - scene.horizon_rgb)[None, :] * xp.sqrt(up)[:, None]
    cloud_u = dx / (dz + 0.15)
    cloud_v = dy / (dz + 0.15)
    clouds = smoothstep(xp, 0.5, 0.8, fbm(xp, seed + np.uint32(13), cloud_u * 1.5, cloud_v * 1.5, octaves=2))
    sky = sky + (0.95 - sky) * (0.7 * clouds)[:, None]

    t_hit = xp.where(is_ground, t_gr, xp.where(is_trunk, t_tr, t_ca))
    surface = (is_ground[:, None] * ground_rgb + is_trunk[:, None] * trunk_rgb
               + is_canopy[:, None] * canopy_rgb)
    haze = (1.0 - xp.exp(-scene.fog * t_hit))[:, None]
    surface = surface + (scene.horizon_rgb[None, :] - surface) * haze
    rgb = xp.where(is_sky[:, None], sky, surface)
    rgb = rgb * (scene.brightness * gain) * scene.tint[None, :]
    rgb = rgb.reshape(height, width, 3) + config.sensor_noise * noise
    trail_pixels = xp.sum((is_ground & (trail > 0.0)).astype(xp.int32))
    return xp.clip(rgb, 0.0, 1.0), trail_pixels


def pair_occluders(xp, pose, ground: Camera, aerial: Camera):
    """The pose's close occluders in world coordinates: ``Float[Array, "2 4"]`` rows
    ``(x, y, z, radius)``, radius 0 = none.

    Row 0, a bush resting on the ground ``pose.bush[0]`` metres in front of the ground
    robot and ``pose.bush[1]`` to its right: it fills much of the low ground camera's
    view, while the aerial camera sees it small, near the robot at the bottom of its image.
    Row 1, foliage ``pose.leaf[0]`` metres from the aerial camera along its optical axis
    and ``pose.leaf[1]`` to its right (a branch tip by the drone's lens): it hides much
    of the aerial view and lies far above the ground camera's field of view.
    """
    forward = ground.forward[:2] / xp.sqrt(xp.sum(ground.forward[:2] ** 2))
    right = ground.right[:2]
    bush_r = pose.bush[2]
    bush_xy = ground.origin[:2] + pose.bush[0] * forward + pose.bush[1] * right
    bush = xp.stack([bush_xy[0], bush_xy[1], 0.8 * bush_r, bush_r])
    leaf_xyz = aerial.origin + pose.leaf[0] * aerial.forward + pose.leaf[1] * aerial.right
    leaf = xp.stack([leaf_xyz[0], leaf_xyz[1], leaf_xyz[2], pose.leaf[2]])
    return xp.stack([bush, leaf])


def to_uint8(xp, rgb):
    """[0, 1] floats to uint8 by rounding."""
    return xp.floor(rgb * 255.0 + 0.5).astype(xp.uint8)


def pair_cameras(xp, ground_xy, yaw, aerial_height, aerial_back, config: WorldConfig, aerial_yaw=None):
    """The ground and aerial cameras of one pair (docs/METHOD.md, data).

    The ground camera sits at ``ground_height`` over the robot, pitched down
    ``ground_pitch_deg``. The aerial camera flies ``aerial_back`` metres behind the robot
    at ``aerial_height``, facing ``aerial_yaw`` (``None``: the same way as the robot, ``yaw``),
    pitched so that the robot's ground point projects to the horizontal centre of the row
    ``aerial_robot_row``.
    """
    height, width = config.image_size
    ground_origin = xp.stack([ground_xy[0], ground_xy[1], xp.asarray(config.ground_height, dtype=xp.float32)])
    ground = make_camera(xp, ground_origin, yaw, np.deg2rad(config.ground_pitch_deg),
                         np.deg2rad(config.ground_hfov_deg), height, width)
    aerial_yaw = yaw if aerial_yaw is None else aerial_yaw
    back = xp.stack([xp.cos(aerial_yaw), xp.sin(aerial_yaw)]) * aerial_back
    aerial_origin = xp.stack([ground_xy[0] - back[0], ground_xy[1] - back[1], aerial_height])
    tan_half_h = np.tan(np.deg2rad(config.aerial_hfov_deg) / 2.0) * height / width
    row_ndc = 2.0 * config.aerial_robot_row - 1.0  # distance below the centre, in NDC
    below_axis = np.arctan(row_ndc * tan_half_h)
    pitch = xp.arctan2(aerial_height, aerial_back) - below_axis
    aerial = make_camera(xp, aerial_origin, aerial_yaw, pitch, np.deg2rad(config.aerial_hfov_deg), height, width)
    return ground, aerial
