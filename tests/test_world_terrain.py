"""Hilly terrain (``jaxtrail.world.terrain``): flat worlds unchanged, the height field,
the ray march, the cameras riding the terrain, and rendering with hills."""

import dataclasses
import functools
from pathlib import Path

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtrail import world
from jaxtrail.world import terrain
from jaxtrail.world.geometry import Camera
from jaxtrail.world.render import pair_cameras, render_view, to_uint8
from jaxtrail.world.terrain import terrain_cameras
from helpers import assert_images_close, image_difference

#: Compile- or render-bound: in the whole suite, not in the fast tier (pytest -m "not slow").
pytestmark = pytest.mark.slow

# The flat world's images, stored: ``sample_pairs(PRNGKey(0), 8)`` and pairs 32-63 of the
# quick test split's first batch (the half whose aerial images move when XLA:CPU compiles
# without FMA), ground and aerial, uint8, under this suite's JAX settings (conftest.py).
# Recorded at 74d24a0 on an AMD EPYC (AVX2 + FMA), where they are byte-identical to the
# render of 420eb87, the world before terrain. They replace sha256 goldens of those bytes:
# on another CPU type XLA:CPU rounds differently, and the split's aerial hash did not hold.
# Regenerate by hand only, after a change that is meant to alter the flat world:
#     python tests/test_world_terrain.py
# (it prints how far the new render is from the old reference before replacing it).
REFERENCE = Path(__file__).resolve().parent / "data" / "render_reference.npz"
REFERENCE_SPLIT_PAIRS = np.arange(32, 64)


def _flat_world_views(split_pairs) -> dict[str, np.ndarray]:
    sample = jax.device_get(world.sample_pairs(jax.random.PRNGKey(0), 8))
    batch = next(world.iter_split("quick", "test"))
    views = {f"sample_{v}": np.asarray(sample[v]) for v in ("ground", "aerial")}
    views.update({f"split_{v}": np.asarray(batch[v])[split_pairs] for v in ("ground", "aerial")})
    return views


def _load_reference(path: Path = REFERENCE) -> dict[str, np.ndarray]:
    with np.load(path) as stored:
        return {name: stored[name] for name in stored.files}


def write_render_reference(path: Path = REFERENCE) -> None:
    """Renders the flat world's reference views and writes them to ``path`` (by hand only)."""
    views = _flat_world_views(REFERENCE_SPLIT_PAIRS)
    if path.exists():
        old = _load_reference(path)
        for name, images in views.items():
            if name in old and old[name].shape == images.shape:
                print(name, image_difference(images, old[name]))
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, split_pairs=REFERENCE_SPLIT_PAIRS, **views)
    print(f"wrote {path} ({path.stat().st_size} bytes)")


def test_flat_world_renders_as_recorded():
    """A flat world (``hills=None``) renders as recorded, up to float rounding across
    machines (``helpers.assert_images_close``: at most 0.1% of a view's pixels more than 2
    grey levels off, mean difference < 0.05). On the machine that recorded the reference
    the bytes are identical; that is not asserted, since it holds only there."""
    reference = _load_reference()
    views = _flat_world_views(reference.pop("split_pairs"))
    assert sorted(views) == sorted(reference)
    for name, images in views.items():
        assert_images_close(images, reference[name], what=name)


