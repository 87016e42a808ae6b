"""Closed loop: courses, the robot's kinematics and latency, the drone, episodes, interventions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtrail import drive, world
from jaxtrail.drive import robot

#: Compile- or render-bound: in the whole suite, not in the fast tier (pytest -m "not slow").
pytestmark = pytest.mark.slow

GEOMETRY = drive.TrailEnv(world.WorldConfig(image_size=(16, 16)), render=False)
ORACLE = drive.oracle()


def _params(course, **fields):
    return GEOMETRY.params(course, jax.random.key(0), **fields)


@pytest.mark.parametrize("name, length", [("straight100", 100), ("zigzag300", 300), ("zigzag500", 500)])
def test_the_oracle_completes_each_course_without_intervention(name, length):
    course = drive.course(name)
    steps = np.linalg.norm(np.diff(np.asarray(course.vertices), axis=0), axis=1)
    assert course.length_m == length and np.allclose(steps, 1.0, atol=2e-3)
    result = drive.run_episodes(jax.random.key(0), GEOMETRY, _params(course), ORACLE, 2)
    assert np.asarray(result.interventions).tolist() == [0, 0]
    assert np.all(np.asarray(result.finished)) and np.all(np.asarray(result.metres) >= length - 3)
    assert np.abs(np.asarray(result.lateral)).max() < course.width_m / 2 + 0.5


def test_the_zigzag_has_four_turns_and_hills_only_on_the_500():
    heading = lambda c: np.degrees(np.arctan2(*np.diff(np.asarray(c.vertices), axis=0)[:, ::-1].T))
    legs = np.round(heading(drive.course("zigzag300")))
    turns = np.flatnonzero(np.diff(np.sign(legs[np.abs(legs) > 25]))).size
    assert turns == 4
    hilly = drive.course("zigzag500")
    assert float(np.max(hilly.heights)) == pytest.approx(3.0, abs=0.05) and hilly.hills.shape == (2, 4)
    assert drive.course("zigzag300").hills.shape[0] == 0 and float(np.max(np.abs(drive.course("zigzag300").heights))) == 0


def test_always_ml_leaves_the_trail_to_the_left_within_a_few_metres():
    result = drive.run_episode(jax.random.key(0), GEOMETRY, _params(drive.course("straight100"), max_steps_in_episode=10),
                               drive.always(0))
    first = int(np.argmax(np.asarray(result.intervened)))
    assert 1 <= first <= 4 and bool(result.intervened[first])
    assert np.all(np.asarray(result.lateral)[:first] > 0)  # left of the centreline before the departure


def _noisy_oracle(policy_params, key, obs, state):
    decision = ORACLE(policy_params, key, obs, state)
    return decision._replace(probs=jax.nn.softmax(3.0 * decision.probs + jax.random.normal(key, (3,))))


def test_same_key_same_trajectory_and_vmapped_episodes_equal_separate_ones():
    course = drive.random_course(jax.random.key(7), 120)
    params = _params(course, max_steps_in_episode=130)
    batched = drive.run_episodes(jax.random.key(1), GEOMETRY, params, _noisy_oracle, 3)
    keys = jax.random.split(jax.random.key(1), 3)
    for i in range(3):
        alone = jax.jit(lambda k: drive.run_episode(k, GEOMETRY, params, _noisy_oracle))(keys[i])
        np.testing.assert_allclose(np.asarray(batched.position[i]), np.asarray(alone.position), atol=1e-5)
        assert int(batched.interventions[i]) == int(alone.interventions)
    again = drive.run_episodes(jax.random.key(1), GEOMETRY, params, _noisy_oracle, 3)
    np.testing.assert_array_equal(np.asarray(again.position), np.asarray(batched.position))


def test_episodes_that_cannot_fit_are_refused_with_the_estimate(monkeypatch):
    """`drive --episodes 100000` asked for a terabyte; a request larger than the memory available
    is refused before it runs, with XLA's estimate and how many episodes would fit."""
    from jaxtrail import checks

    course = drive.random_course(jax.random.key(7), 120)
    params = _params(course, max_steps_in_episode=130)  # the shapes of the test above: compiled once
    monkeypatch.setattr(checks, "available_memory", lambda device=None: 1024)
    with pytest.raises(ValueError, match=r"episodes \(each with all its policy rows\): 3 episode\(s\) in one "
                                         r"compiled call need about .*MiB available here; at most about 0 fit"):
        drive.run_episodes(jax.random.key(1), GEOMETRY, params, _noisy_oracle, 3)


