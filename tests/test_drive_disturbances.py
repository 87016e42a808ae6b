"""Disturbances along a course (limited-view states), the held heading rule, recovery."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtrail import configs, drive, world
from jaxtrail.drive import disturbances, metrics
from jaxtrail.drive.env import _view

#: Compile- or render-bound: in the whole suite, not in the fast tier (pytest -m "not slow").
pytestmark = pytest.mark.slow

GEOMETRY = drive.TrailEnv(world.WorldConfig(image_size=(16, 16)), render=False)
ORACLE = drive.oracle()


def _params(name, **fields):
    return GEOMETRY.params(drive.course(name), jax.random.key(0), **fields)


def test_a_disturbed_ground_robot_with_the_oracle_recovers_and_one_driving_straight_does_not():
    """On straight100 (heading 0 along +x) every disturbance turns the robot 65 degrees to a
    side; the oracle turns back onto the trail within metres, without an intervention; a robot
    that keeps going straight leaves the trail: the disturbance failed."""
    params = _params("straight100", disturbances=drive.Disturbances(4.0, 65.0, 65.0, 10.0))
    out = jax.device_get(drive.run_episodes(jax.random.key(2), GEOMETRY, params, ORACLE, 2))
    fired = np.asarray(out.disturbed)
    assert fired.sum(axis=1).min() >= 2 and np.asarray(out.disturbances).tolist() == fired.sum(axis=1).tolist()
    np.testing.assert_allclose(np.abs(np.rad2deg(np.asarray(out.yaw)[fired])), 65.0, atol=1e-3)
    np.testing.assert_allclose(np.abs(np.asarray(out.disturbance_deg)[fired]), 65.0, atol=1e-4)
    assert np.asarray(out.interventions).tolist() == [0, 0] and not np.asarray(out.failed).any()
    assert np.asarray(out.recoveries).tolist() == np.asarray(out.disturbances).tolist()
    metres = np.asarray(out.recovery_m)[np.asarray(out.recovered)]
    assert np.all((metres > 0.0) & (metres < 15.0))  # a clear turn is slow: a metre or less
    pooled = metrics.recovery(metrics.episode_metrics(out))
    assert pooled["rate"] == 1.0 and pooled["unresolved"] == 0 and 0.0 < pooled["metres_mean"] < 15.0

    straight = jax.device_get(drive.run_episodes(jax.random.key(2), GEOMETRY, params, drive.always(1), 2))
    assert np.asarray(straight.recoveries).sum() == 0
    assert np.asarray(straight.failed).sum() == np.asarray(straight.interventions).sum() >= 2
    assert metrics.recovery(metrics.episode_metrics(straight))["rate"] == 0.0


def test_paired_episodes_share_their_disturbances_across_policy_rows():
    """Rows of different latencies drive the same episodes' keys: each episode's events (their
    order and angles) are the same in every row and fire once the row reaches their arclength,
    where the draw from the episode's reset key puts them; other episodes have other events."""
    params = _params("zigzag300", max_steps_in_episode=200, disturbances=drive.Disturbances(3.0, 60.0, 90.0, 15.0))

    def late_oracle(latency, key, obs, state):
        return ORACLE(None, key, obs, state)._replace(latency_s=latency)

    rows = jnp.asarray([0.0, 0.4, 1.5])
    out = jax.device_get(drive.run_episodes(jax.random.key(5), GEOMETRY, params, late_oracle, 2, rows, row_axes=0))
    keys = drive.episodes.episode_keys(jax.random.key(5), 2)
    angles = []
    for e in range(2):
        seed = disturbances.seed_of(drive.episodes.observation_key(keys[e], 0))
        where, gaps = [], []
        for j in range(12):
            gap, deg = disturbances.event(seed, j, params.disturbances)
            gaps.append(float(gap))
            where.append((sum(gaps), float(deg)))
        fired = [np.asarray(out.disturbance_deg[r, e])[np.asarray(out.disturbed[r, e])] for r in range(3)]
        at = [np.asarray(out.s[r, e])[np.asarray(out.disturbed[r, e])] for r in range(3)]
        n = min(len(f) for f in fired)
        assert n >= 3
        for r in range(3):
            np.testing.assert_allclose(fired[r][:n], fired[0][:n])  # the same events, in the same order
            np.testing.assert_allclose(fired[r], [deg for _, deg in where[:len(fired[r])]], rtol=1e-6)
            assert np.all(at[r] >= np.asarray([s for s, _ in where[:len(at[r])]]) - 1e-3)  # at or after s_j
        angles.append(fired[0][:n])
    assert not np.allclose(angles[0][:3], angles[1][:3])  # another episode, other events


