"""The synthetic world: determinism, geometry, limited view, splits, compile-once, errors."""

import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtrail import world
from jaxtrail.labels import GS, ML, MR
from jaxtrail.world import pairs, reference
from jaxtrail.world.render import pair_cameras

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


def test_label_follows_alpha(sample):
    np.testing.assert_array_equal(sample["label"], world.labels_from_alpha(sample["alpha_deg"], CONFIG))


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


@jax.jit
def _trail_pixels(scene, pose):
    """Counts trail pixels in the ground view rendered with a pure-red trail on pure-green
    ground, without noise, shadow or haze: an independent check of the renderer's flag."""
    config = CONFIG
    flat = scene._replace(grass_rgb=jnp.array([0.0, 1.0, 0.0]), dry_rgb=jnp.array([0.0, 1.0, 0.0]),
                          dirt_rgb=jnp.array([1.0, 0.0, 0.0]), fog=jnp.float32(0.0),
                          shadow_strength=jnp.float32(0.0), brightness=jnp.float32(1.0),
                          tint=jnp.ones(3))
    cfg = dataclasses.replace(config, sensor_noise=0.0)
    out = pairs.render_pair(flat, pose, jax.random.PRNGKey(0), cfg)
    g = out["ground"].astype(jnp.int32)
    return jnp.sum((g[..., 0] > g[..., 1] + 20) & (g[..., 0] > 40))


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
        visible = int(_trail_pixels(scene, pose))
        if out["limited_view"][i]:
            flagged += 1
            assert visible <= CONFIG.limited_view_max_trail_fraction * SIZE[0] * SIZE[1]
            assert out["label"][i] in (ML, MR)
        else:
            assert visible > 0
    assert flagged >= n // 3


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
     ({"limited_view_yaw_deg": (10.0, 20.0)}, "limited_view_yaw_deg")],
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
