"""The synthetic world: determinism, geometry, limited view, splits, compile-once, errors."""

import dataclasses
import logging

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtrail import checks, world
from jaxtrail.labels import GS, ML, MR
from jaxtrail.world import pairs, reference
from jaxtrail.world.render import pair_cameras

#: Compile- or render-bound: in the whole suite, not in the fast tier (pytest -m "not slow").
pytestmark = pytest.mark.slow

SIZE = (24, 24)
CONFIG = world.WorldConfig(image_size=SIZE)
TINY = world.Preset(
    name="tiny",
    world=CONFIG,
    splits={"train": world.SplitSpec(3, 9, 1, 8), "fusion": world.SplitSpec(1, 6, 1, 4),
            "test": world.SplitSpec(2, 9, 2, 6)},
)


@pytest.fixture(scope="module")
def sample():
    return jax.device_get(world.sample_pairs(jax.random.PRNGKey(0), 12, CONFIG, pairs_per_location=4,
                                             limited_view_fraction=0.5))


@pytest.fixture(scope="module")
def tiny_splits():
    return {split: list(world.iter_split(TINY, split, seed=0, batch_size=16)) for split in TINY.splits}


def _cat(batches):
    return {k: np.concatenate([b[k] for b in batches]) for k in batches[0]}


def test_shapes_and_dtypes(sample):
    assert sample["ground"].shape == (12, *SIZE, 3) and sample["ground"].dtype == np.uint8
    assert sample["aerial"].shape == (12, *SIZE, 3) and sample["aerial"].dtype == np.uint8
    assert sample["label"].dtype == np.int32 and sample["alpha_deg"].dtype == np.float32
    assert sample["location"].tolist() == [0] * 4 + [1] * 4 + [2] * 4
    assert sample["limited_view"].dtype == bool
    # The images are not blank: a real scene with texture.
    assert sample["ground"].std() > 10 and sample["aerial"].std() > 10


def test_same_key_same_bytes_other_key_other_bytes(sample):
    again = jax.device_get(world.sample_pairs(jax.random.PRNGKey(0), 12, CONFIG, pairs_per_location=4,
                                              limited_view_fraction=0.5))
    for k in ("ground", "aerial", "label", "alpha_deg", "limited_view"):
        np.testing.assert_array_equal(sample[k], again[k])
    other = jax.device_get(world.sample_pairs(jax.random.PRNGKey(1), 12, CONFIG, pairs_per_location=4,
                                              limited_view_fraction=0.5))
    assert not np.array_equal(sample["ground"], other["ground"])


def test_a_size_in_a_compiled_bucket_compiles_nothing_and_renders_the_same_pairs(sample):
    """11 pairs render in 12's bucket (world.pairs.size_bucket): the module's program again,
    and the first 11 of its pairs; every draw is indexed by the pair, so the prefix is what
    11 alone would draw."""
    assert [pairs.size_bucket(n) for n in (8, 9, 11, 12, 17, 33, 65)] == [8, 10, 12, 12, 20, 40, 80]
    messages = []
    handler = logging.Handler()
    handler.emit = lambda record: messages.append(record.getMessage())
    logging.getLogger("jax").addHandler(handler)
    try:
        with jax.log_compiles(True):  # JAX logs every trace and compile of a jitted function
            fewer = jax.device_get(world.sample_pairs(jax.random.PRNGKey(0), 11, CONFIG, pairs_per_location=4,
                                                      limited_view_fraction=0.5))
    finally:
        logging.getLogger("jax").removeHandler(handler)
    assert not [m for m in messages if "_sample_pairs" in m]
    assert fewer["ground"].shape == (11, *SIZE, 3) and fewer["pose"].yaw_offset.shape == (11,)
    for k in ("ground", "aerial", "label", "alpha_deg", "limited_view", "location"):
        np.testing.assert_array_equal(fewer[k], sample[k][:11])
    key = jax.random.PRNGKey(3)  # the draws' prefix property the padding relies on
    np.testing.assert_array_equal(jax.random.key_data(jax.random.split(key, 11)),
                                  jax.random.key_data(jax.random.split(key, 12))[:11])
    np.testing.assert_array_equal(jax.random.uniform(key, (11,)), jax.random.uniform(key, (12,))[:11])