def test_the_heading_rule_needs_the_hold_time():
    """A robot held 80 degrees off the trail (driving straight, a lateral margin too wide to
    matter) is a departure only once the heading error has stayed beyond 60 degrees for
    heading_hold_s: 1 s cycles, so the third cycle with a 2.5 s hold, the first with none."""
    for hold, first in ((2.5, 3), (0.0, 1)):
        params = _params("straight100", rules=drive.Rules(margin_m=100.0, heading_hold_s=hold))
        _, state = GEOMETRY.reset_env(jax.random.key(0), params)
        turned = state.robot._replace(yaw=jnp.float32(np.deg2rad(80.0)), speed=jnp.float32(1.0))
        state = state._replace(robot=turned, view=_view(params, turned))
        step = jax.jit(lambda s, k: GEOMETRY.step_env(k, s, jnp.asarray([0.0, 1.0, 0.0, 0.0]), params))
        departed = []
        for t in range(4):
            _, state, _, _, info = step(state, jax.random.key(t))
            assert float(info["dt"]) == pytest.approx(1.0)
            departed.append(bool(info["intervened"]))
            if departed[-1]:
                break
            assert float(state.heading_over_s) == pytest.approx(t + 1.0)
        assert departed.index(True) + 1 == first


def test_bad_disturbance_settings_are_named():
    with pytest.raises(ValueError, match="drive.disturbance_rate: must be >= 0"):
        configs.DriveConfig(disturbance_rate=-1.0)
    with pytest.raises(ValueError, match="leaves a mean gap of 10 m, not more than drive.disturbance_min_gap_m"):
        configs.DriveConfig(disturbance_rate=10.0)
    with pytest.raises(ValueError, match="drive.disturbance_deg"):
        configs.DriveConfig(disturbance_deg=(90.0, 60.0))
    with pytest.raises(ValueError, match="drive.heading_hold_s: must be >= 0"):
        configs.DriveConfig(heading_hold_s=-1.0)
    with pytest.raises(ValueError, match="disturbances.min_gap_m"):
        GEOMETRY.params(drive.course("straight100"), jax.random.key(0),
                        disturbances=drive.Disturbances(1.0, 60.0, 90.0, -2.0))


def test_a_clear_turn_undoes_a_90_degree_disturbance_where_a_fixed_floor_cannot():
    """85-90 degree events on straight100 at a few milliseconds' latency: the controller slows
    in a clear turn (0.5 m radius), so the oracle recovers from nearly every one (not from one
    that comes while it still runs 1 m off the centre, inside its dead band, after the last);
    with the old fixed floor (turn_slowdown 0, a 2 m radius) it swings out past the 1.5 m margin
    and fails."""
    params = _params("straight100", disturbances=drive.Disturbances(4.0, 85.0, 90.0, 10.0))
    late = drive.oracle(latency_s=0.006)
    out = jax.device_get(drive.run_episodes(jax.random.key(3), GEOMETRY, params, late, 2))
    pooled = metrics.recovery(metrics.episode_metrics(out))
    assert pooled["disturbances"] >= 4 and pooled["rate"] >= 0.8
    fixed = params._replace(controller=params.controller._replace(turn_slowdown=0.0))
    old = metrics.recovery(metrics.episode_metrics(jax.device_get(
        drive.run_episodes(jax.random.key(3), GEOMETRY, fixed, late, 2))))
    assert old["failed"] >= old["recovered"]
