"""Paired ground/aerial samples: poses, the exact label geometry, and split generation.

A pose puts the ground robot at arclength ``s`` along the trail, ``lateral`` metres off
the centreline, facing the local trail direction turned by ``yaw_offset``, and the aerial
robot behind it turned by ``aerial_yaw_offset``. ``alpha`` is the signed angle from the
aerial robot's optical axis to the centreline point ``lookahead_m`` further on (the point
a hiker would head for), positive to the right; the label follows from ``alpha`` by
``jaxtrail.labels.label_from_angle``. Both robots face the same way on a basic pair, so
both images carry the same label.

Limited view (docs/METHOD.md, labels; SF-Cooper section 1, Fig. 1a): the ground robot turned
``limited_view_yaw_deg`` away from the trail, the aerial robot in a basic move-left /
move-right pose to the same side (or turned with it: ``WorldConfig.limited_view_aerial``);
the label is the aerial robot's instruction. A split's limited-view pair is accepted only if
its rendered ground image shows at most ``limited_view_max_trail_pixels`` pixels of trail
(any trail weight above zero, soft edges included) and its label is the side's instruction;
otherwise its pose is re-drawn, at most ``_MAX_REDRAWS`` times.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Iterator, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxtrail.checks import check_compiled_fits
from jaxtrail.labels import ML, MR, NUM_CLASSES, label_from_angle
from jaxtrail.world.config import Preset, WorldConfig, get_preset, validate
from jaxtrail.world.geometry import interpolate_polyline
from jaxtrail.world.render import pair_cameras, pair_occluders, render_view, to_uint8
from jaxtrail.world.scene import Scene, sample_scene

_S_MIN = 8.0  # metres of trail kept behind the robot
_S_AHEAD = 24.0  # metres of trail kept ahead of the robot (the aerial view reaches far)
_MAX_REDRAWS = 30
_WINDOW_BEHIND = 10  # trail metres drawn behind the robot's arclength
_WINDOW_SEGMENTS = 40  # trail metres drawn in all
# Locations whose scenes and poses are drawn together. Chunks are padded to this size so
# that every chunk reuses one compiled program.
_LOCATIONS_PER_CHUNK = 8


class Pose(NamedTuple):
    """Where a pair is taken. All fields are arrays of the same leading shape."""

    s: jax.Array  # arclength along the trail (m)
    lateral: jax.Array  # offset from the centreline, left positive (m)
    yaw_offset: jax.Array  # heading minus local trail direction (radians, CCW)
    aerial_height: jax.Array  # m
    aerial_back: jax.Array  # m behind the ground robot
    limited: jax.Array  # bool: sampled as a limited-view (sideways) pose
    gain: jax.Array  # [..., 2] each camera's own exposure gain (ground, aerial)
    bush: jax.Array  # [..., 3] a bush in front of the ground robot: forward, right (m), radius (0 = none)
    leaf: jax.Array  # [..., 3] foliage by the aerial camera: distance along its axis, right (m), radius (0 = none)
    aerial_yaw_offset: jax.Array  # the aerial robot's heading minus the local trail direction (radians, CCW)


def sample_pose(key, scene: Scene, config: WorldConfig, limited, side) -> Pose:
    """One pose. ``limited`` (bool) and ``side`` (+1 left / -1 right turn) may be traced."""
    # One uniform and one normal draw (see scene._Draws on compile time).
    k_u, k_n = jax.random.split(key)
    u = jax.random.uniform(k_u, (16,))
    normal = jax.random.normal(k_n, (3,))
    jitter = normal[0]
    s = config.trail_segments - _S_AHEAD
    s = _S_MIN + (s - _S_MIN) * u[0]
    lateral = (2.0 * u[1] - 1.0) * config.lateral_offset_fraction * scene.half_width
    offsets = jnp.asarray(config.yaw_offsets_deg, dtype=jnp.float32)
    choice = jnp.minimum(jnp.floor(u[2] * offsets.shape[0]).astype(jnp.int32), offsets.shape[0] - 1)
    discrete = offsets[choice] + config.yaw_jitter_deg * jitter
    continuum = config.yaw_continuum_deg * (2.0 * u[3] - 1.0)
    basic = jnp.where(u[4] < config.yaw_continuum_fraction, continuum, discrete)
    lv_lo, lv_hi = config.limited_view_yaw_deg
    sideways = side * (lv_lo + (lv_hi - lv_lo) * u[5])
    yaw_offset = jnp.deg2rad(jnp.where(limited, sideways, basic))
    # The aerial robot of a limited-view pair: in the papers' collection ("basic") it keeps
    # a basic move-left / move-right pose to the same side (the widest yaw offset with the
    # same jitter, an unused draw of a limited pose); "turned" turns it with the ground robot.
    if config.limited_view_aerial == "basic":
        aside = side * max(abs(float(o)) for o in config.yaw_offsets_deg) + config.yaw_jitter_deg * jitter
        aerial_yaw_offset = jnp.where(limited, jnp.deg2rad(aside), yaw_offset)
    else:
        aerial_yaw_offset = yaw_offset
    h_lo, h_hi = config.aerial_height_range
    b_lo, b_hi = config.aerial_back_range
    u_h, u_b = u[6], u[7]
    # Each camera's exposure: its own log-normal gain (config.exposure_sigma).
    gain = jnp.exp(config.exposure_sigma * normal[1:3])
    # Close occluders, each seen large by one camera only (config docstring).
    r_lo, r_hi = config.bush_radius_range
    bush_r = jnp.where(u[8] < config.bush_probability, r_lo + (r_hi - r_lo) * u[9], 0.0)
    d_lo, d_hi = config.bush_distance_range
    bush = jnp.stack([bush_r + d_lo + (d_hi - d_lo) * u[10], config.bush_lateral_m * (2.0 * u[11] - 1.0), bush_r])
    r_lo, r_hi = config.leaf_radius_range
    leaf_r = jnp.where(u[12] < config.leaf_probability, r_lo + (r_hi - r_lo) * u[13], 0.0)
    d_lo, d_hi = config.leaf_distance_range
    leaf = jnp.stack([leaf_r + d_lo + (d_hi - d_lo) * u[14], config.leaf_lateral_m * (2.0 * u[15] - 1.0), leaf_r])
    return Pose(s, lateral, yaw_offset, h_lo + (h_hi - h_lo) * u_h, b_lo + (b_hi - b_lo) * u_b,
                jnp.asarray(limited, dtype=bool), gain, bush, leaf, aerial_yaw_offset)


def pose_geometry(scene: Scene, pose: Pose, config: WorldConfig):
    """Ground robot position [2], its camera yaw, and the label angle ``alpha`` in degrees
    (exact, docs/METHOD.md, labels).

    ``alpha`` is measured from the aerial robot's optical axis: the pair's label is the
    aerial robot's instruction. It is the ground robot's own angle too, except on a
    limited-view pair whose aerial robot keeps a basic pose (``limited_view_aerial``).
    """
    i = jnp.clip(jnp.floor(pose.s).astype(jnp.int32), 0, config.trail_segments - 1)
    trail_dir = scene.heading[i]
    normal = jnp.stack([-jnp.sin(trail_dir), jnp.cos(trail_dir)])
    position = interpolate_polyline(jnp, scene.centreline, pose.s) + pose.lateral * normal
    yaw = trail_dir + pose.yaw_offset
    target = interpolate_polyline(jnp, scene.centreline, pose.s + config.lookahead_m)
    bearing = jnp.arctan2(target[1] - position[1], target[0] - position[0])
    alpha = jnp.rad2deg(trail_dir + pose.aerial_yaw_offset - bearing)  # CCW yaw minus bearing: + = target right
    alpha = jnp.mod(alpha + 180.0, 360.0) - 180.0
    return position, yaw, alpha


def trail_window_start(s, config: WorldConfig):
    """First trail vertex drawn for a robot at arclength ``s`` (NumPy or JAX)."""
    start = jnp.floor(s).astype(jnp.int32) - _WINDOW_BEHIND
    return jnp.clip(start, 0, config.trail_segments - _WINDOW_SEGMENTS)


def windowed_scene(scene: Scene, pose: Pose, config: WorldConfig) -> Scene:
    """The scene with only the trail segments around the robot (the renderer's hot loop
    runs over trail segments; the cameras see about 10 m behind to 30 m ahead)."""
    start = trail_window_start(pose.s, config)
    centreline = jax.lax.dynamic_slice_in_dim(scene.centreline, start, _WINDOW_SEGMENTS + 1)
    return scene._replace(centreline=centreline)


def render_pair(scene: Scene, pose: Pose, noise_key, config: WorldConfig):
    """Renders one pair; returns a dict of single-sample arrays (see ``sample_pairs``)."""
    height, width = config.image_size
    position, yaw, alpha = pose_geometry(scene, pose, config)
    scene = windowed_scene(scene, pose, config)
    aerial_yaw = yaw + (pose.aerial_yaw_offset - pose.yaw_offset)  # exactly yaw where they are equal
    ground_cam, aerial_cam = pair_cameras(jnp, position, yaw, pose.aerial_height, pose.aerial_back, config,
                                          aerial_yaw=aerial_yaw)
    occluders = pair_occluders(jnp, pose, ground_cam, aerial_cam)
    # Both views through one traced renderer (half the program to compile).
    cameras = jax.tree.map(lambda g, a: jnp.stack([g, a]), ground_cam, aerial_cam)
    noise = jax.random.normal(noise_key, (2, height, width, 3))
    rgb, trail_pixels = jax.vmap(render_view, in_axes=(None, None, 0, 0, None, 0, None))(
        jnp, scene, cameras, noise, config, pose.gain, occluders)
    return {
        "ground": to_uint8(jnp, rgb[0]),
        "aerial": to_uint8(jnp, rgb[1]),
        "alpha_deg": alpha.astype(jnp.float32),
        "label": label_from_angle(alpha, config.beta_deg),
        "ground_trail_pixels": trail_pixels[0],
    }


@functools.partial(jax.jit, static_argnames=("config",))
def render_pairs(scenes: Scene, poses: Pose, noise_keys, config: WorldConfig):
    """Renders a batch of pairs: every leaf of ``scenes`` and ``poses`` has a leading [n]."""
    return jax.vmap(render_pair, in_axes=(0, 0, 0, None))(scenes, poses, noise_keys, config)


@functools.partial(jax.jit, static_argnames=("config",))
def _sample_scenes(keys, config: WorldConfig) -> Scene:
    return jax.vmap(sample_scene, in_axes=(0, None))(keys, config)


@functools.partial(jax.jit, static_argnames=("config",))
def _sample_poses(keys, scenes: Scene, limited, side, config: WorldConfig):
    """Poses and their labels; a label is -1 where ``alpha`` lies within
    ``config.label_margin_deg`` of a class boundary (such a pose is never chosen for a split)."""
    limited = jnp.broadcast_to(jnp.asarray(limited, dtype=bool), side.shape)
    poses = jax.vmap(sample_pose, in_axes=(0, 0, None, 0, 0))(keys, scenes, config, limited, side)
    _, _, alpha = jax.vmap(pose_geometry, in_axes=(0, 0, None))(scenes, poses, config)
    near_boundary = jnp.abs(jnp.abs(alpha) - config.beta_deg) < config.label_margin_deg
    return poses, jnp.where(near_boundary, -1, label_from_angle(alpha, config.beta_deg))


def _take(tree, index):
    return jax.tree.map(lambda leaf: leaf[index], tree)


def _sample_pairs_impl(key, n: int, config: WorldConfig, pairs_per_location: int, limited_view_fraction):
    k_scene, k_pose, k_lv, k_side, k_noise = jax.random.split(key, 5)
    n_locations = -(-n // pairs_per_location)
    scenes = jax.vmap(sample_scene, in_axes=(0, None))(jax.random.split(k_scene, n_locations), config)
    location = jnp.arange(n, dtype=jnp.int32) // pairs_per_location
    pair_scenes = _take(scenes, location)
    limited = jax.random.uniform(k_lv, (n,)) < limited_view_fraction
    side = jnp.where(jax.random.bernoulli(k_side, 0.5, (n,)), 1.0, -1.0)
    poses = jax.vmap(sample_pose, in_axes=(0, 0, None, 0, 0))(jax.random.split(k_pose, n), pair_scenes, config, limited, side)
    out = jax.vmap(render_pair, in_axes=(0, 0, 0, None))(pair_scenes, poses, jax.random.split(k_noise, n), config)
    out["limited_view"] = limited & (out["ground_trail_pixels"] <= config.limited_view_max_trail_pixels)
    out["location"] = location
    out["pose"] = poses
    return out


_sample_pairs = jax.jit(_sample_pairs_impl, static_argnames=("n", "config", "pairs_per_location"))

#: The continuous knobs a grid of world conditions may sweep in one vmapped render
#: (:func:`sample_pairs_over`): traced values, so a new value never recompiles. Shapes
#: (image size, counts) and the knobs that place cameras or occluders stay static.
SWEEPABLE_KNOBS = ("sensor_noise", "shadow_density", "trail_contrast", "exposure_sigma", "ground_height",
                   "fog_range", "brightness_range")


@functools.partial(jax.jit, static_argnames=("n", "config", "pairs_per_location"))
def _sample_pairs_over(key, n: int, config: WorldConfig, pairs_per_location: int, limited_view_fraction, knobs):
    def one(values):
        return _sample_pairs_impl(key, n, dataclasses.replace(config, **values), pairs_per_location,
                                  limited_view_fraction)

    return jax.vmap(one)(knobs)


def sample_pairs_over(key, n: int, knobs, config: WorldConfig | None = None, *, pairs_per_location: int = 8,
                      limited_view_fraction: float = 0.0) -> dict:
    """The same ``n`` pairs (scenes, poses, noise) under every point of a grid of world
    conditions, rendered in one vmapped call.

    Args:
      key: a JAX PRNG key (as :func:`sample_pairs`).
      n: pairs per grid point.
      knobs: ``{knob: values}`` over :data:`SWEEPABLE_KNOBS` (ranges such as
        ``fog_range`` take ``(lo, hi)`` pairs); the grid is their Cartesian product, the
        first knob outermost. Every other knob is ``config``'s.
      config: the world (``None`` = ``default_config()``).
      pairs_per_location, limited_view_fraction: as :func:`sample_pairs`.

    Returns:
      :func:`sample_pairs`' dict with a leading grid axis ``G`` on every array, and
      ``knobs``: ``{knob: [G, ...] values}``. Grid point ``g`` equals
      ``sample_pairs(key, n, replace(config, **point_g))`` up to float rounding (a traced
      value instead of a constant: a pixel may differ by one grey level).

    Raises:
      ValueError: a knob that cannot be swept, an empty list of values, or a grid point
        that makes an invalid world (naming the knob).
    """
    import itertools

    config = validate(config or default_config())
    bad = [k for k in knobs if k not in SWEEPABLE_KNOBS]
    if bad:
        raise ValueError(f"knobs: {bad} cannot be swept in one call; sweepable: {list(SWEEPABLE_KNOBS)}")
    names = list(knobs)
    columns = [list(knobs[k]) for k in names]
    for name, column in zip(names, columns):
        if not column:
            raise ValueError(f"knobs: {name!r} needs at least one value")
    points = list(itertools.product(*columns))
    for point in points:  # every grid point is a valid world
        validate(dataclasses.replace(config, **dict(zip(names, point))))
    values = {name: jnp.asarray(np.asarray([p[j] for p in points], np.float32)) for j, name in enumerate(names)}
    # The swept fields' own values must not key the compiled program: a placeholder does.
    canonical = dataclasses.replace(config, **{k: getattr(WorldConfig(), k) for k in names})
    out = _sample_pairs_over(key, n, canonical, pairs_per_location, jnp.float32(limited_view_fraction), values)
    out["knobs"] = {k: np.asarray(v) for k, v in values.items()}
    return out


def sample_pairs(key, n: int, config: WorldConfig | None = None, *, pairs_per_location: int = 8,
                 limited_view_fraction: float = 0.0) -> dict:
    """Samples and renders ``n`` pairs from fresh scenes (jitted; the same key gives the same bytes).

    Args:
      key: a JAX PRNG key.
      n: number of pairs.
      config: the world (``None`` = ``default_config()``).
      pairs_per_location: consecutive pairs share one scene (location).
      limited_view_fraction: probability that a pair is drawn as a limited-view pose. Such a
        pair is flagged ``limited_view`` only if its render shows no trail (at most
        ``config.limited_view_max_trail_pixels`` pixels); use ``iter_split`` for guaranteed sets.

    Returns:
      A dict: ``ground`` and ``aerial`` ``UInt8[Array, "n h w 3"]``, ``label`` int32 [n],
      ``alpha_deg`` float32 [n], ``location`` int32 [n], ``limited_view`` bool [n],
      ``ground_trail_pixels`` int32 [n] (trail pixels in the ground image), and ``pose``
      (a ``Pose`` of [n] arrays). The
      scene of location ``j`` is ``sample_scene(jax.random.split(k_scene, n_locations)[j])``,
      so ``(key, n, config)`` re-renders everything.
    """
    config = validate(config or default_config())
    if n < 1:
        raise ValueError(f"sample_pairs: n must be >= 1, got {n}")
    if pairs_per_location < 1:
        raise ValueError(f"sample_pairs: pairs_per_location must be >= 1, got {pairs_per_location}")
    if not 0.0 <= limited_view_fraction <= 1.0:
        raise ValueError(f"sample_pairs: limited_view_fraction must be in [0, 1], got {limited_view_fraction}")
    fraction = jnp.float32(limited_view_fraction)
    # Padding keeps the pairs only where a prefix of the draws is the shorter call's draws.
    padded = size_bucket(n) if jax.config.jax_threefry_partitionable else int(n)
    compiled = _sample_pairs.lower(key, padded, config, pairs_per_location, fraction).compile()  # reused by the call
    h, w = config.image_size
    check_compiled_fits(compiled, padded, f"sample_pairs: n at {h}x{w}", "pair",
                        advice="render fewer pairs a call (n) or smaller images (image_size)")
    out = _sample_pairs(key, padded, config, pairs_per_location, fraction)
    return out if padded == n else jax.tree.map(lambda x: x[:n], out)


def size_bucket(n: int) -> int:
    """The number of pairs :func:`sample_pairs` renders for ``n``: ``n`` rounded up to a
    multiple of ``2 ** max(0, bit_length(n - 1) - 3)`` (1 to 8 exactly, then eight sizes per
    doubling: 9 to 16 in steps of 2, 17 to 32 in steps of 4, ...), so a new ``n`` in a bucket
    already compiled does not compile again, for at most a quarter more pairs rendered.

    The extra pairs are cut off, and the ``n`` kept are the ones ``n`` alone would render:
    every draw is indexed by the pair's (or location's) position (``jax.random.split`` and the
    samplers under JAX's partitionable Threefry, the default since JAX 0.5; with
    ``jax_threefry_partitionable`` off, :func:`sample_pairs` renders ``n`` exactly), so a prefix
    of a longer call is the shorter call (up to float rounding of the batched render)."""
    n = int(n)
    step = 1 << max(0, (n - 1).bit_length() - 3)
    return -(-n // step) * step


def labels_from_alpha(alpha_deg, config: WorldConfig | None = None):
    """Labels of trail angles under the world's ``beta_deg`` (NumPy or JAX)."""
    return label_from_angle(alpha_deg, (config or default_config()).beta_deg)