def _alpha_from_geometry(scene, pose, lookahead_m):
    """alpha (from the aerial robot's axis) recomputed from the scene and pose with plain NumPy: arclength from the
    vertices, our own interpolation, the segment direction from the vertices (not the
    scene's headings)."""
    c = np.asarray(scene.centreline, np.float64)
    seg = np.diff(c, axis=0)
    arclength = np.concatenate([[0.0], np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))])

    def point(s):
        return np.array([np.interp(s, arclength, c[:, 0]), np.interp(s, arclength, c[:, 1])])

    s = float(pose.s)
    i = min(int(np.searchsorted(arclength, s, side="right")) - 1, len(seg) - 1)
    direction = seg[i] / np.hypot(*seg[i])
    left = np.array([-direction[1], direction[0]])
    position = point(s) + float(pose.lateral) * left
    yaw = np.arctan2(direction[1], direction[0]) + float(pose.aerial_yaw_offset)  # the label: the aerial's
    to_target = point(s + lookahead_m) - position
    bearing = np.arctan2(to_target[1], to_target[0])
    alpha = (np.degrees(yaw - bearing) + 180.0) % 360.0 - 180.0
    # Positive alpha = the target lies right of the optical axis.
    right = np.array([np.sin(yaw), -np.cos(yaw)])
    return alpha, float(to_target @ right)


def test_alpha_follows_the_geometry(sample):
    key = jax.random.PRNGKey(0)
    k_scene = jax.random.split(key, 5)[0]
    scenes = jax.device_get(pairs._sample_scenes(jax.random.split(k_scene, 3), CONFIG))
    for i in range(len(sample["label"])):
        scene = jax.tree.map(lambda x: x[sample["location"][i]], scenes)
        pose = jax.tree.map(lambda x: x[i], sample["pose"])
        alpha, rightward = _alpha_from_geometry(scene, pose, CONFIG.lookahead_m)
        np.testing.assert_allclose(sample["alpha_deg"][i], alpha, atol=0.05)
        if abs(alpha) > 0.5:
            assert np.sign(alpha) == np.sign(rightward)
    # The label from alpha by SPEC section 1's rule, written out here (beta = 15).
    a = sample["alpha_deg"]
    expected = np.where(a < -15.0, ML, np.where(a > 15.0, MR, GS))
    np.testing.assert_array_equal(sample["label"], expected)


def test_labels_at_the_class_boundaries():
    # "Just beyond" is 0.001 deg: labels.wrap_degrees works in float32 around 180 deg,
    # where one ulp is 1.5e-5 deg, so a 1-ulp step past 15 is wrapped back onto 15.
    alpha = np.array([-89.0, -15.001, -15.0, 0.0, 15.0, 15.001, 89.0], np.float32)
    np.testing.assert_array_equal(world.labels_from_alpha(alpha, CONFIG), [ML, ML, GS, GS, GS, MR, MR])
    np.testing.assert_array_equal(np.asarray(world.labels_from_alpha(jnp.asarray(alpha), CONFIG)),
                                  [ML, ML, GS, GS, GS, MR, MR])


def test_ground_robot_projects_to_bottom_centre_of_aerial_image():
    key = jax.random.PRNGKey(3)
    scenes = pairs._sample_scenes(jax.random.split(key, 5), CONFIG)
    poses, _ = pairs._sample_poses(jax.random.split(key, 5), scenes, False, jnp.ones(5), CONFIG)
    for i in range(5):
        scene = jax.tree.map(lambda x: x[i], scenes)
        pose = jax.tree.map(lambda x: x[i], poses)
        position, yaw, _ = world.pose_geometry(scene, pose, CONFIG)
        ground_cam, aerial_cam = pair_cameras(jnp, position, yaw, pose.aerial_height, pose.aerial_back, CONFIG)
        robot = jnp.array([position[0], position[1], 0.0])
        row, col, depth = world.project(jnp, aerial_cam, robot, *SIZE)
        assert float(depth) > 0
        np.testing.assert_allclose(float(col), SIZE[1] / 2, atol=1e-3)
        np.testing.assert_allclose(float(row), CONFIG.aerial_robot_row * SIZE[0], atol=1e-3)
        # Both cameras face the same way.
        np.testing.assert_allclose(ground_cam.right, aerial_cam.right, atol=1e-6)
        assert 3.2 <= float(aerial_cam.origin[2]) <= 4.7
        np.testing.assert_allclose(float(ground_cam.origin[2]), 1.7)


