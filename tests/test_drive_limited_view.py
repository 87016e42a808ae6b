"""The ground robot alone on a limited-view pose of the closed loop has no side cue to turn by.

A disturbance (:mod:`jaxtrail.drive.disturbances`) turns the ground robot 60 to 90 degrees
away from the trail; the trail leaves its camera's view, so nothing in its image should say
which way to turn back. Measured on the loop's own renderer (:func:`jaxtrail.drive.scenery.render_views`)
over many sceneries (seeds) and poses: the world's label-leak probe (:mod:`jaxtrail.world.probe`,
a linear classifier on thumbnails, cross-validated with folds disjoint by scenery) tells the
right way to turn no better than chance from the ground image, while from the same robot
turned only 20 to 35 degrees (the trail in view) it tells it well, so the probe has power.
A linear probe bounds what a classifier can learn from the image's layout, not every
classifier; the drive stage's own ground-alone rows (REPORT.md's paired tables) show what the
run's CNN does. Measured at 16x16 (2026-12-20): 44.1% turned 60-90 degrees and 86.8% turned 20-35
on the 288 poses below; 46.4% and 89.3% on 384 (16 sceneries).
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtrail import drive, world
from jaxtrail.drive import scenery
from jaxtrail.world import probe

#: Compile- or render-bound: in the whole suite, not in the fast tier (pytest -m "not slow").
pytestmark = pytest.mark.slow

CONFIG = world.WorldConfig(image_size=(16, 16))
SCENERIES, POSES = 12, 24  # 288 poses, about half turned each way


def _one(sc, xy, yaw, drone, s, key):
    station = drive.Station()
    return scenery.render_views(sc, xy, yaw, drone, jnp.float32(0.0), station.height_m, s, key, CONFIG, flat=True)[0]


_RENDER = jax.jit(jax.vmap(jax.vmap(_one, in_axes=(None, 0, 0, 0, 0, 0))))


@functools.lru_cache(maxsize=1)
def _sceneries():
    """straight100's scenery of ``SCENERIES`` seeds, padded to one shape and stacked."""
    course = drive.course("straight100")
    sceneries = [scenery.course_scenery(jax.random.key(100 + g), course, CONFIG) for g in range(SCENERIES)]
    trees = max(int(s.scene.tree_xy.shape[0]) for s in sceneries)
    vertices = int(sceneries[0].scene.centreline.shape[0])
    return jax.tree.map(lambda *x: jnp.stack(x), *[scenery.pad(s, vertices, trees, 0) for s in sceneries])


def _views(low_deg: float, high_deg: float):
    """Ground images of robots on straight100 (heading +x) turned ``low_deg``..``high_deg`` to a
    random side, their drones on the station they had before the turn; the side (1: turned left,
    so the trail lies to the right and MR is the right way to turn) and each image's scenery."""
    u = jax.random.uniform(jax.random.key(7), (SCENERIES, POSES, 4))
    s = 20.0 + 60.0 * u[..., 0]
    side = jnp.where(u[..., 1] < 0.5, 1.0, -1.0)
    yaw = side * jnp.deg2rad(low_deg + (high_deg - low_deg) * u[..., 2])
    robot = jnp.stack([s, u[..., 3] - 0.5], axis=-1)
    drone = robot - jnp.asarray([drive.Station().back_m, 0.0])[None, None]
    keys = jax.random.split(jax.random.key(8), SCENERIES * POSES).reshape(SCENERIES, POSES)
    images = np.asarray(_RENDER(_sceneries(), robot, yaw, drone, s, keys)).reshape(-1, *CONFIG.image_size, 3)
    groups = np.repeat(np.arange(SCENERIES), POSES)
    return images, (np.asarray(side).reshape(-1) > 0).astype(np.int32), groups


def test_the_ground_robot_alone_on_a_limited_view_pose_has_no_better_than_chance_of_turning_the_right_way():
    images, right_is_mr, groups = _views(60.0, 90.0)
    assert 0.35 < right_is_mr.mean() < 0.65
    accuracy, _ = probe.side_probe(images, right_is_mr, groups, folds=4)
    n = right_is_mr.size
    assert abs(accuracy - 0.5) < 3 * np.sqrt(0.25 / n), accuracy  # within 3 binomial sigma of chance
    in_view, labels, groups = _views(20.0, 35.0)
    control, _ = probe.side_probe(in_view, labels, groups, folds=4)
    assert control > 0.8, control  # the trail in view: the probe tells the side