def test_policy_rows_vmap_like_separate_calls():
    """A leading row axis (here: a latency per row) drives the same episodes as one call per row."""
    params = _params(drive.course("zigzag300"), max_steps_in_episode=80)

    def late_oracle(latency, key, obs, state):
        return ORACLE(None, key, obs, state)._replace(latency_s=latency)

    rows = jnp.asarray([0.0, 0.9, 2.5])
    batched = drive.run_episodes(jax.random.key(3), GEOMETRY, params, late_oracle, 2, rows, row_axes=0)
    assert batched.position.shape[:2] == (3, 2)
    for r in range(3):
        alone = drive.run_episodes(jax.random.key(3), GEOMETRY, params, late_oracle, 2, rows[r])
        np.testing.assert_allclose(np.asarray(batched.position[r]), np.asarray(alone.position), atol=1e-5)
    blind = np.asarray(batched.blind_m).sum(axis=(1, 2))
    assert blind[0] == 0 and blind[0] < blind[1] < blind[2]  # a longer latency, more metres blind


def _arc(position, yaw, speed, yaw_rate, metres):
    """The exact pose after ``metres`` at constant speed and yaw rate (a circular arc)."""
    turn = yaw_rate * metres / speed
    if abs(turn) < 1e-9:
        return position + metres * np.array([np.cos(yaw), np.sin(yaw)]), yaw
    radius = metres / turn
    return position + radius * np.array([np.sin(yaw + turn) - np.sin(yaw), np.cos(yaw) - np.cos(yaw + turn)]), yaw + turn


@pytest.mark.parametrize("latency", [1.2, 5.0])  # 0.6 m and 2.5 m of blind travel at 0.5 m/s
def test_a_command_takes_effect_exactly_after_its_latency(latency):
    """The stale command lasts the whole latency, under or over a metre's travel: the robot
    drives the old command for speed x latency metres, then one metre under the new one, and
    the cycle's seconds and metres say so."""
    old_speed, old_turn, new_speed, new_turn = 0.5, 0.1, 0.8, -0.15
    state = robot.RobotState(jnp.asarray([1.0, 2.0]), jnp.float32(0.3), jnp.float32(old_speed), jnp.float32(old_turn))
    moved, blind, own_m, own_s = robot.advance(state, jnp.float32(new_speed), jnp.float32(new_turn),
                                               jnp.float32(latency))
    assert float(blind) == pytest.approx(old_speed * latency, rel=1e-6)
    assert (float(own_m), float(own_s)) == pytest.approx((1.0, 1.0 / new_speed), rel=1e-6)
    stale, stale_yaw = _arc(np.array([1.0, 2.0]), 0.3, old_speed, old_turn, old_speed * latency)
    expected, expected_yaw = _arc(stale, stale_yaw, new_speed, new_turn, 1.0)
    np.testing.assert_allclose(np.asarray(moved.position), expected, atol=2e-4)
    assert float(moved.yaw) == pytest.approx(expected_yaw, abs=1e-5)
    assert (float(moved.speed), float(moved.yaw_rate)) == pytest.approx((new_speed, new_turn))
    # In the environment: the cycle's metres and seconds, and the drone's follow over them.
    params = _params(drive.course("straight100"))
    start = GEOMETRY.reset_env(jax.random.key(0), params)[1]
    start = start._replace(robot=start.robot._replace(speed=jnp.float32(old_speed), yaw_rate=jnp.float32(0.0)))
    action = jnp.asarray([0.0, 1.0, 0.0, latency])  # GS: 1 m/s, straight
    _, after, reward, _, info = GEOMETRY.step_env(jax.random.key(1), start, action, params)
    assert float(info["blind_m"]) == pytest.approx(old_speed * latency, rel=1e-6)
    assert float(info["metres"]) == pytest.approx(old_speed * latency + 1.0, rel=1e-6)
    assert float(info["dt"]) == pytest.approx(latency + 1.0, rel=1e-6) == pytest.approx(float(after.time_s))
    assert float(reward) == pytest.approx(old_speed * latency + 1.0, abs=1e-4)  # straight along the course
    result = drive.run_episode(jax.random.key(0), GEOMETRY, params._replace(max_steps_in_episode=5),
                               drive.always(1, latency))
    np.testing.assert_allclose(float(result.metres), float(np.sum(np.asarray(result.blind_m) + 1.0)), rtol=1e-6)
    assert float(result.metres) > 5.0  # more than a metre per decision