def _limited_split(mode: str, locations: int = 4, pairs_per_location: int = 20):
    preset = world.Preset(name=f"lv-{mode}", world=dataclasses.replace(CONFIG, limited_view_aerial=mode),
                          splits={"test": world.SplitSpec(0, 1, locations, pairs_per_location)})
    return _cat(list(world.iter_split(preset, "test", batch_size=16)))  # tiny_splits' compiled size


@pytest.mark.parametrize("mode", ["basic", "turned"])
def test_limited_view_poses_turn_the_ground_robot_and_keep_the_aerial_one_basic(mode):
    """The papers' collection ("basic"): the ground robot turned 60-82 degrees to one side,
    the aerial robot in a basic pose of the same side (30 degrees, the world's jitter); the
    label is the side's instruction, from the aerial robot's axis. "turned": both turn."""
    config = dataclasses.replace(CONFIG, limited_view_aerial=mode)
    key = jax.random.PRNGKey(5)
    n = 64
    scenes = pairs._sample_scenes(jax.random.split(key, n), config)
    side = jnp.where(jnp.arange(n) % 2 == 0, 1.0, -1.0)
    poses, labels = jax.device_get(pairs._sample_poses(jax.random.split(key, n), scenes, True, side, config))
    ground = np.rad2deg(poses.yaw_offset) * np.asarray(side)
    aerial = np.rad2deg(poses.aerial_yaw_offset) * np.asarray(side)
    assert np.all((ground >= 60.0 - 1e-3) & (ground <= 82.0 + 1e-3))
    if mode == "basic":
        jitter = CONFIG.yaw_jitter_deg
        assert np.all(np.abs(aerial - 30.0) <= 5 * jitter) and abs(np.mean(aerial) - 30.0) < 3 * jitter / np.sqrt(n)
        assert np.std(aerial) == pytest.approx(jitter, rel=0.3)
    else:
        np.testing.assert_array_equal(poses.aerial_yaw_offset, poses.yaw_offset)
    # Most draws get the side's instruction; the rest (a bend brings the trail ahead into GS,
    # or -1: too near a class boundary) are redrawn by the split, never the other side's.
    sided = np.where(np.asarray(side) > 0, MR, ML)
    assert np.all((labels == sided) | (labels == -1) | (labels == GS))
    assert np.mean(labels == sided) > (0.6 if mode == "basic" else 0.95)


def test_limited_view_pairs_of_the_papers_collection_show_the_trail_to_the_aerial_robot():
    """A split's limited-view pairs: no trail in the ground image, the side's label, and the
    aerial robot (in a basic pose) sees the trail, where the turned drone often does not."""
    seen = {}
    for mode in ("basic", "turned"):
        split = _limited_split(mode)
        assert split["limited_view"].all()
        assert np.sum(split["label"] == ML) == np.sum(split["label"] == MR) == split["label"].size // 2
        assert set(np.unique(split["label"])) == {ML, MR}
        if mode == "basic":
            # The sides alternate within a location: robot turned left (MR) first.
            np.testing.assert_array_equal(split["label"][:4], [MR, ML, MR, ML])
            assert 25.0 < np.median(np.abs(split["alpha_deg"])) < 45.0  # about the basic 30 degrees
        seen[mode] = split
    # The ground robot's draws are the same in both readings; only the drone differs (a pair
    # differs where one reading redrew it: its drone's label was GS or near a boundary).
    same = np.all(seen["basic"]["ground"] == seen["turned"]["ground"], axis=(1, 2, 3))
    assert np.mean(same) > 0.5
    assert np.mean(np.abs(seen["turned"]["alpha_deg"])) > np.mean(np.abs(seen["basic"]["alpha_deg"])) + 20.0


def test_limited_view_aerial_camera_still_sees_the_robot_at_the_bottom_centre():
    config = CONFIG  # "basic": the aerial yaw differs from the ground robot's
    key = jax.random.PRNGKey(9)
    scenes = pairs._sample_scenes(jax.random.split(key, 4), config)
    poses, _ = pairs._sample_poses(jax.random.split(key, 4), scenes, True, jnp.ones(4), config)
    for i in range(4):
        scene = jax.tree.map(lambda x: x[i], scenes)
        pose = jax.tree.map(lambda x: x[i], poses)
        position, yaw, _ = world.pose_geometry(scene, pose, config)
        aerial_yaw = yaw + (pose.aerial_yaw_offset - pose.yaw_offset)
        _, aerial_cam = pair_cameras(jnp, position, yaw, pose.aerial_height, pose.aerial_back, config,
                                     aerial_yaw=aerial_yaw)
        row, col, depth = world.project(jnp, aerial_cam, jnp.array([position[0], position[1], 0.0]), *SIZE)
        assert float(depth) > 0
        np.testing.assert_allclose(float(col), SIZE[1] / 2, atol=1e-3)
        np.testing.assert_allclose(float(row), config.aerial_robot_row * SIZE[0], atol=1e-3)
        assert 20.0 < np.rad2deg(float(pose.yaw_offset - pose.aerial_yaw_offset)) < 75.0


