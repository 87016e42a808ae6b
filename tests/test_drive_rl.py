"""The trail as a gymnax Environment (spaces, observations, actions, padded courses) and PPO on it."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

gymnax = pytest.importorskip("gymnax")
from gymnax.environments import environment, spaces  # noqa: E402
from gymnax.wrappers.purerl import FlattenObservationWrapper, LogWrapper  # noqa: E402

from jaxtrail import drive, world  # noqa: E402
from jaxtrail.drive import ppo  # noqa: E402
from jaxtrail.drive.rl import GEOMETRY, GymnaxTrailEnv, departure_bound  # noqa: E402

#: Compile-bound (the environment's programs, a short PPO run): in the whole suite, not in the fast tier.
pytestmark = pytest.mark.slow

WORLD = world.WorldConfig(image_size=(16, 16))
GEOMETRIC = GymnaxTrailEnv(WORLD)


@pytest.fixture(scope="module")
def params():
    return GEOMETRIC.params(drive.course("straight100"), jax.random.key(0), max_steps_in_episode=12)


def test_is_a_gymnax_environment_with_its_spaces(params):
    assert isinstance(GEOMETRIC, environment.Environment)
    assert isinstance(GEOMETRIC.action_space(params), spaces.Discrete) and GEOMETRIC.action_space(params).n == 3
    box = GEOMETRIC.observation_space(params)
    assert isinstance(box, spaces.Box) and box.shape == (len(GEOMETRY),)
    images = GymnaxTrailEnv(WORLD, observation="images", action="continuous")
    space = images.observation_space(params)
    assert isinstance(space, spaces.Dict) and space.spaces["ground"].shape == (16, 16, 3)
    assert isinstance(images.action_space(params), spaces.Box) and images.action_space(params).shape == (3,)
    flat_env = GymnaxTrailEnv(WORLD, observation="images", flatten=True)
    flat = flat_env.observation_space(params)
    assert flat.shape == (2 * 16 * 16 * 3,) and flat.dtype == jnp.uint8
    ground, aerial = jnp.full((16, 16, 3), 1, jnp.uint8), jnp.full((16, 16, 3), 2, jnp.uint8)
    flattened = flat_env._observe(drive.Observation(ground, aerial), None, params)  # ground's bytes, then aerial's
    assert flattened.shape == flat.shape and set(np.asarray(flattened[:768]).tolist()) == {1}
    obs, state = GEOMETRIC.reset(jax.random.key(0), params)
    assert bool(box.contains(obs)) and obs.dtype == jnp.float32
    # At the start: on the centreline, heading along it, the trail straight ahead, at min speed.
    np.testing.assert_allclose(np.asarray(obs), [0.0, 0.0, 1.0, 0.0, 0.4, 0.0], atol=1e-5)
    # The papers' environment's own action space has gymnax's Box interface too.
    trail_space = drive.TrailEnv(WORLD, render=False).action_space(params)
    assert trail_space.shape == (4,) and bool(trail_space.contains(trail_space.sample(jax.random.key(0))))
    assert not bool(trail_space.contains(jnp.asarray([0.5, 0.5, 2.0, 0.0])))
    with pytest.raises(ValueError, match="observation"):
        GymnaxTrailEnv(WORLD, observation="depth")
    with pytest.raises(ValueError, match="intervention_penalty"):
        GymnaxTrailEnv(WORLD, intervention_penalty=float("nan"))


def test_invalid_actions_are_clipped_or_replaced_and_flagged(params):
    _, state = GEOMETRIC.reset(jax.random.key(0), params)
    step = jax.jit(GEOMETRIC.step_env)
    _, _, r_mr, _, info = step(jax.random.key(1), state, 2, params)
    _, _, r_big, _, info_big = step(jax.random.key(1), state, 7, params)
    assert not bool(info["invalid_action"]) and bool(info_big["invalid_action"])
    assert float(r_big) == float(r_mr)  # 7 is clipped to MR (2)
    continuous = GymnaxTrailEnv(WORLD, action="continuous")
    c_step = jax.jit(continuous.step_env)
    _, _, r_nan, _, info_nan = c_step(jax.random.key(1), state, jnp.asarray([jnp.nan, 0.0, 0.0]), params)
    _, _, r_gs, _, info_gs = c_step(jax.random.key(1), state, jnp.asarray([0.0, 1.0, 0.0]), params)
    assert bool(info_nan["invalid_action"]) and not bool(info_gs["invalid_action"])
    assert float(r_nan) == float(r_gs) == pytest.approx(1.0, abs=1e-4)  # NaN: a clear go-straight
    # The papers' environment: a NaN latency takes params.latency_s, a negative one 0; both flagged.
    trail = drive.TrailEnv(WORLD, render=False)
    _, _, reward, _, info = jax.jit(trail.step_env)(jax.random.key(1), state, jnp.asarray([0.0, 1.0, 0.0, jnp.nan]),
                                                    params)
    assert np.isfinite(float(reward)) and bool(info["invalid_action"]) and float(info["latency_s"]) == 0.0


def test_runs_under_the_three_gymnax_wrappers(params):
    log = LogWrapper(GEOMETRIC)
    _, state = log.reset(jax.random.key(1), params)

    def body(state, key):
        _, state, reward, _, _, info = log.step(key, state, 1, params)
        return state, (info["returned_episode"], info["returned_episode_returns"])

    _, (returned, returns) = jax.lax.scan(body, state, jax.random.split(jax.random.key(2), 14))
    first = int(np.argmax(np.asarray(returned)))
    assert first == 11 and float(returns[first]) == pytest.approx(12.0, abs=1e-3)  # 12 metres, truncated at 12

    ground = FlattenObservationWrapper(GymnaxTrailEnv(WORLD, observation="ground"))
    obs, state = ground.reset(jax.random.key(0), params)  # one render program (a step would compile another)
    assert obs.shape == ground.observation_space(params).shape == (16 * 16 * 3,) and obs.dtype == jnp.uint8
    flat = FlattenObservationWrapper(GEOMETRIC)
    _, state = flat.reset(jax.random.key(0), params)
    obs, _, _, _, _, info = flat.step(jax.random.key(1), state, 1, params)
    assert obs.shape == info["final_observation"].shape == (len(GEOMETRY),)

    # Gymnasium's API on the geometric observations (a rendering environment would compile two more
    # render programs here: the images' Dict space converts to gymnasium's without one).
    gym_wrappers = pytest.importorskip("gymnax.wrappers.gym")
    gym = gym_wrappers.GymnaxToGymWrapper(GymnaxTrailEnv(WORLD, action="continuous"), params=params, seed=0)
    obs, _ = gym.reset(seed=1)
    assert gym.observation_space.contains(np.asarray(obs))
    obs, reward, terminated, truncated, _ = gym.step(np.asarray([0.0, 1.0, 0.0], np.float32))
    assert float(reward) == pytest.approx(1.0, abs=1e-4) and not terminated and not truncated
    assert gym.action_space.shape == (3,)
    both = spaces.gymnax_space_to_gym_space(GymnaxTrailEnv(WORLD, observation="images").observation_space(params))
    assert both["ground"].shape == both["aerial"].shape == (16, 16, 3)


def test_two_courses_stack_and_vmap_as_each_alone():
    courses = [drive.course("straight100"), drive.course("zigzag300")]
    stacked = GEOMETRIC.stacked_params(courses, jax.random.key(0))
    assert stacked.scenery.scene.centreline.shape[0] == 2
    assert np.asarray(stacked.max_steps_in_episode).tolist() == [150, 450]
    keys = jax.random.split(jax.random.key(3), 2)

    def drive_ten(key, params):
        obs, state = GEOMETRIC.reset_env(key, params)

        def body(carry, k):
            obs, state = carry
            action = jnp.argmax(jnp.asarray([-obs[3], 0.0, obs[3]]) + jnp.asarray([0.0, 0.05, 0.0]))
            obs, state, reward, _, _ = GEOMETRIC.step_env(k, state, action, params)
            return (obs, state), reward

        return jax.lax.scan(body, (obs, state), jax.random.split(key, 10))[1]

    together = jax.jit(jax.vmap(drive_ten))(keys, stacked)
    own = [GEOMETRIC.params(c, scenery=drive.course_scenery(drive.course_key(jax.random.key(0), c), c, WORLD))
           for c in courses]
    for i, p in enumerate(own):  # the padding changes nothing the robot's geometry sees
        np.testing.assert_allclose(np.asarray(jax.jit(drive_ten)(keys[i], p)), np.asarray(together[i]), atol=1e-4)


def test_ppo_learns_to_follow_and_its_greedy_policy_drives(params):
    courses = ppo.training_courses(jax.random.key(0), 4, 60, max_curvature=0.15)
    stacked = GEOMETRIC.stacked_params(courses, jax.random.key(1), disturbances=drive.Disturbances(rate_per_100m=3.0))
    config = ppo.PPOConfig(num_envs=16, num_steps=32, total_timesteps=16 * 32 * 24, num_minibatches=4,
                           learning_rate=1e-3, hidden=(32, 32))
    train = jax.jit(ppo.make_train(config, GEOMETRIC, stacked))
    state, metrics = train(jax.random.key(0))
    per100 = np.asarray(metrics["interventions_per_100m"])
    assert per100.shape == (config.num_updates,) and np.all(np.isfinite(per100))
    # A uniformly random class departs often; a few thousand steps of PPO cut that down.
    assert per100[-4:].mean() < 0.5 * per100[:2].mean()
    again, _ = train(jax.random.key(0))  # one key, one result
    assert all(jax.tree.leaves(jax.tree.map(lambda a, b: bool(jnp.all(a == b)), state.params, again.params)))

    policy = ppo.greedy_policy(config.hidden)
    p = GEOMETRIC.params(drive.course("zigzag300"), jax.random.key(0), max_steps_in_episode=40)
    out = drive.run_episodes(jax.random.key(2), GEOMETRIC.trail, p, policy, 2, (state.params, departure_bound(p), 0.0))
    assert out.probs.shape == (2, 40, 3) and np.all(np.asarray(out.probs).sum(-1) == 1.0)


def test_ppo_config_is_checked_at_the_boundary():
    with pytest.raises(ValueError, match="num_minibatches"):
        ppo.PPOConfig(num_envs=3, num_steps=5, num_minibatches=4)
    with pytest.raises(ValueError, match="total_timesteps"):
        ppo.PPOConfig(num_envs=4, num_steps=4, total_timesteps=8)
    with pytest.raises(ValueError, match="continuous"):
        ppo.make_train(ppo.PPOConfig(), GymnaxTrailEnv(WORLD, action="continuous"), None)
    with pytest.raises(ValueError, match="flatten=True"):
        ppo.make_train(ppo.PPOConfig(), GymnaxTrailEnv(WORLD, observation="images"), None)


def test_ppo_takes_a_features_map_and_the_frozen_classifiers_give_one(params):
    """The classifier-input path, each part on its own (rendering every step in a compiled
    rollout would cost a minute of compiling here): the CNNs' probabilities of both views, a
    features map in training, and in the greedy policy."""
    from jaxtrail import models

    cnn = models.create("tiny", image_size=(16, 16))
    features = ppo.classifier_features(cnn, cnn.init(jax.random.key(0)), cnn, cnn.init(jax.random.key(1)))
    image = jnp.full((16, 16, 3), 128, jnp.uint8)
    both, ground_only = jax.jit(lambda x: (features({"ground": x, "aerial": x}), features(x)))(image)
    assert both.shape == (6,) and np.allclose([both[:3].sum(), both[3:].sum()], 1.0, atol=1e-5)
    np.testing.assert_allclose(ground_only, both[:3], rtol=1e-5)  # "ground": the ground CNN's
    with pytest.raises(ValueError, match="aerial classifier"):
        ppo.classifier_features(cnn, cnn.init(jax.random.key(0)))({"ground": image, "aerial": image})

    courses = ppo.training_courses(jax.random.key(0), 2, 30)
    stacked = GEOMETRIC.stacked_params(courses, jax.random.key(1))
    config = ppo.PPOConfig(num_envs=2, num_steps=4, total_timesteps=16, num_minibatches=2, hidden=(8,))
    first_three = lambda obs: obs[:3]  # a fixed map of the observation: the network sees 3 values
    state, metrics = jax.jit(ppo.make_train(config, GEOMETRIC, stacked, first_three))(jax.random.key(0))
    assert state.params["params"]["Dense_0"]["kernel"].shape == (3, 8)
    assert np.all(np.isfinite(np.asarray(metrics["loss"])))

    seen = lambda obs: jnp.zeros(3) + obs["ground"].size + obs["aerial"].size  # the policy hands it both views
    policy = ppo.greedy_policy(config.hidden, seen)
    assert ppo.greedy_policy(config.hidden, seen) is policy  # one object: shared compiled episodes
    out = drive.run_episodes(jax.random.key(2), GEOMETRIC.trail, params._replace(max_steps_in_episode=3), policy, 1,
                             (state.params, departure_bound(params), 0.0))
    assert out.probs.shape == (1, 3, 3) and np.all(np.asarray(out.probs).sum(-1) == 1.0)
