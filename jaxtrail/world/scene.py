"""Random scenes: a trail, an optional branch, trees, palette and lighting.

``sample_scene(key, config)`` is pure JAX and vmaps over keys. A scene is a pytree of
fixed-shape arrays (``Scene``), so batches of scenes stack and render without recompiling.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxtrail.world.config import WorldConfig
from jaxtrail.world.geometry import polyline_distance

_CHUNK = 8  # metres of trail that share one curvature pattern


class Scene(NamedTuple):
    """One location of the world. Shapes: M = trail segments, B = branch segments, T = trees."""

    centreline: jax.Array  # [M+1, 2] vertices, 1 m apart
    heading: jax.Array  # [M] direction of each segment (radians, CCW from +x)
    half_width: jax.Array  # []
    branch: jax.Array  # [B+1, 2]
    branch_on: jax.Array  # [] bool
    branch_half_width: jax.Array  # []
    tree_xy: jax.Array  # [T, 2]
    trunk_radius: jax.Array  # [T]
    trunk_height: jax.Array  # [T] height of the canopy base
    canopy_radius: jax.Array  # [T]
    tree_on: jax.Array  # [T] bool
    grass_rgb: jax.Array  # [3]
    dry_rgb: jax.Array  # [3]
    dirt_rgb: jax.Array  # [3]
    trunk_rgb: jax.Array  # [3]
    leaf_rgb: jax.Array  # [3]
    sun_dir: jax.Array  # [3] unit vector towards the sun
    shadow_strength: jax.Array  # []
    brightness: jax.Array  # []
    tint: jax.Array  # [3]
    fog: jax.Array  # [] extinction per metre
    zenith_rgb: jax.Array  # [3]
    horizon_rgb: jax.Array  # [3]
    seed: jax.Array  # [] uint32, the texture seed


class _Draws:
    """Hands out slices of one uniform and one normal draw.

    One threefry call per scene instead of dozens: XLA:CPU compiles each random call
    separately, and many small ones dominated the compile time.
    """

    def __init__(self, key, n_uniform: int, n_normal: int):
        k_u, k_n, self.key_bits = jax.random.split(key, 3)
        self._u = jax.random.uniform(k_u, (n_uniform,))
        self._n = jax.random.normal(k_n, (n_normal,))
        self._iu = 0
        self._in = 0

    def uniform(self, shape=(), lo=0.0, hi=1.0):
        size = int(np.prod(shape))
        if self._iu + size > self._u.shape[0]:
            raise ValueError("scene draws exhausted (internal sizing error)")
        out = self._u[self._iu:self._iu + size].reshape(shape)
        self._iu += size
        return lo + (hi - lo) * out

    def normal(self, shape=()):
        size = int(np.prod(shape))
        if self._in + size > self._n.shape[0]:
            raise ValueError("scene draws exhausted (internal sizing error)")
        out = self._n[self._in:self._in + size].reshape(shape)
        self._in += size
        return out

    def sign(self, shape=()):
        return jnp.where(self.uniform(shape) < 0.5, 1.0, -1.0)


def _curvature_profile(draws: _Draws, n_segments: int):
    """Curvature per metre: straight stretches, bends and zigzags, chunk by chunk."""
    n_chunks = -(-n_segments // _CHUNK)
    # Chunk kinds: straight 40%, bend 35%, zigzag 25%.
    u_kind = draws.uniform((n_chunks,))
    kind = jnp.where(u_kind < 0.4, 0, jnp.where(u_kind < 0.75, 1, 2))
    bend = draws.uniform((n_chunks,), 0.04, 0.14) * draws.sign((n_chunks,))
    amplitude = draws.uniform((n_chunks,), 0.12, 0.26)
    period = draws.uniform((n_chunks,), 3.0, 6.0)
    phase = draws.uniform((n_chunks,), 0.0, 2 * np.pi)
    s = jnp.arange(n_segments, dtype=jnp.float32)
    chunk = (jnp.arange(n_segments) // _CHUNK).astype(jnp.int32)
    zigzag = amplitude[chunk] * jnp.sin(2 * jnp.pi * s / period[chunk] + phase[chunk])
    straight = 0.01 * draws.normal((n_segments,))
    kappa = jnp.where(kind[chunk] == 0, straight, jnp.where(kind[chunk] == 1, bend[chunk], zigzag))
    smooth = jnp.array([1.0, 2.0, 3.0, 2.0, 1.0]) / 9.0
    return jnp.convolve(kappa, smooth, mode="same")


def _walk(start, heading0, kappa):
    """Vertices of a polyline with 1 m segments whose heading turns by ``kappa`` per metre."""
    heading = heading0 + jnp.cumsum(kappa) - kappa[0]
    steps = jnp.stack([jnp.cos(heading), jnp.sin(heading)], axis=-1)
    vertices = jnp.concatenate([start[None], start[None] + jnp.cumsum(steps, axis=0)], axis=0)
    return vertices, heading


def _mix(a, b, t):
    return a + (b - a) * t


def forest_box(centreline, branch, branch_on, margin, heading0):
    """The box the forest fills: aligned with the trail's chord, ``margin`` metres beyond
    every trail (and active branch) vertex.

    Returns ``(origin [2], axes [2, 2] (rows: along, across the chord), lo [2], hi [2])``:
    the box is ``origin + a * axes[0] + b * axes[1]`` for ``lo <= (a, b) <= hi``. Every
    trail point lies at least ``margin`` from the box's edges.
    """
    origin = centreline[0]
    chord = centreline[-1] - origin
    length = jnp.sqrt(jnp.sum(chord * chord))
    fallback = jnp.stack([jnp.cos(heading0), jnp.sin(heading0)])
    u = jnp.where(length > 1.0, chord / jnp.maximum(length, 1e-6), fallback)
    axes = jnp.stack([u, jnp.stack([-u[1], u[0]])])
    points = jnp.concatenate([centreline, jnp.where(branch_on, branch, origin[None, :])], axis=0)
    local = (points - origin[None, :]) @ axes.T
    lo = jnp.min(local, axis=0) - margin
    hi = jnp.max(local, axis=0) + margin
    return origin, axes, lo, hi


def sample_scene(key, config: WorldConfig) -> Scene:
    """Samples one scene (a location). Pure; ``jax.vmap`` over keys for many."""
    n_seg, n_branch, n_trees = config.trail_segments, config.branch_segments, config.max_trees
    draws = _Draws(key, n_uniform=6 * n_trees + 8 * n_seg + 64, n_normal=n_seg + n_branch)
    uniform = draws.uniform

    # Trail centreline from random curvature.
    heading0 = uniform((), 0.0, 2 * jnp.pi)
    centreline, heading = _walk(jnp.zeros(2), heading0, _curvature_profile(draws, n_seg))
    lo, hi = config.trail_width_range
    width = jnp.exp(uniform((), jnp.log(lo), jnp.log(hi)))  # log-uniform: narrow paths common
    half_width = width / 2.0

    # An optional branch splitting off to one side.
    branch_on = uniform() < config.branch_probability
    split_at = jnp.floor(uniform((), 14.0, n_seg - 20.0)).astype(jnp.int32)
    side = draws.sign()
    branch_heading = heading[split_at] + side * jnp.deg2rad(uniform((), 25.0, 55.0))
    branch_kappa = 0.03 * draws.normal((n_branch,))
    branch, _ = _walk(centreline[split_at], branch_heading, branch_kappa)
    branch_half_width = half_width * uniform((), 0.45, 0.85)

    # Trees: a uniform forest over a box around the trail and branch, never on either.
    # Uniform, not a corridor along the trail: a camera turned away from the trail must
    # see the same forest on both sides (no side cue, ``jaxtrail.world.probe``).
    origin, axes, lo, hi = forest_box(centreline, branch, branch_on, config.forest_margin_m, heading0)
    box = lo[None, :] + (hi - lo)[None, :] * uniform((n_trees, 2))
    tree_xy = origin[None, :] + box @ axes
    area = jnp.prod(hi - lo)
    n_active = jnp.minimum(jnp.round(config.tree_density * area), n_trees)
    trunk_radius = uniform((n_trees,), 0.12, 0.35)
    trunk_height = uniform((n_trees,), *config.canopy_base_range)
    canopy_radius = uniform((n_trees,), *config.canopy_radius_range)
    clear_main = polyline_distance(jnp, tree_xy, centreline) > half_width + trunk_radius + 0.3
    clear_branch = polyline_distance(jnp, tree_xy, branch) > branch_half_width + trunk_radius + 0.3
    tree_on = clear_main & (clear_branch | ~branch_on) & (jnp.arange(n_trees) < n_active)

    # Palette: season moves grass from green to straw; dirt from brown earth to grey gravel.
    season = uniform()
    jitter = lambda: uniform((3,), 0.88, 1.12)
    grass = _mix(jnp.array([0.20, 0.36, 0.12]), jnp.array([0.45, 0.42, 0.20]), season) * jitter()
    dry = grass * 0.75 + jnp.array([0.12, 0.08, 0.02])
    dirt = _mix(jnp.array([0.56, 0.45, 0.32]), jnp.array([0.55, 0.54, 0.50]), uniform()) * jitter()
    dirt = grass + config.trail_contrast * (dirt - grass)
    trunk_rgb = jnp.array([0.30, 0.22, 0.15]) * uniform((), 0.7, 1.2)
    leaf = _mix(jnp.array([0.10, 0.24, 0.07]), jnp.array([0.28, 0.30, 0.10]), season) * jitter()

    # Lighting: time of day sets the sun; weather sets shadows, haze and sky.
    time_of_day = uniform()
    day = jnp.sin(jnp.pi * time_of_day)
    elevation = jnp.deg2rad(12.0 + 58.0 * day)
    azimuth = uniform((), 0.0, 2 * jnp.pi)
    sun_dir = jnp.stack([jnp.cos(elevation) * jnp.cos(azimuth),
                         jnp.cos(elevation) * jnp.sin(azimuth), jnp.sin(elevation)])
    overcast = uniform() ** 1.5
    shadow_strength = 0.1 + 0.6 * (1.0 - overcast)
    b_lo, b_hi = config.brightness_range
    brightness = uniform((), b_lo, b_hi) * (0.75 + 0.25 * day)
    warm = 1.0 - day
    tint = _mix(jnp.stack([1.0 + 0.12 * warm, 1.0, 1.0 - 0.15 * warm]), jnp.array([0.95, 0.97, 1.0]), overcast)
    f_lo, f_hi = config.fog_range
    fog = f_lo + (f_hi - f_lo) * overcast
    zenith = _mix(jnp.array([0.35, 0.55, 0.90]), jnp.array([0.68, 0.70, 0.74]), overcast)
    horizon = _mix(jnp.array([0.75, 0.85, 0.95]), jnp.array([0.82, 0.82, 0.82]), overcast)
    seed = jax.random.bits(draws.key_bits, (), jnp.uint32)

    return Scene(centreline, heading, half_width, branch, branch_on, branch_half_width,
                 tree_xy, trunk_radius, trunk_height, canopy_radius, tree_on,
                 grass, dry, dirt, trunk_rgb, leaf, sun_dir, shadow_strength, brightness,
                 tint, fog, zenith, horizon, seed)