@jax.jit
def _trail_pixels(scene, pose):
    """Counts trail pixels in the ground view rendered with a pure-red trail on pure-green
    ground, blue trees and sky, without noise, shadow or haze: an independent check of the
    renderer's count. Any red on a blue-free pixel is trail (soft edges included)."""
    config = CONFIG
    green, blue = jnp.array([0.0, 1.0, 0.0]), jnp.array([0.0, 0.0, 1.0])
    flat = scene._replace(grass_rgb=green, dry_rgb=green, dirt_rgb=jnp.array([1.0, 0.0, 0.0]),
                          trunk_rgb=blue, leaf_rgb=blue, zenith_rgb=blue, horizon_rgb=blue,
                          fog=jnp.float32(0.0), shadow_strength=jnp.float32(0.0),
                          brightness=jnp.float32(1.0), tint=jnp.ones(3))
    cfg = dataclasses.replace(config, sensor_noise=0.0)
    out = pairs.render_pair(flat, pose, jax.random.PRNGKey(0), cfg)
    g = out["ground"].astype(jnp.int32)
    return jnp.sum((g[..., 0] > 0) & (g[..., 2] == 0)), out["ground_trail_pixels"]


def test_limited_view_flag_matches_the_render():
    n = 12  # same static shape as the module's sample: no new compile
    key = jax.random.PRNGKey(7)
    out = jax.device_get(world.sample_pairs(key, n, CONFIG, pairs_per_location=4, limited_view_fraction=1.0))
    k_scene = jax.random.split(key, 5)[0]
    scenes = jax.device_get(pairs._sample_scenes(jax.random.split(k_scene, 3), CONFIG))
    flagged = 0
    for i in range(n):
        scene = jax.tree.map(lambda x: x[out["location"][i]], scenes)
        pose = jax.tree.map(lambda x: x[i], out["pose"])
        visible, counted = (int(v) for v in _trail_pixels(scene, pose))
        assert counted == out["ground_trail_pixels"][i]  # the count does not depend on colours
        assert visible <= counted  # a weight too small to round to 1/255 is still counted
        if out["limited_view"][i]:
            flagged += 1
            assert counted <= CONFIG.limited_view_max_trail_pixels
            assert out["label"][i] in (ML, MR)
        else:
            assert visible > 0
    assert flagged >= n // 3
    assert CONFIG.limited_view_max_trail_pixels == 2  # "a handful" at every image size


def test_splits_are_disjoint_by_location_and_balanced(tiny_splits):
    locations = {}
    for split, batches in tiny_splits.items():
        data = _cat(batches)
        spec = TINY.splits[split]
        assert data["label"].shape[0] == spec.size == world.split_size(TINY, split)
        assert all(b["label"].shape[0] == 16 for b in batches[:-1])
        locations[split] = set(data["location"].tolist())
        basic = ~data["limited_view"]
        counts = np.bincount(data["label"][basic], minlength=3)
        assert counts.max() - counts.min() <= spec.basic_locations  # at most one per location off
        lv = data["limited_view"]
        assert lv.sum() == spec.limited_locations * spec.limited_pairs_per_location
        assert set(data["label"][lv].tolist()) <= {ML, MR}
        assert np.sum(data["label"][lv] == ML) == np.sum(data["label"][lv] == MR)
        assert GS in data["label"][basic]
    assert not locations["train"] & locations["test"]
    assert not locations["train"] & locations["fusion"]
    assert not locations["fusion"] & locations["test"]


def test_split_is_deterministic_and_independent_of_batch_size(tiny_splits):
    again = _cat(list(world.iter_split(TINY, "test", seed=0, batch_size=5)))
    first = _cat(tiny_splits["test"])
    for k in world.OUTPUT_KEYS:
        np.testing.assert_array_equal(first[k], again[k])
    other = _cat(list(world.iter_split(TINY, "test", seed=1, batch_size=16)))
    assert not np.array_equal(first["ground"], other["ground"])


