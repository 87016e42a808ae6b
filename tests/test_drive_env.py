"""The closed-loop environment: gymnax's interface and wrappers, scenery, rendering, replayed frames."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtrail import drive, world
from jaxtrail.drive import scenery
from jaxtrail.world.geometry import polyline_distance

#: Compile- or render-bound: in the whole suite, not in the fast tier (pytest -m "not slow").
pytestmark = pytest.mark.slow

WORLD = world.WorldConfig(image_size=(16, 16))
ENV = drive.TrailEnv(WORLD, render=True, flat=True)
GS = jnp.asarray([0.0, 1.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def params():
    return ENV.params(drive.course("straight100"), jax.random.key(0), max_steps_in_episode=12)


def test_reset_and_step_follow_gymnax(params):
    obs, state = jax.jit(ENV.reset)(jax.random.key(1), params)
    assert obs.ground.shape == obs.aerial.shape == (16, 16, 3) and obs.ground.dtype == jnp.uint8
    assert ENV.observation_space(params).ground.shape == (16, 16, 3) and ENV.num_actions == 4
    step = jax.jit(ENV.step)
    returns, ends = [], []
    for i in range(13):
        obs, state, reward, terminated, truncated, info = step(jax.random.key(i), state, GS, params)
        returns.append(float(reward))
        ends.append((bool(terminated), bool(truncated)))
        assert info["final_observation"].ground.shape == (16, 16, 3)
    assert returns[:12] == pytest.approx([1.0] * 12, abs=1e-4)  # a metre of progress per decision
    assert ends[11] == (False, True) and int(state.time) == 1  # truncated at 12, then reset automatically


def test_runs_under_gymnax_wrappers(params):
    gymnax_wrappers = pytest.importorskip("gymnax.wrappers.purerl")
    env = gymnax_wrappers.LogWrapper(ENV)
    obs, state = env.reset(jax.random.key(1), params)

    def body(carry, key):
        state = carry
        obs, state, reward, terminated, truncated, info = env.step(key, state, GS, params)
        return state, (reward, info["returned_episode"], info["returned_episode_returns"])

    _, (reward, returned, returns) = jax.lax.scan(body, state, jax.random.split(jax.random.key(2), 14))
    first = int(np.argmax(np.asarray(returned)))
    assert first == 11 and float(returns[first]) == pytest.approx(12.0, abs=1e-3)


def test_the_course_ends_the_episode(params):
    params = params._replace(max_steps_in_episode=200)
    result = jax.jit(lambda k: drive.run_episode(k, drive.TrailEnv(WORLD, render=False), params, drive.oracle()))(
        jax.random.key(0))
    assert bool(result.finished) and int(np.sum(result.active)) <= 100
    assert float(result.progress_m) == pytest.approx(99.0, abs=1.0)


def test_the_forest_lines_the_course_and_never_stands_on_the_trail():
    course = drive.course("zigzag300")
    sc = scenery.course_scenery(jax.random.key(0), course, WORLD)
    on = np.asarray(sc.scene.tree_on)
    xy = np.asarray(sc.scene.tree_xy)[on]
    distance = polyline_distance(np, xy, np.asarray(course.vertices))
    assert distance.min() > course.width_m / 2 and distance.max() <= WORLD.forest_margin_m
    area = 2 * WORLD.forest_margin_m * course.length_m  # about the corridor's area
    assert 0.7 < on.sum() / (WORLD.tree_density * area) < 1.3
    padded = scenery.sceneries(jax.random.key(0), [drive.course("straight100"), course], WORLD)
    assert padded[0].scene.tree_xy.shape == padded[1].scene.tree_xy.shape
    assert padded[0].scene.centreline.shape == padded[1].scene.centreline.shape


def test_a_course_scenery_is_its_own_whatever_courses_come_with_it():
    """Its key is the course's (``course_key``), not its place in the call; the padding only
    appends (a straight trail, absent trees, zero-height hills)."""
    key, course = jax.random.key(0), drive.course("zigzag300")
    alone = scenery.sceneries(key, [course], WORLD)[0]
    own = scenery.course_scenery(drive.course_key(key, course), course, WORLD)
    for name, have in own.scene._asdict().items():
        np.testing.assert_array_equal(np.asarray(getattr(alone.scene, name)), np.asarray(have), err_msg=name)
    others = [drive.course("zigzag500"), drive.course("straight100")]
    for courses in ([others[0], course, others[1]], [*others, course]):
        padded = scenery.sceneries(key, courses, WORLD)[courses.index(course)]
        for name, have in alone.scene._asdict().items():
            have, got = np.asarray(have), np.asarray(getattr(padded.scene, name))
            np.testing.assert_array_equal(got[:have.shape[0]] if have.ndim else got, have, err_msg=name)
        assert not np.asarray(padded.scene.tree_on)[alone.scene.tree_on.shape[0]:].any()
        assert not np.asarray(padded.hills)[:, 2].any()  # zigzag300 is flat: zero-height hills only


def _mean_policy(policy_params, key, obs, state):
    """Steers by the images' colours, so every decision depends on what it saw."""
    colour = jnp.concatenate([obs.ground, obs.aerial], axis=1).astype(jnp.float32).mean(axis=(0, 1)) / 255.0
    return drive.Decision(jax.nn.softmax(8.0 * (colour - colour.mean())), jnp.float32(0.0), jnp.bool_(False))


def test_each_decisions_images_render_again_from_the_records(params):
    key = jax.random.key(5)
    # Jitted (op by op, the reset's render compiled every operation of its own).
    result = jax.device_get(jax.jit(lambda k: drive.run_episode(k, ENV, params, _mean_policy))(key))
    render = jax.jit(lambda *pose: scenery.render_views(params.scenery, *pose[:4], params.station.height_m, pose[4],
                                                        pose[5], WORLD, flat=True))
    for t in (0, 1, 5):
        if t == 0:
            state = jax.jit(ENV.initial_state)(params)
            pose = (state.robot.position, state.robot.yaw, state.drone.position, state.drone.yaw, state.view.s)
        else:
            pose = (result.position[t - 1], result.yaw[t - 1], result.drone[t - 1], result.drone_yaw[t - 1],
                    result.s[t - 1])
        views = render(*pose, drive.episodes.observation_key(key, t))
        probs = _mean_policy(None, None, drive.Observation(views[0], views[1]), None).probs
        np.testing.assert_allclose(np.asarray(probs), result.probs[t], atol=2e-3)
    # The keys of every decision in one call are those keys, one by one (the GIF's frames use them).
    together = drive.episodes.observation_keys(key, 7)
    assert together.shape == (7,)
    for t in range(7):
        np.testing.assert_array_equal(jax.random.key_data(together[t]),
                                      jax.random.key_data(drive.episodes.observation_key(key, t)))