def test_the_render_tolerance_catches_a_real_change():
    """The comparison fails on a change far smaller than a real one: a camera turned by one
    degree, an image shifted by one pixel, another pair's image, every value one grey level
    brighter. What float rounding does (values off by 1-2 levels, a pixel at an edge flipped)
    passes."""
    reference = _load_reference()
    message = r"{}: \d+\.\d{{3}}% of pixels differ by more than 2 grey levels .*max difference \d+, mean \d+\.\d{{4}}"
    # One degree: the ground camera's pitch, the aerial camera's field of view.
    config = dataclasses.replace(world.default_config(), ground_pitch_deg=11.0, aerial_hfov_deg=91.0)
    moved = jax.device_get(world.sample_pairs(jax.random.PRNGKey(0), 8, config))
    for view in ("ground", "aerial"):
        name = f"sample_{view}"
        with pytest.raises(AssertionError, match=message.format(name)):
            assert_images_close(np.asarray(moved[view]), reference[name], what=name)
    for name in ("sample_ground", "sample_aerial", "split_ground", "split_aerial"):
        images = reference[name]
        for changed in (np.roll(images, 1, axis=2), np.roll(images, 1, axis=1), np.roll(images, 1, axis=0),
                        np.minimum(images, 254) + 1):
            with pytest.raises(AssertionError, match=message.format(name)):
                assert_images_close(changed, images, what=name)
        # Float rounding: 1% of the values one or two levels off, and one pixel flipped.
        rng = np.random.default_rng(0)
        off = rng.choice([-2, -1, 0, 1, 2], images.shape, p=[0.002, 0.003, 0.99, 0.003, 0.002])
        rounded = images.astype(np.int16) + off
        rounded[0, 20, 20] = 255 - rounded[0, 20, 20]
        assert_images_close(np.clip(rounded, 0, 255).astype(np.uint8), images, what=name)
    with pytest.raises(ValueError, match="one shape"):
        assert_images_close(reference["sample_ground"][:4], reference["sample_ground"], what="sample_ground")


# ----------------------------------------------------------------------------- the height field

SIZE = (24, 24)
CONFIG = world.WorldConfig(image_size=SIZE)
GENTLE = np.float32([[10.0, 5.0, 3.0, 35.0], [-30.0, 20.0, 3.0, 45.0], [0.0, 0.0, 0.0, 0.0]])
STEEP = np.float32([[5.0, -5.0, 5.0, 15.0], [-20.0, 10.0, -3.0, 20.0]])


def test_height_is_the_sum_of_gaussians_and_the_gradient_its_derivative():
    rng = np.random.default_rng(0)
    points = rng.uniform(-60.0, 60.0, (5, 7, 2))
    for hills in (GENTLE, STEEP):
        h64 = hills.astype(np.float64)
        expected = sum(a * np.exp(-((points[..., 0] - cx) ** 2 + (points[..., 1] - cy) ** 2) / (2 * s * s))
                       for cx, cy, a, s in h64 if a != 0.0)
        np.testing.assert_allclose(terrain.height_at(np, h64, points), expected, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.asarray(terrain.height_at(jnp, jnp.asarray(hills), jnp.asarray(points, jnp.float32))),
                                   expected, atol=1e-5)
        eps = 1e-5
        numeric = np.stack([(terrain.height_at(np, h64, points + eps * e) - terrain.height_at(np, h64, points - eps * e))
                            / (2 * eps) for e in np.eye(2)], axis=-1)
        gradient = terrain.gradient_at(np, h64, points)
        assert gradient.shape == (5, 7, 2)
        np.testing.assert_allclose(gradient, numeric, atol=1e-8)
        np.testing.assert_allclose(np.asarray(terrain.gradient_at(jnp, jnp.asarray(hills), jnp.asarray(points, jnp.float32))),
                                   numeric, atol=1e-6)
    # Padding rows of zeros are no hill at all, and stay finite.
    assert np.all(terrain.height_at(np, np.zeros((3, 4), np.float32), points.astype(np.float32)) == 0.0)
    assert np.all(terrain.gradient_at(np, np.zeros((3, 4), np.float32), points.astype(np.float32)) == 0.0)


def _first_hit_dense(hills, origin, dirs, step=0.05, t_max=300.0):
    """The first terrain hit along each ray by brute force in float64: samples every
    ``step`` metres, then 50 bisections of the first bracket. ``inf`` = no hit."""
    hills, origin, dirs = (np.asarray(v, np.float64) for v in (hills, origin, dirs))

    def above(t):  # [P, n]
        p = origin[None, None, :] + t[..., None] * dirs[:, None, :]
        return p[..., 2] - terrain.height_at(np, hills, p[..., :2])

    t = np.arange(0.0, t_max + step, step)
    below = above(np.broadcast_to(t[None, :], (dirs.shape[0], t.size))) <= 0.0
    hit = below.any(axis=-1)
    first = np.argmax(below, axis=-1)
    lo, hi = t[np.maximum(first - 1, 0)][:, None], t[first][:, None]
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        up = above(mid) > 0.0
        lo, hi = np.where(up, mid, lo), np.where(up, hi, mid)
    return np.where(hit, 0.5 * (lo + hi)[:, 0], np.inf)