def test_no_recompile_on_second_call(tiny_splits):
    size = pairs.render_pairs._cache_size()
    list(world.iter_split(TINY, "train", seed=5, batch_size=16))
    assert pairs.render_pairs._cache_size() == size

    traced = chex.assert_max_traces(n=1)(lambda s, p, k: jax.vmap(pairs.render_pair, in_axes=(0, 0, 0, None))(s, p, k, CONFIG))
    render = jax.jit(traced)
    for seed in (0, 1):
        key = jax.random.PRNGKey(seed)
        scenes = pairs._sample_scenes(jax.random.split(key, 2), CONFIG)
        poses, _ = pairs._sample_poses(jax.random.split(key, 2), scenes, False, jnp.ones(2), CONFIG)
        jax.block_until_ready(render(scenes, poses, jax.random.split(key, 2)))


def test_numpy_reference_renders_the_same_images():
    key = jax.random.PRNGKey(11)
    scenes = jax.device_get(pairs._sample_scenes(jax.random.split(key, 2), CONFIG))
    poses, _ = jax.device_get(pairs._sample_poses(jax.random.split(key, 2), scenes, False, jnp.ones(2), CONFIG))
    # One pair with both occluders, one without: the reference draws them too.
    poses = poses._replace(bush=np.float32([[1.0, 0.3, 0.7], [0.0, 0.0, 0.0]]),
                           leaf=np.float32([[0.5, -0.1, 0.4], [0.0, 0.0, 0.0]]))
    noise_keys = jax.random.split(key, 2)
    fast = jax.device_get(world.render_pairs(scenes, poses, noise_keys, CONFIG))
    for i in range(2):
        take = lambda tree: jax.tree.map(lambda x: np.asarray(x[i]), tree)
        noise = np.asarray(jax.random.normal(noise_keys[i], (2, *SIZE, 3)))
        slow = reference.render_pair_numpy(take(scenes), take(poses), noise, CONFIG)
        for view in ("ground", "aerial"):
            diff = np.abs(slow[view].astype(int) - fast[view][i].astype(int))
            assert diff.mean() < 0.05 and diff.max() <= 2
        assert slow["label"] == fast["label"][i]


@pytest.mark.parametrize(
    "change, field",
    [({"trail_width_range": (-1.0, 2.0)}, "trail_width_range"),
     ({"image_size": (0, 24)}, "image_size"),
     ({"shadow_density": 1.5}, "shadow_density"),
     ({"limited_view_yaw_deg": (10.0, 20.0)}, "limited_view_yaw_deg"),
     ({"limited_view_aerial": "sideways"}, "limited_view_aerial")],
)
def test_bad_configs_raise_clear_errors(change, field):
    with pytest.raises(ValueError, match=field):
        world.validate(dataclasses.replace(CONFIG, **change))
    with pytest.raises(ValueError, match=field):
        world.sample_pairs(jax.random.PRNGKey(0), 2, dataclasses.replace(CONFIG, **change))


def test_empty_split_and_unknown_names_raise():
    empty = dataclasses.replace(TINY, splits={"train": world.SplitSpec(0, 10, 0, 80)})
    with pytest.raises(ValueError, match="empty"):
        list(world.iter_split(empty, "train"))
    with pytest.raises(ValueError, match="no split"):
        list(world.iter_split(TINY, "validation"))
    with pytest.raises(ValueError, match="unknown preset"):
        world.get_preset("huge")
    with pytest.raises(ValueError, match="n must be"):
        world.sample_pairs(jax.random.PRNGKey(0), 0, CONFIG)


