"""No label leak in limited-view ground images: the scenery carries no side cue.

A limited-view ground image shows no trail, so a classifier should not tell ML from MR
from it. The probe (``jaxtrail.world.probe``) is a linear classifier on 8x8 thumbnails,
cross-validated with folds disjoint by location. Measured at 24x24 on the 1,600 pairs
below: 56.9% with the old corridor of trees along the trail (59.8% on 3,200 pairs of
another seed; 56.9% at 48x48), 48.4% with the uniform forest (48.4% on 3,200 pairs of
seed 1, 48.1% at 48x48), and with the calibrated world's occluders and exposures 51.7%
(50.3% on 3,200 pairs of seed 1, 51.1% at 48x48 seed 2). On the aerial images of the same
pairs, which show the trail: 97% before calibration, 90-92% after (the aerial camera's
foliage hides some views). See ``jaxtrail/world/config.py`` (``tree_density``).
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtrail import world
from jaxtrail.labels import ML, MR
from jaxtrail.world import pairs, probe
from jaxtrail.world.render import pair_cameras
from jaxtrail.world.geometry import polyline_distance
from jaxtrail.world.scene import forest_box

#: Compile- or render-bound: in the whole suite, not in the fast tier (pytest -m "not slow").
pytestmark = pytest.mark.slow

CONFIG = world.WorldConfig(image_size=(24, 24))
LOCATIONS, PAIRS = 40, 40  # 1,600 limited-view pairs, 8 test locations per fold


@pytest.fixture(scope="module")
def limited():
    preset = probe.limited_view_preset(CONFIG, LOCATIONS, PAIRS)
    batches = list(world.iter_split(preset, "train", seed=0, batch_size=64))
    return {k: np.concatenate([b[k] for b in batches]) for k in batches[0]}


def test_probe_set_is_balanced_limited_view(limited):
    assert limited["label"].size == LOCATIONS * PAIRS >= 1500
    assert limited["limited_view"].all()
    assert np.sum(limited["label"] == ML) == np.sum(limited["label"] == MR) == LOCATIONS * PAIRS // 2
    assert len(np.unique(limited["location"])) == LOCATIONS


def test_ground_images_do_not_tell_the_side(limited):
    accuracy, folds = probe.side_probe(limited["ground"], limited["label"], limited["location"])
    assert 0.47 <= accuracy <= 0.53, (accuracy, folds)


def test_the_probe_has_power_on_the_aerial_images(limited):
    # The same pairs seen from above show the trail: the same probe must find the side.
    accuracy, folds = probe.side_probe(limited["aerial"], limited["label"], limited["location"])
    assert accuracy >= 0.75, (accuracy, folds)


def test_the_probe_finds_a_planted_side_cue(limited):
    # Power against a cue as weak as the old corridor's: darken the side of the image the
    # trail is on by 3 grey levels. The probe must see it (the old layout scored 57-60%).
    ground = limited["ground"].astype(np.int16)
    width = ground.shape[2]
    trail_right = limited["label"] == MR
    cue = np.zeros_like(ground)
    cue[trail_right, :, width // 2:] = -3
    cue[~trail_right, :, :width // 2] = -3
    planted = np.clip(ground + cue, 0, 255).astype(np.uint8)
    accuracy, _ = probe.side_probe(planted, limited["label"], limited["location"])
    assert accuracy >= 0.56, accuracy


def test_forest_reaches_past_every_limited_view_focus():
    """The renderer draws the ``trees_per_camera`` trees nearest a point 8 m in front of
    the camera; for sideways poses those must never be cut off by the forest box's edge."""
    config = CONFIG
    n_scenes, n_poses = 200, 4
    key = jax.random.PRNGKey(42)
    scenes = pairs._sample_scenes(jax.random.split(key, n_scenes), config)
    pair_scenes = jax.tree.map(lambda x: jnp.repeat(x, n_poses, axis=0), scenes)
    side = jnp.tile(jnp.array([1.0, -1.0]), n_scenes * n_poses // 2)
    poses, _ = pairs._sample_poses(jax.random.split(key, n_scenes * n_poses), pair_scenes, True, side, config)

    @jax.jit
    def margins(scene, pose):
        position, yaw, _ = world.pose_geometry(scene, pose, config)
        ground, _ = pair_cameras(jnp, position, yaw, pose.aerial_height, pose.aerial_back, config)
        focus = ground.origin[:2] + 8.0 * ground.forward[:2]
        origin, axes, lo, hi = forest_box(scene.centreline, scene.branch, scene.branch_on,
                                          config.forest_margin_m, jnp.float32(0.0))
        local = axes @ (focus - origin)
        to_edge = jnp.min(jnp.minimum(local - lo, hi - local))
        d = jnp.sqrt(jnp.sum((scene.tree_xy - focus[None, :]) ** 2, axis=-1))
        d = jnp.where(scene.tree_on, d, jnp.inf)
        kth = -jax.lax.top_k(-d, config.trees_per_camera)[0][-1]
        return to_edge, kth

    to_edge, kth = jax.device_get(jax.vmap(margins)(pair_scenes, poses))
    assert np.all(np.isfinite(kth))
    # Every drawn tree lies inside the box, with room to spare.
    assert np.all(kth + 3.0 < to_edge), (np.min(to_edge - kth), np.max(kth))


def test_forest_density_does_not_fall_off_away_from_the_trail():
    """Trees per square metre 3-8, 8-14 and 14-20 m from the trail are the same (the old
    corridor's fell off exponentially): tree counts per band against the band's share of
    the forest box, measured with uniform random points."""
    config = CONFIG
    n_scenes = 32
    scenes = jax.device_get(pairs._sample_scenes(jax.random.split(jax.random.PRNGKey(5), n_scenes), config))
    rng = np.random.default_rng(0)
    edges = np.array([3.0, 8.0, 14.0, 20.0])
    trees = np.zeros(3)
    expected = np.zeros(3)
    for j in range(n_scenes):
        scene = jax.tree.map(lambda x: x[j], scenes)
        origin, axes, lo, hi = (np.asarray(v) for v in forest_box(
            jnp.asarray(scene.centreline), jnp.asarray(scene.branch), jnp.asarray(scene.branch_on),
            config.forest_margin_m, jnp.float32(0.0)))
        xy = scene.tree_xy[scene.tree_on]
        ab = lo[None, :] + (hi - lo)[None, :] * rng.random((4000, 2))
        uniform = origin[None, :] + ab @ axes
        d_tree = polyline_distance(np, xy, scene.centreline)
        d_uniform = polyline_distance(np, uniform, scene.centreline)
        if scene.branch_on:  # keep away from the branch as well: measure the trail's bands only
            far = polyline_distance(np, xy, scene.branch) > 3.0
            d_tree = d_tree[far]
            d_uniform = d_uniform[polyline_distance(np, uniform, scene.branch) > 3.0]
        counts, share = np.histogram(d_tree, edges)[0], np.histogram(d_uniform, edges)[0]
        trees += counts
        expected += share / share.sum() * counts.sum()  # the same trees spread uniformly
    ratio = trees / expected
    assert trees.min() > 1000
    np.testing.assert_allclose(ratio, 1.0, atol=0.08)


def test_bad_forest_knobs_raise():
    with pytest.raises(ValueError, match="forest_margin_m"):
        world.validate(dataclasses.replace(CONFIG, forest_margin_m=-1.0))
    with pytest.raises(ValueError, match="limited_view_max_trail_pixels"):
        world.validate(dataclasses.replace(CONFIG, limited_view_max_trail_pixels=-1))