def test_the_controller_steers_right_for_mr_and_slows_in_turns():
    """The floor holds for an uncertain command and falls with |P(MR) - P(ML)|: a clear turn runs
    at (1 - turn_slowdown) of it, on a 0.5 m radius at the defaults (a fixed floor: 2 m)."""
    c = robot.Controller()
    speed, yaw_rate = robot.command(jnp.asarray([0.0, 0.0, 1.0]))
    assert float(yaw_rate) == pytest.approx(-c.yaw_gain)
    assert float(speed) == pytest.approx(c.min_speed * (1 - c.turn_slowdown))
    assert float(speed) / abs(float(yaw_rate)) == pytest.approx(0.5)
    speed, yaw_rate = robot.command(jnp.asarray([0.0, 1.0, 0.0]))
    assert float(yaw_rate) == 0.0 and float(speed) == pytest.approx(1.0)
    speed, yaw_rate = robot.command(jnp.asarray([0.45, 0.1, 0.45]))  # unsure, not a turn: the floor
    assert float(yaw_rate) == pytest.approx(0.0) and float(speed) == pytest.approx(c.min_speed)
    speed, _ = robot.command(jnp.asarray([0.0, 0.2, 0.8]))  # max(0.4 (1 - 0.75 x 0.8), 0.2)
    assert float(speed) == pytest.approx(0.2)
    fixed = c._replace(turn_slowdown=0.0)
    speed, yaw_rate = robot.command(jnp.asarray([1.0, 0.0, 0.0]), fixed)
    assert float(speed) == pytest.approx(c.min_speed) and float(speed) / float(yaw_rate) == pytest.approx(2.0)


def test_a_decision_ends_after_a_metre_or_its_clock():
    """Under its own command a decision drives a metre or max_cycle_s, whichever comes first: a
    turn on the spot (speed 0) turns yaw_rate x max_cycle_s and drives no metre; in the
    environment the cycle's seconds and metres say so."""
    assert float(robot.own_seconds(0.8, 2.5)) == pytest.approx(1.25)
    assert float(robot.own_seconds(0.2, 2.5)) == pytest.approx(2.5)
    assert float(robot.own_seconds(0.0, 2.5)) == pytest.approx(2.5)
    state = robot.RobotState(jnp.asarray([1.0, 2.0]), jnp.float32(0.3), jnp.float32(0.0), jnp.float32(0.0))
    moved, blind, own_m, own_s = robot.advance(state, jnp.float32(0.0), jnp.float32(0.2), 0.5, 2.5)
    np.testing.assert_allclose(np.asarray(moved.position), [1.0, 2.0], atol=1e-6)
    assert float(moved.yaw) == pytest.approx(0.3 + 0.2 * 2.5) and float(blind) == 0.0 and float(own_m) == 0.0
    params = _params(drive.course("straight100"))
    params = params._replace(controller=params.controller._replace(turn_slowdown=1.0))
    start = GEOMETRY.reset_env(jax.random.key(0), params)[1]
    _, after, _, _, info = GEOMETRY.step_env(jax.random.key(1), start, jnp.asarray([1.0, 0.0, 0.0, 0.5]), params)
    # the latency under the start's command (0.4 m/s, straight), then 2.5 s on the spot
    assert float(info["dt"]) == pytest.approx(3.0) and float(info["metres"]) == pytest.approx(0.2, rel=1e-5)
    assert float(after.robot.yaw) == pytest.approx(0.5, abs=1e-5)


def test_the_drone_keeps_station_or_flies_the_same_commands():
    station = robot.Station(back_m=0.5, height_m=4.0, time_constant_s=1.0)
    before = robot.RobotState(jnp.zeros(2), jnp.float32(0.0), jnp.float32(1.0), jnp.float32(0.0))
    moved = robot.RobotState(jnp.asarray([1.0, 0.0]), jnp.float32(0.0), jnp.float32(1.0), jnp.float32(0.0))
    drone = robot.station_of(before, station)
    np.testing.assert_allclose(np.asarray(drone.position), [-0.5, 0.0])
    followed = robot.follow(drone, before, moved, 1.0, 0.0, station)
    gain = 1 - np.exp(-1.0)  # one second against a one-second time constant
    np.testing.assert_allclose(np.asarray(followed.position), [-0.5 + gain * 1.0, 0.0], atol=1e-6)
    rigid = robot.follow(drone, before, moved, 1.0, 0.0, station._replace(time_constant_s=0.0))
    np.testing.assert_allclose(np.asarray(rigid.position), [0.5, 0.0], atol=1e-6)  # on its new station
    # Same command: a turn the ground robot makes is flown from the drone's own pose.
    turning = moved._replace(yaw_rate=jnp.float32(0.5))
    same = robot.follow(drone, before, turning, 1.0, 0.0, station._replace(same_command=True))
    expected, expected_yaw = robot._drive(drone.position, drone.yaw, 1.0, 0.5, 1.0)
    np.testing.assert_allclose(np.asarray(same.position), np.asarray(expected), atol=1e-6)
    assert float(same.yaw) == pytest.approx(float(expected_yaw))