def test_occluders_are_seen_large_by_one_camera_only():
    """The bush fills the ground view and is small from above; the foliage by the drone's
    lens fills the aerial view and is outside the ground camera's field of view."""
    key = jax.random.PRNGKey(13)
    scenes = jax.device_get(pairs._sample_scenes(jax.random.split(key, 3), CONFIG))
    poses, _ = jax.device_get(pairs._sample_poses(jax.random.split(key, 3), scenes, False, jnp.ones(3), CONFIG))
    noise = np.zeros((2, *SIZE, 3), np.float32)
    none = np.zeros(3, np.float32)
    for i in range(3):
        scene = jax.tree.map(lambda x: np.asarray(x[i]), scenes)
        pose = jax.tree.map(lambda x: np.asarray(x[i]), poses)._replace(gain=np.ones(2, np.float32))
        clear = reference.render_pair_numpy(scene, pose._replace(bush=none, leaf=none), noise, CONFIG)
        bush = reference.render_pair_numpy(scene, pose._replace(bush=np.float32([1.2, 0.0, 0.8]), leaf=none),
                                           noise, CONFIG)
        leaf = reference.render_pair_numpy(scene, pose._replace(bush=none, leaf=np.float32([0.6, 0.0, 0.45])),
                                           noise, CONFIG)
        changed = lambda a, b: np.mean(np.any(a != b, axis=-1))
        assert changed(bush["ground"], clear["ground"]) > 0.3
        assert changed(bush["aerial"], clear["aerial"]) < 0.15
        assert changed(leaf["aerial"], clear["aerial"]) > 0.3
        assert changed(leaf["ground"], clear["ground"]) == 0.0
        assert bush["label"] == leaf["label"] == clear["label"]


def test_each_camera_has_its_own_exposure():
    key = jax.random.PRNGKey(17)
    scenes = pairs._sample_scenes(jax.random.split(key, 256), CONFIG)
    poses, _ = jax.device_get(pairs._sample_poses(jax.random.split(key, 256), scenes, False, jnp.ones(256), CONFIG))
    log_gain = np.log(poses.gain)
    np.testing.assert_allclose(log_gain.std(axis=0), CONFIG.exposure_sigma, rtol=0.15)
    assert abs(np.corrcoef(log_gain.T)[0, 1]) < 0.15  # drawn per camera, independently


def test_a_grid_of_world_conditions_renders_in_one_call_as_separate_renders():
    config = world.default_config()
    knobs = {"sensor_noise": [0.0, 0.12], "trail_contrast": [0.4, 0.85]}
    grid = world.sample_pairs_over(jax.random.key(4), 6, knobs, config)
    assert grid["ground"].shape == (4, 6, 48, 48, 3)
    np.testing.assert_allclose(grid["knobs"]["sensor_noise"], [0.0, 0.0, 0.12, 0.12])
    np.testing.assert_allclose(grid["knobs"]["trail_contrast"], [0.4, 0.85, 0.4, 0.85])
    # Two opposite corners of the grid rendered alone (each alone is a compile of its own): every
    # knob at both of its values, and the grid's order (noise outer) from the knobs' columns above.
    for g, (noise, contrast) in [(0, (0.0, 0.4)), (3, (0.12, 0.85))]:
        alone = world.sample_pairs(jax.random.key(4), 6, dataclasses.replace(config, sensor_noise=noise,
                                                                              trail_contrast=contrast))
        for key in ("ground", "aerial", "label"):
            difference = np.abs(np.asarray(alone[key], np.int32) - np.asarray(grid[key][g], np.int32))
            assert difference.max() <= 1, (g, key)  # a traced value may round one grey level apart
    compiled = pairs._sample_pairs_over._cache_size()
    world.sample_pairs_over(jax.random.key(4), 6, {"sensor_noise": [0.05, 0.3], "trail_contrast": [0.5, 0.6]},
                            config)
    assert pairs._sample_pairs_over._cache_size() == compiled  # new values: no new compile
    with pytest.raises(ValueError, match="'image_size'.*cannot be swept"):
        world.sample_pairs_over(jax.random.key(0), 2, {"image_size": [32]})
    with pytest.raises(ValueError, match="WorldConfig.sensor_noise"):
        world.sample_pairs_over(jax.random.key(0), 2, {"sensor_noise": [0.1, -1.0]})


def test_renders_that_cannot_fit_are_refused_with_the_estimate(monkeypatch):
    """An image size or a pair count whose renders cannot fit is refused before the render
    runs, with XLA's estimate and how many pairs would fit (here: with 1 KiB free)."""
    corner = dataclasses.replace(world.default_config(), sensor_noise=0.0, trail_contrast=0.4)  # compiled above
    monkeypatch.setattr(checks, "available_memory", lambda device=None: 1024)
    with pytest.raises(ValueError, match=r"sample_pairs: n at 48x48: 6 pair\(s\) in one compiled call need about "
                                         r".* at most about 0 fit: render fewer pairs a call \(n\) or smaller"):
        world.sample_pairs(jax.random.key(4), 6, corner)