def default_config() -> WorldConfig:
    """The default world (the ``quick`` preset's, 48x48 images)."""
    return WorldConfig()


# ----------------------------------------------------------------------------- splits

OUTPUT_KEYS = ("ground", "aerial", "label", "alpha_deg", "location", "limited_view")


def _balanced_choice(labels: np.ndarray, n: int, rotate: int) -> np.ndarray:
    """Indices of ``n`` candidates with classes as equal as the candidates allow, in order.

    Candidates labelled -1 (near a class boundary) are taken only if too few others remain.
    """
    quota = np.full(NUM_CLASSES, n // NUM_CLASSES)
    quota[(np.arange(n % NUM_CLASSES) + rotate) % NUM_CLASSES] += 1
    chosen = []
    for cls in range(NUM_CLASSES):
        chosen.extend(np.flatnonzero(labels == cls)[: quota[cls]].tolist())
    if len(chosen) < n:  # a class ran short: fill with the earliest unused candidates
        rest = np.setdiff1d(np.arange(labels.size), chosen)
        rest = np.concatenate([rest[labels[rest] >= 0], rest[labels[rest] < 0]])
        chosen.extend(rest[: n - len(chosen)].tolist())
    return np.sort(np.asarray(chosen, dtype=np.int64))


class _Renderer:
    """Renders host-side (scene, pose, key) batches in fixed-size chunks: one compile per size."""

    def __init__(self, config: WorldConfig, batch_size: int):
        self.config = config
        self.batch_size = batch_size
        self._checked = False

    def _check_memory(self, scenes: Scene, poses: Pose, noise_keys) -> None:
        """Refuses an image size whose chunk of renders cannot fit, with XLA's estimate,
        before the first chunk runs (the compile is JAX's own, reused by the calls)."""
        compiled = render_pairs.lower(scenes, poses, noise_keys, self.config).compile()
        h, w = self.config.image_size
        check_compiled_fits(compiled, self.batch_size, f"world.image_size {h}x{w}", "pair",
                            advice="render smaller images (world.image_size) or fewer pairs a call (batch_size)")
        self._checked = True

    def __call__(self, scenes: Scene, poses: Pose, noise_keys: np.ndarray) -> dict:
        n = noise_keys.shape[0]
        pad = (-n) % self.batch_size
        if pad:
            pad_leaf = lambda leaf: np.concatenate([leaf, np.repeat(leaf[-1:], pad, axis=0)], axis=0)
            scenes, poses, noise_keys = jax.tree.map(pad_leaf, (scenes, poses, noise_keys))
        chunks = []
        for start in range(0, n + pad, self.batch_size):
            window = slice(start, start + self.batch_size)
            if not self._checked:
                self._check_memory(_take(scenes, window), _take(poses, window), noise_keys[window])
            out = render_pairs(_take(scenes, window), _take(poses, window), noise_keys[window], self.config)
            chunks.append(jax.device_get(out))
        return {k: np.concatenate([c[k] for c in chunks])[:n] for k in chunks[0]}


@functools.partial(jax.jit, static_argnames=("n",))
def _slot_keys(location_keys, salt, n: int):
    """Keys [C, n]: ``fold_in(fold_in(location_key, salt), slot)``."""
    per_location = lambda k: jax.vmap(lambda i: jax.random.fold_in(jax.random.fold_in(k, salt), i))(jnp.arange(n))
    return jax.vmap(per_location)(location_keys)


def _host(tree):
    return jax.tree.map(np.asarray, jax.device_get(tree))


def _chunk_pairs(root_key, locations: np.ndarray, limited: bool, n_pairs: int, config: WorldConfig,
                 render: _Renderer) -> dict:
    """All pairs of a chunk of same-kind locations, as NumPy arrays in location order.

    Every pair depends only on (root key, location, slot), never on how locations are chunked.
    """
    n_real = locations.size
    locations = np.concatenate([locations, np.repeat(locations[-1:], _LOCATIONS_PER_CHUNK - n_real)])
    n_loc = locations.size
    location_keys = jax.vmap(lambda loc: jax.random.fold_in(root_key, loc))(jnp.asarray(locations))
    scenes = _host(_sample_scenes(_slot_keys(location_keys, 0, 1)[:, 0], config))
    pair_scene = np.repeat(np.arange(n_loc), n_pairs)
    pair_scenes = _take(scenes, pair_scene)
    noise_keys = np.asarray(_slot_keys(location_keys, 100_000, n_pairs)).reshape(n_loc * n_pairs, -1)
    n_keep = n_real * n_pairs  # pairs of the real (not padding) locations, rendered below
    if not limited:
        n_cand = 4 * n_pairs
        keys = _slot_keys(location_keys, 1, n_cand).reshape(n_loc * n_cand, -1)
        poses, labels = _host(_sample_poses(keys, _take(scenes, np.repeat(np.arange(n_loc), n_cand)),
                                            False, jnp.ones(n_loc * n_cand), config))
        labels = labels.reshape(n_loc, n_cand)
        chosen = np.concatenate([j * n_cand + _balanced_choice(labels[j], n_pairs, rotate=int(loc))
                                 for j, loc in enumerate(locations[:n_real])])
        out = render(_take(pair_scenes, slice(0, n_keep)), _take(poses, chosen), noise_keys[:n_keep])
    else:
        # Half the robots turned left (the trail is to their right: MR), half right (ML).
        side = np.tile(np.where(np.arange(n_pairs) % 2 == 0, 1.0, -1.0), n_loc).astype(np.float32)
        expected = np.where(side > 0, MR, ML)
        out = None
        pending = np.arange(n_keep)
        for attempt in range(_MAX_REDRAWS):
            keys = _slot_keys(location_keys, 1 + attempt, n_pairs).reshape(n_loc * n_pairs, -1)
            poses, drawn_labels = _host(_sample_poses(keys, pair_scenes, True, jnp.asarray(side), config))
            drawn = render(_take(pair_scenes, pending), _take(poses, pending), noise_keys[pending])
            if out is None:
                out = drawn
            else:
                for k in out:
                    out[k][pending] = drawn[k]
            # Kept: no trail in the ground view, and the side's instruction (clear of the
            # class boundary) as the label.
            rejected = ((drawn["ground_trail_pixels"] > config.limited_view_max_trail_pixels)
                        | (drawn_labels[pending] != expected[pending]))
            pending = pending[rejected]
            if pending.size == 0:
                break
        else:
            bad = sorted(set(locations[pending // n_pairs].tolist()))
            raise RuntimeError(
                f"locations {bad}: {pending.size} limited-view pairs still show the trail after "
                f"{_MAX_REDRAWS} redraws or lack the side's label; widen WorldConfig.limited_view_yaw_deg")
    out["location"] = np.repeat(locations[:n_real], n_pairs).astype(np.int32)
    out["limited_view"] = np.full(n_keep, limited, bool)
    return {k: out[k] for k in OUTPUT_KEYS}


def split_size(preset: str | Preset, split: str) -> int:
    """Number of pairs in ``split`` of ``preset``."""
    preset = get_preset(preset)
    if split not in preset.splits:
        raise ValueError(f"preset {preset.name!r} has no split {split!r}; it has {list(preset.splits)}")
    return preset.splits[split].size


def iter_split(preset: str | Preset, split: str, seed: int = 0, batch_size: int = 64) -> Iterator[dict]:
    """Yields a split of a preset in batches of NumPy arrays (the last may be shorter).

    Locations come in order: the split's basic locations, then its limited-view ones.
    Location ids are unique across the preset's splits, so splits are disjoint by scene.
    Every pair depends only on ``(preset, seed, location, index in location)``, never on
    ``batch_size``. Classes are balanced within each basic location; limited-view locations
    are half ML, half MR.

    Yields:
      dicts with ``OUTPUT_KEYS``: ``ground``/``aerial`` uint8 [b,h,w,3], ``label`` int32,
      ``alpha_deg`` float32, ``location`` int32, ``limited_view`` bool, all [b].
    """
    preset = get_preset(preset)
    if split not in preset.splits:
        raise ValueError(f"preset {preset.name!r} has no split {split!r}; it has {list(preset.splits)}")
    if batch_size < 1:
        raise ValueError(f"iter_split: batch_size must be >= 1, got {batch_size}")
    spec = preset.splits[split]
    config = preset.world
    root = jax.random.PRNGKey(seed)
    render = _Renderer(config, min(batch_size, 64))
    first = preset.location_offset(split)
    groups = [(np.arange(first, first + spec.basic_locations), False, spec.basic_pairs_per_location),
              (np.arange(first + spec.basic_locations, first + spec.basic_locations + spec.limited_locations),
               True, spec.limited_pairs_per_location)]
    buffer: list[dict] = []
    buffered = 0
    for locations, limited, n_pairs in groups:
        if locations.size == 0 or n_pairs == 0:
            continue
        for start in range(0, locations.size, _LOCATIONS_PER_CHUNK):
            chunk = _chunk_pairs(root, locations[start:start + _LOCATIONS_PER_CHUNK], limited, n_pairs,
                                 config, render)
            buffer.append(chunk)
            buffered += chunk["label"].shape[0]
            while buffered >= batch_size:
                merged = {k: np.concatenate([b[k] for b in buffer]) for k in OUTPUT_KEYS}
                yield {k: v[:batch_size] for k, v in merged.items()}
                buffer = [{k: v[batch_size:] for k, v in merged.items()}]
                buffered -= batch_size
    if buffered:
        yield {k: np.concatenate([b[k] for b in buffer]) for k in OUTPUT_KEYS}