def test_a_station_keeping_drone_stays_behind_a_same_command_drone_does_not():
    """Along the zigzag: a following drone stays behind its partner through the turns; one
    that flies the same commands keeps its starting offset in the world frame, so after a
    turn it is beside, not behind (the robots' headings stay equal)."""
    course = drive.course("zigzag300")
    same_env = drive.TrailEnv(world.WorldConfig(image_size=(16, 16)), render=False, same_command=True)
    for env in (GEOMETRY, same_env):
        params = env.params(course, jax.random.key(0), max_steps_in_episode=150)
        result = jax.device_get(drive.run_episode(jax.random.key(0), env, params, ORACLE))
        assert int(result.interventions) == 0
        offset = np.asarray(result.drone) - np.asarray(result.position)
        yaw = np.asarray(result.yaw)
        along = offset[:, 0] * np.cos(yaw) + offset[:, 1] * np.sin(yaw)
        beside = -offset[:, 0] * np.sin(yaw) + offset[:, 1] * np.cos(yaw)
        if env is GEOMETRY:
            station = params.station
            assert np.all(along < -station.back_m + 1e-3) and np.all(along > -station.back_m - station.time_constant_s - 0.05)
            assert np.abs(beside).max() < 0.05
        else:
            np.testing.assert_allclose(offset, np.broadcast_to(offset[0], offset.shape), atol=1e-3)
            assert np.abs(beside).max() > 0.15  # after the 60-degree turns


def _colour_policy(policy_params, key, obs, state):
    """Steers by the images' mean colours (every decision depends on what it saw) plus noise
    from the policy's key (every decision depends on the episode's keys)."""
    colour = jnp.concatenate([obs.ground, obs.aerial], axis=1).astype(jnp.float32).mean(axis=(0, 1)) / 255.0
    logits = 8.0 * (colour - colour.mean()) + 0.5 * jax.random.normal(key, (3,))
    return drive.Decision(jax.nn.softmax(logits), jnp.float32(0.3), jnp.bool_(False))


def test_a_course_drives_the_same_episodes_alone_or_with_other_courses_in_any_order():
    """The drive stage's plan of straight100 (scenery, episode keys, step cap, renderer), and
    so its rendered episodes, do not depend on the courses driven with it or their order:
    bit for bit, records cut to its own cap."""
    from jaxtrail.configs import DriveConfig
    from jaxtrail.stages.drive import drive_course, plan_courses

    world_cfg = world.WorldConfig(image_size=(16, 16), trees_per_camera=4)  # 4 trees: half the compile time
    calls = [["straight100"], ["zigzag500", "straight100", "zigzag300"], ["zigzag300", "zigzag500", "straight100"]]
    results, plans = [], []
    for names in calls:
        plan, steps = plan_courses(0, [drive.course(n) for n in names], world_cfg, DriveConfig())
        mine = plan[names.index("straight100")]
        plans.append(mine)
        results.append(drive_course(mine, steps, _colour_policy, 2))
    alone = plans[0]
    assert alone.cap == 150 and alone.env.flat  # its own cap and renderer, not the hilly zigzag500's
    assert bool(np.asarray(results[0].finished).all())
    for plan, result in zip(plans[1:], results[1:]):
        for field in ("position", "yaw", "drone", "s", "lateral", "intervened", "probs", "active", "interventions",
                      "metres", "time_s"):
            np.testing.assert_array_equal(np.asarray(getattr(result, field)), np.asarray(getattr(results[0], field)),
                                          err_msg=field)
        assert plan.cap == alone.cap and plan.env == alone.env
        np.testing.assert_array_equal(jax.random.key_data(plan.key), jax.random.key_data(alone.key))


def test_bad_inputs_are_named():
    with pytest.raises(ValueError, match="unknown course 'loop'"):
        drive.course("loop")
    with pytest.raises(ValueError, match="episodes"):
        drive.run_episodes(jax.random.key(0), GEOMETRY, _params(drive.course("straight100")), ORACLE, 0)
    with pytest.raises(ValueError, match="width_m"):
        drive.course("straight100", width_m=-1)
    with pytest.raises(ValueError, match="action"):
        params = _params(drive.course("straight100"))
        GEOMETRY.step_env(jax.random.key(0), GEOMETRY.reset_env(jax.random.key(0), params)[1], jnp.zeros(5), params)
