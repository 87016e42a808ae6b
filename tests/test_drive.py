"""Closed loop, first part: courses, the robot's kinematics and latency, episodes, interventions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtrail import drive
from jaxtrail.drive import robot


@pytest.mark.parametrize("name, length", [("straight100", 100), ("zigzag300", 300), ("zigzag500", 500)])
def test_the_oracle_completes_each_course_without_intervention(name, length):
    course = drive.course(name)
    steps = np.linalg.norm(np.diff(np.asarray(course.vertices), axis=0), axis=1)
    assert course.length_m == length and np.allclose(steps, 1.0, atol=2e-3)
    result = drive.run_episodes(jax.random.key(0), course, drive.oracle(), 2)
    assert np.asarray(result.interventions).tolist() == [0, 0]
    assert np.all(np.asarray(result.metres) >= length - 3)
    assert np.abs(np.asarray(result.lateral)).max() < course.width_m / 2 + 0.5


def test_the_zigzag_has_four_turns_and_hills_only_on_the_500():
    heading = lambda c: np.degrees(np.arctan2(*np.diff(np.asarray(c.vertices), axis=0)[:, ::-1].T))
    legs = np.round(heading(drive.course("zigzag300")))
    turns = np.flatnonzero(np.diff(np.sign(legs[np.abs(legs) > 25]))).size
    assert turns == 4
    assert float(np.max(drive.course("zigzag500").heights)) == pytest.approx(3.0, abs=0.05)
    assert float(np.max(np.abs(drive.course("zigzag300").heights))) == 0.0


def test_always_ml_leaves_the_trail_to_the_left_within_a_few_metres():
    result = drive.run_episode(jax.random.key(0), drive.course("straight100"), drive.always(0),
                               drive.EpisodeConfig(max_decisions=10))
    first = int(np.argmax(np.asarray(result.intervened)))
    assert 1 <= first <= 4 and bool(result.intervened[first])
    assert np.all(np.asarray(result.lateral)[:first] > 0)  # left of the centreline before the departure


def _noisy_oracle(key, view):
    probs, latency = drive.oracle()(key, view)
    return jax.nn.softmax(3.0 * probs + jax.random.normal(key, (3,))), latency


def test_same_key_same_trajectory_and_vmapped_episodes_equal_separate_ones():
    course = drive.random_course(jax.random.key(7), 120)
    config = drive.EpisodeConfig(max_decisions=130)
    batched = drive.run_episodes(jax.random.key(1), course, _noisy_oracle, 3, config)
    keys = jax.random.split(jax.random.key(1), 3)
    for i in range(3):
        alone = jax.jit(lambda k: drive.run_episode(k, course, _noisy_oracle, config))(keys[i])
        np.testing.assert_allclose(np.asarray(batched.position[i]), np.asarray(alone.position), atol=1e-5)
        assert int(batched.interventions[i]) == int(alone.interventions)
    again = drive.run_episodes(jax.random.key(1), course, _noisy_oracle, 3, config)
    np.testing.assert_array_equal(np.asarray(again.position), np.asarray(batched.position))


def test_a_command_takes_effect_exactly_after_its_latency():
    state = robot.RobotState(jnp.zeros(2), jnp.float32(0.0), jnp.float32(0.5), jnp.float32(0.0))
    moved, blind = robot.advance(state, jnp.float32(0.5), jnp.float32(0.3), jnp.float32(1.2))
    assert float(blind) == pytest.approx(0.6)  # 0.5 m/s for 1.2 s under the old, straight command
    straight, yaw = robot._drive(jnp.zeros(2), jnp.float32(0.0), 0.5, 0.0, 0.6)
    np.testing.assert_allclose(np.asarray(straight), [0.6, 0.0], atol=1e-6)
    expected, expected_yaw = robot._drive(straight, yaw, 0.5, 0.3, 0.4)
    np.testing.assert_allclose(np.asarray(moved.position), np.asarray(expected), atol=1e-6)
    assert float(moved.yaw) == pytest.approx(float(expected_yaw)) == pytest.approx(0.3 * 0.4 / 0.5)
    _, capped = robot.advance(state, jnp.float32(0.5), jnp.float32(0.3), jnp.float32(10.0))
    assert float(capped) == 1.0  # a latency longer than the metre's travel is cut at the metre


def test_the_controller_steers_right_for_mr_and_slows_in_turns():
    speed, yaw_rate = robot.command(jnp.asarray([0.0, 0.0, 1.0]))
    assert float(yaw_rate) < 0 and float(speed) == pytest.approx(robot.Controller().min_speed)
    speed, yaw_rate = robot.command(jnp.asarray([0.0, 1.0, 0.0]))
    assert float(yaw_rate) == 0.0 and float(speed) == pytest.approx(1.0)


def test_bad_inputs_are_named():
    with pytest.raises(ValueError, match="unknown course 'loop'"):
        drive.course("loop")
    with pytest.raises(ValueError, match="episodes"):
        drive.run_episodes(jax.random.key(0), drive.course("straight100"), drive.oracle(), 0)
    with pytest.raises(ValueError, match="label"):
        drive.always(5)
    with pytest.raises(ValueError, match="length_m"):
        drive.random_course(jax.random.key(0), 3)
    with pytest.raises(ValueError, match="width_m"):
        drive.course("straight100", width_m=0)