def _random_rays(rng, hills, n_origins, n_rays):
    """Rays from ground (1.7 m) and aerial (3-5 m) camera heights over the terrain, half of
    them between 60 deg down and 8 deg up, half grazing (within 6 deg of level)."""
    for j in range(n_origins):
        xy = rng.uniform(-40.0, 40.0, 2)
        z = terrain.height_at(np, hills.astype(np.float64), xy) + (1.7 if j % 2 == 0 else rng.uniform(3.0, 5.0))
        azimuth = rng.uniform(0.0, 2 * np.pi, n_rays)
        elevation = np.deg2rad(np.concatenate([rng.uniform(-60.0, 8.0, n_rays // 2),
                                               rng.uniform(-6.0, 6.0, n_rays - n_rays // 2)]))
        dirs = np.stack([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                         np.sin(elevation)], axis=-1)
        yield np.float32([xy[0], xy[1], z]), dirs.astype(np.float32)


def test_intersect_ground_finds_the_first_hit_to_a_centimetre():
    """Against a dense float64 march: every hit within 1 cm of the true first hit (measured:
    under a millimetre), on hills of 3 m / sigma 35-45 m and 5 m / 15 m."""
    rng = np.random.default_rng(1)
    errors, residuals, hits = [], [], 0
    for hills in (GENTLE, STEEP):
        for origin, dirs in _random_rays(rng, hills, n_origins=8, n_rays=40):
            true_t = _first_hit_dense(hills, origin, dirs)
            t = np.asarray(terrain.intersect_ground(jnp, jnp.asarray(hills), jnp.asarray(origin), jnp.asarray(dirs)))
            np.testing.assert_allclose(terrain.intersect_ground(np, hills, origin, dirs), t, rtol=1e-4, atol=1e-3)
            near = np.isfinite(true_t)
            hits += int(near.sum())
            errors.append(np.abs(t[near] - true_t[near]))
            point = origin[None, :].astype(np.float64) + t[near, None] * dirs[near].astype(np.float64)
            residuals.append(np.abs(point[:, 2] - terrain.height_at(np, hills.astype(np.float64), point[:, :2])))
            # Rays that miss within the march: the z = 0 far field if they come down, else none.
            far = ~near
            dz = dirs[far, 2]
            expected = np.where(dz < -1e-4, -origin[2] / np.minimum(dz, -1e-4), terrain._INF)
            np.testing.assert_allclose(t[far], expected, rtol=1e-5)
    assert hits > 400
    assert np.concatenate(errors).max() < 0.01
    assert np.concatenate(residuals).max() < 0.01


def test_intersect_ground_on_zero_hills_is_the_plane():
    rng = np.random.default_rng(2)
    for origin, dirs in _random_rays(rng, STEEP, n_origins=2, n_rays=64):
        origin = origin * np.float32([1.0, 1.0, 0.0]) + np.float32([0.0, 0.0, 1.7])
        t = np.asarray(terrain.intersect_ground(jnp, jnp.zeros((2, 4)), jnp.asarray(origin), jnp.asarray(dirs)))
        dz = dirs[:, 2]
        plane = np.where(dz < -1e-4, -origin[2] / np.minimum(dz, -1e-4), terrain._INF)
        np.testing.assert_allclose(t, plane, rtol=1e-5)


# ----------------------------------------------------------------------------- cameras

def _assert_cameras_close(got, want, atol=1e-5):
    for name, g, w in zip(Camera._fields, got, want):
        np.testing.assert_allclose(np.asarray(g), np.asarray(w), atol=atol, err_msg=name)


def test_terrain_cameras_on_flat_ground_are_pair_cameras():
    flat = np.float32([[12.0, -3.0, 0.0, 30.0], [0.0, 0.0, 0.0, 0.0]])
    for xy, yaw, height, back in [((1.5, -2.0), 0.3, 3.9, 0.6), ((-4.0, 7.0), -2.5, 4.6, 0.0)]:
        ground_xy = jnp.asarray(xy, jnp.float32)
        yaw, height, back = jnp.float32(yaw), jnp.float32(height), jnp.float32(back)
        aerial_xy = ground_xy - back * jnp.stack([jnp.cos(yaw), jnp.sin(yaw)])
        for hills in (flat, np.zeros((0, 4), np.float32)):
            got = terrain_cameras(jnp, jnp.asarray(hills), ground_xy, yaw, aerial_xy, yaw, height, CONFIG)
            want = pair_cameras(jnp, ground_xy, yaw, height, back, CONFIG)
            for g, w in zip(got, want):
                _assert_cameras_close(g, w)


def test_terrain_cameras_ride_the_terrain():
    """On a hill's flank: the ground camera stands on the terrain and keeps its pitch
    relative to the slope along its heading (uphill it looks up); the aerial camera holds
    its height over the ground beneath it and sees the robot's ground point at the
    centre of the row ``aerial_robot_row``, also with the drone off to one side."""
    hills = jnp.asarray(STEEP)
    for xy, yaw, aerial_offset, turn in [((-10.0, -5.0), 0.0, (-0.8, 0.0), 0.0),
                                         ((5.0, 10.0), -np.pi / 2, (1.5, 12.0), 0.2),
                                         ((20.0, -5.0), np.pi, (21.0, -3.0), -0.3)]:
        ground_xy = jnp.asarray(xy, jnp.float32)
        aerial_xy = ground_xy + jnp.asarray(aerial_offset, jnp.float32)
        aerial_yaw = jnp.arctan2(ground_xy[1] - aerial_xy[1], ground_xy[0] - aerial_xy[0]) + turn
        ground, aerial = terrain_cameras(jnp, hills, ground_xy, jnp.float32(yaw), aerial_xy, aerial_yaw,
                                         jnp.float32(4.0), CONFIG)
        h = float(terrain.height_at(jnp, hills, ground_xy))
        np.testing.assert_allclose(float(ground.origin[2]), h + CONFIG.ground_height, atol=1e-5)
        slope = float(jnp.sum(terrain.gradient_at(jnp, hills, ground_xy) * jnp.stack([jnp.cos(yaw), jnp.sin(yaw)])))
        assert abs(slope) > 0.05  # a real slope
        elevation = np.arcsin(float(ground.forward[2]))
        np.testing.assert_allclose(elevation, np.arctan(slope) - np.deg2rad(CONFIG.ground_pitch_deg), atol=1e-5)
        np.testing.assert_allclose(float(aerial.origin[2]), float(terrain.height_at(jnp, hills, aerial_xy)) + 4.0,
                                   atol=1e-5)
        robot = jnp.stack([ground_xy[0], ground_xy[1], jnp.float32(h)])
        row, col, depth = world.project(jnp, aerial, robot, *SIZE)
        assert float(depth) > 0
        np.testing.assert_allclose(float(row), CONFIG.aerial_robot_row * SIZE[0], atol=1e-3)
        if turn == 0.0:  # the drone facing the robot: the robot at the centre column
            np.testing.assert_allclose(float(col), SIZE[1] / 2, atol=1e-3)


# ----------------------------------------------------------------------------- rendering

@pytest.fixture(scope="module")
def view():
    """A scene of the default world (48x48) and one pair's cameras and occluders on flat ground."""
    from jaxtrail.world import pairs

    config = world.default_config()
    key = jax.random.PRNGKey(7)
    scenes = pairs._sample_scenes(jax.random.split(key, 1), config)
    poses, _ = pairs._sample_poses(jax.random.split(key, 1), scenes, False, jnp.ones(1), config)
    scene, pose = jax.tree.map(lambda x: x[0], (scenes, poses))
    position, yaw, _ = world.pose_geometry(scene, pose, config)
    scene = pairs.windowed_scene(scene, pose, config)
    pose = pose._replace(bush=jnp.float32([1.5, 0.3, 0.6]))
    cameras = pair_cameras(jnp, position, yaw, pose.aerial_height, pose.aerial_back, config)
    occluders = pairs.pair_occluders(jnp, pose, *cameras)
    return config, scene, position, yaw, cameras, occluders


@functools.partial(jax.jit, static_argnames=("config",))
def _render(config, scene, camera, occluders=None, hills=None):
    """One noiseless view (compiled once per config and presence of occluders and hills)."""
    noise = jnp.zeros((*config.image_size, 3))
    return render_view(jnp, scene, camera, noise, config, 1.0, occluders, hills)


def test_zero_hills_render_as_the_flat_world(view):
    config, scene, _, _, cameras, occluders = view
    for camera in cameras:
        flat, flat_trail = _render(config, scene, camera, occluders)
        level, level_trail = _render(config, scene, camera, occluders, jnp.asarray(GENTLE) * jnp.float32([[1, 1, 0, 1]]))
        np.testing.assert_allclose(np.asarray(level), np.asarray(flat), atol=2e-4)
        assert int(level_trail) == int(flat_trail)


def test_a_hill_ahead_hides_the_sky_up_to_its_silhouette(view):
    """A ground camera facing a 5 m hill 40 m ahead: ground now fills the image up to the
    hill's silhouette, the steepest line of sight from the camera to the terrain along its
    heading (within a pixel), where flat ground stops at the horizon below it."""
    config, scene, position, yaw, _, _ = view
    height, width = config.image_size
    heading = jnp.stack([jnp.cos(yaw), jnp.sin(yaw)])
    hills = jnp.concatenate([position + 40.0 * heading, jnp.float32([5.0, 15.0])])[None, :]
    ground, _ = terrain_cameras(jnp, hills, position, yaw, position, yaw, jnp.float32(4.0), config)
    # No trees, no haze.
    plain = _painted(scene)._replace(tree_on=jnp.zeros_like(scene.tree_on))
    is_ground = lambda rgb: _classes(rgb) == 0
    hilly = is_ground(_render(config, plain, ground, hills=hills)[0])
    flat = is_ground(_render(config, plain, ground)[0])
    assert hilly.sum() > flat.sum() + width
    assert np.all(hilly | ~flat)  # the hill only adds ground
    # The silhouette: the largest elevation angle of a terrain point along the heading.
    s = np.linspace(0.5, 300.0, 60000)
    xy = np.asarray(position, np.float64)[None, :] + s[:, None] * np.asarray(heading, np.float64)[None, :]
    rise = terrain.height_at(np, np.asarray(hills, np.float64), xy) - float(ground.origin[2])
    silhouette = np.max(np.arctan2(rise, s))
    camera_elevation = np.arcsin(float(ground.forward[2]))
    rows = 1.0 - (np.arange(height) + 0.5) / height * 2.0
    ray_elevation = camera_elevation + np.arctan(rows * float(ground.tan_half_h))
    expected = int(np.sum(ray_elevation < silhouette))
    for col in (width // 2 - 1, width // 2):
        assert abs(int(hilly[:, col].sum()) - expected) <= 1
        assert abs(int(flat[:, col].sum()) - int(np.sum(ray_elevation < 0.0))) <= 1
    assert expected >= int(np.sum(ray_elevation < 0.0)) + 3


def _classes(rgb):
    """Per pixel 0 ground, 1 trunk, 2 canopy, 3 sky for a scene painted by ``_painted``."""
    rgb = np.asarray(rgb)
    templates = np.float32([[0, 1, 0], [1, 0, 0], [0, 0, 1], [1, 1, 1]]) / np.float32([[1], [1], [1], [3]])
    chroma = rgb / np.maximum(rgb.sum(axis=-1, keepdims=True), 1e-6)
    return np.argmin(np.sum((chroma[..., None, :] - templates) ** 2, axis=-1), axis=-1)


def _painted(scene):
    """The scene with green ground, red trunks, blue canopies and a white sky, no haze."""
    green, red, blue, white = (jnp.float32(c) for c in ([0, 1, 0], [1, 0, 0], [0, 0, 1], [1, 1, 1]))
    return scene._replace(grass_rgb=green, dry_rgb=green, dirt_rgb=green, trunk_rgb=red, leaf_rgb=blue,
                          zenith_rgb=white, horizon_rgb=white, fog=jnp.float32(0.0), tint=jnp.ones(3))


def test_trees_stand_on_the_terrain(view):
    """Raising the ground around the cameras by 3 m (a hill far wider than the view) and
    the cameras with it leaves every pixel showing what it showed (ground, trunk, canopy or
    sky): the trees rise with the ground. Raising the cameras alone does not."""
    config, scene, position, _, (ground, aerial), _ = view
    scene = _painted(scene)
    dome = jnp.concatenate([position, jnp.float32([3.0, 1e4])])[None, :]  # level to 0.1 mm in view
    lift = lambda camera: camera._replace(origin=camera.origin + jnp.float32([0.0, 0.0, 3.0]))
    for camera in (ground, aerial):
        flat = _classes(_render(config, scene, camera)[0])
        assert {0, 1, 2} <= set(np.unique(flat).tolist())  # ground and trees in view
        raised = _classes(_render(config, scene, lift(camera), hills=dome)[0])
        assert np.mean(raised != flat) < 0.005
        assert np.mean(_classes(_render(config, scene, lift(camera))[0]) != flat) > 0.05


def test_numpy_renders_terrain_as_jax_does(view):
    config, scene, position, yaw, _, occluders = view
    hills = jnp.asarray(STEEP) + jnp.concatenate([position, jnp.zeros(2)])[None, :]
    cameras = terrain_cameras(jnp, hills, position, yaw, position - 0.5 * jnp.stack([jnp.cos(yaw), jnp.sin(yaw)]),
                              yaw, jnp.float32(4.0), config)
    host = lambda tree: jax.tree.map(np.asarray, tree)
    noise = np.zeros((*config.image_size, 3), np.float32)
    for camera in cameras:
        fast, fast_trail = _render(config, scene, camera, occluders, hills)
        slow, slow_trail = render_view(np, host(scene), host(camera), noise, config, 1.0, host(occluders), host(hills))
        diff = np.abs(to_uint8(np, slow).astype(int) - to_uint8(np, np.asarray(fast)).astype(int))
        assert diff.mean() < 0.05 and diff.max() <= 2
        assert abs(int(slow_trail) - int(fast_trail)) <= 2


def test_one_compiled_program_renders_any_terrain(view):
    """One compiled program renders a batch of terrains and new terrain values; each member
    equals its own render."""
    config, scene, position, yaw, _, occluders = view
    noise = jnp.zeros((*config.image_size, 3))
    behind = position - 0.5 * jnp.stack([jnp.cos(yaw), jnp.sin(yaw)])

    def one(hills):
        cameras = terrain_cameras(jnp, hills, position, yaw, behind, yaw, jnp.float32(4.0), config)
        return jnp.stack([render_view(jnp, scene, c, noise, config, 1.0, occluders, hills)[0] for c in cameras])

    render_many = jax.jit(jax.vmap(chex.assert_max_traces(one, n=1)))
    offset = jnp.concatenate([position, jnp.zeros(2)])[None, None, :]
    batch = jnp.stack([jnp.asarray(GENTLE), jnp.asarray(GENTLE) * jnp.float32([[1, 1, 0, 1]]),
                       jnp.asarray(np.concatenate([STEEP, np.zeros((1, 4), np.float32)]))]) + offset
    first = np.asarray(render_many(batch))
    second = np.asarray(render_many(batch[::-1] * jnp.float32([[[1.0, 1.0, 1.3, 1.0]]])))
    assert first.shape == (3, 2, *config.image_size, 3)
    assert not np.allclose(first[0], first[2]) and not np.allclose(first[0], second[2])
    single = jax.jit(one)
    for i in range(3):
        np.testing.assert_allclose(first[i], np.asarray(single(batch[i])), atol=1e-3)


def test_hills_of_the_wrong_shape_are_named(view):
    config, scene, position, yaw, (ground, _), _ = view
    for bad in (np.zeros(4, np.float32), np.zeros((2, 3), np.float32), [[0.0, 0.0, 1.0, 5.0]]):
        with pytest.raises(ValueError, match="hills"):
            terrain.height_at(np, bad, np.zeros((1, 2), np.float32))
        with pytest.raises(ValueError, match="hills"):
            terrain.intersect_ground(np, bad, np.zeros(3, np.float32), np.float32([[0.0, 0.0, -1.0]]))
        with pytest.raises(ValueError, match="hills"):
            terrain_cameras(jnp, bad, position, yaw, position, yaw, 4.0, config)
        with pytest.raises(ValueError, match="hills"):
            render_view(jnp, scene, ground, jnp.zeros((*config.image_size, 3)), config, hills=bad)


if __name__ == "__main__":
    import conftest  # noqa: F401  (the suite's JAX settings: the reference renders as the tests do)

    write_render_reference()
