"""A learned policy for the trail: PPO on :class:`jaxtrail.drive.rl.GymnaxTrailEnv`, PureJaxRL style.

DL-Cooper's future work names deep reinforcement learning for the controller. This is the
proximal policy optimisation of Schulman et al. (2017) with generalised advantage estimation,
written as one pure, jitted program: :func:`make_train` builds ``train(key) -> (TrainState,
metrics)`` whose rollouts are a ``lax.scan`` over steps of ``num_envs`` vmapped environments
and whose updates are a ``lax.scan`` over epochs and minibatches (optax's Adam, gradients
clipped by global norm, the learning rate annealed linearly to 0 when ``anneal_lr``).
``jax.vmap(train)`` over keys trains several seeds in one call.

* The **policy** is an actor-critic MLP (:class:`ActorCritic`, tanh layers ``hidden``) on the
  environment's observation, with a categorical head over the three classes (the
  ``"discrete"`` action: the class the papers' controller steers by).
* **Courses**: ``params`` holds ``C`` courses stacked (:meth:`GymnaxTrailEnv.stacked_params`);
  environment ``i`` drives course ``i mod C``, resetting to it when an episode ends.
* **Time limits**: a transition truncated at the step cap is bootstrapped with the value of
  its final observation (``info["final_observation"]``); only a course's end is terminal.
* **Metrics** per update (``[num_updates]`` arrays): the mean return of the episodes that
  ended in the update's rollout (NaN where none did), the rollout's interventions per 100 m
  (interventions over metres driven), and the losses.

:func:`greedy_policy` turns trained parameters into a :mod:`jaxtrail.drive.episodes` policy
(the most probable class, one-hot), so the learned policy drives the same episodes as the
papers' policies and the oracle (paired comparisons, :mod:`jaxtrail.drive.compare`).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Callable, NamedTuple, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from gymnax.wrappers.purerl import LogWrapper

from jaxtrail.drive.env import EnvParams
from jaxtrail.models import prepare_images
from jaxtrail.drive.episodes import Decision
from jaxtrail.drive.rl import GymnaxTrailEnv, geometry


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """PPO's settings (static: each is part of the compiled program).

    Attributes:
      num_envs: environments stepped in parallel (vmapped).
      num_steps: steps of each environment per rollout (one update per rollout).
      total_timesteps: environment steps in all (``num_envs x num_steps`` per update).
      update_epochs: passes over a rollout per update.
      num_minibatches: minibatches per pass.
      gamma: discount per decision.
      gae_lambda: GAE's lambda.
      clip_eps: the ratio's clipping range.
      ent_coef: weight of the entropy bonus.
      vf_coef: weight of the value loss.
      max_grad_norm: gradients clipped to this global norm.
      learning_rate: Adam's step size (the start of the schedule when ``anneal_lr``).
      anneal_lr: the learning rate falls linearly to 0 over the updates.
      hidden: widths of the actor's and the critic's tanh layers.
    """

    num_envs: int = 64
    num_steps: int = 128
    total_timesteps: int = 2_000_000
    update_epochs: int = 4
    num_minibatches: int = 8
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_eps: float = 0.2
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    learning_rate: float = 3e-4
    anneal_lr: bool = True
    hidden: tuple[int, ...] = (64, 64)

    def __post_init__(self):
        for name in ("num_envs", "num_steps", "total_timesteps", "update_epochs", "num_minibatches"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ValueError(f"PPOConfig.{name}: expected an int >= 1, got {value!r}")
        if self.num_updates < 1:
            raise ValueError(f"PPOConfig.total_timesteps: {self.total_timesteps} is less than one rollout "
                             f"(num_envs x num_steps = {self.num_envs * self.num_steps})")
        if (self.num_envs * self.num_steps) % self.num_minibatches:
            raise ValueError(f"PPOConfig.num_minibatches: {self.num_minibatches} does not divide a rollout's "
                             f"{self.num_envs * self.num_steps} transitions")
        for name in ("gamma", "gae_lambda"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"PPOConfig.{name}: expected a number in [0, 1], got {getattr(self, name)!r}")
        hidden = tuple(int(h) for h in self.hidden)
        if not hidden or min(hidden) < 1:
            raise ValueError(f"PPOConfig.hidden: expected positive layer widths, got {self.hidden!r}")
        object.__setattr__(self, "hidden", hidden)

    @property
    def num_updates(self) -> int:
        return int(self.total_timesteps) // (int(self.num_envs) * int(self.num_steps))


class ActorCritic(nn.Module):
    """Logits over ``num_actions`` classes and a value, from separate tanh MLPs on a flat
    observation ``[..., D]`` (image bytes scaled to [0, 1])."""

    hidden: Sequence[int]
    num_actions: int = 3

    @nn.compact
    def __call__(self, obs):
        x = jnp.asarray(obs, jnp.float32)
        if obs.dtype == jnp.uint8:  # image bytes (a flattened image observation)
            x = x / 255.0
        actor, critic = x, x
        for width in self.hidden:
            actor = nn.tanh(nn.Dense(width, kernel_init=nn.initializers.orthogonal(np.sqrt(2)))(actor))
            critic = nn.tanh(nn.Dense(width, kernel_init=nn.initializers.orthogonal(np.sqrt(2)))(critic))
        logits = nn.Dense(self.num_actions, kernel_init=nn.initializers.orthogonal(0.01))(actor)
        value = nn.Dense(1, kernel_init=nn.initializers.orthogonal(1.0))(critic)
        return logits, value[..., 0]


class TrainState(NamedTuple):
    """The network's parameters, the optimiser's state and the updates done."""

    params: dict
    opt_state: optax.OptState
    step: jax.Array


class Transition(NamedTuple):
    obs: jax.Array
    action: jax.Array
    log_prob: jax.Array
    value: jax.Array
    reward: jax.Array
    done: jax.Array
    returned: jax.Array
    episode_return: jax.Array
    intervened: jax.Array
    metres: jax.Array


@functools.lru_cache(maxsize=16)
def network(hidden: tuple[int, ...], num_actions: int = 3) -> ActorCritic:
    """The actor-critic of ``hidden`` (one object per arguments, so that policies built on it
    share their compiled episodes)."""
    return ActorCritic(tuple(hidden), num_actions)


def _per_env(params: EnvParams, num_envs: int) -> EnvParams:
    """``params`` ``[C, ...]`` gathered to ``[num_envs, ...]``: environment ``i`` drives course ``i mod C``."""
    courses = jax.tree.leaves(params)[0].shape[0]
    index = jnp.arange(num_envs) % courses
    return jax.tree.map(lambda x: jnp.asarray(x)[index], params)


def _chosen(log_probs, action):
    """``log_probs[i, action[i]]``: each sample's log-probability of the class taken."""
    return jnp.take_along_axis(log_probs, action[:, None], axis=1)[:, 0]


def make_train(config: PPOConfig, env: GymnaxTrailEnv, params: EnvParams, features: Callable | None = None) -> Callable:
    """``train(key) -> (TrainState, metrics)``, pure and jittable (module docstring).

    Args:
      config: PPO's settings.
      env: the environment (discrete actions; any observation).
      params: the courses, stacked along a leading axis (:meth:`GymnaxTrailEnv.stacked_params`).
      features: ``features(obs) -> Float[Array, "D"]``, a fixed map of one observation to the
        network's input (a frozen classifier's outputs, :func:`classifier_features`); the
        rollouts keep only these. ``None``: the observation itself.

    Raises:
      ValueError: an environment with continuous actions, image observations neither flat nor
        mapped by ``features``, or ``params`` without a course axis.
    """
    if env.action != "discrete":
        raise ValueError(f"env: PPO here learns the discrete classes; got an environment with {env.action!r} actions")
    if features is None and env.observation != "geometry" and not env.flatten:
        raise ValueError(f"env: the network takes flat observations; give an environment with flatten=True or a "
                         f"features map for its {env.observation!r} observations")
    if jnp.ndim(params.width_m) != 1:
        raise ValueError("params: expected courses stacked along a leading axis (GymnaxTrailEnv.stacked_params)")
    cfg = config
    env_params = _per_env(params, cfg.num_envs)
    wrapped = LogWrapper(env)
    net = network(cfg.hidden, env.num_actions)
    batch = cfg.num_envs * cfg.num_steps
    minibatch = batch // cfg.num_minibatches

    def schedule(count):
        done = count // (cfg.num_minibatches * cfg.update_epochs)
        return cfg.learning_rate * (1.0 - done / cfg.num_updates)

    tx = optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm),
                     optax.adam(schedule if cfg.anneal_lr else cfg.learning_rate, eps=1e-5))
    reset = jax.vmap(wrapped.reset)
    step = jax.vmap(wrapped.step)
    embed = jax.vmap(features) if features is not None else (lambda obs: obs)

    def loss_fn(net_params, batch_: Transition, advantages, targets):
        logits, value = net.apply(net_params, batch_.obs)
        log_probs = jax.nn.log_softmax(logits)
        log_prob = _chosen(log_probs, batch_.action)
        clipped_value = batch_.value + jnp.clip(value - batch_.value, -cfg.clip_eps, cfg.clip_eps)
        value_loss = 0.5 * jnp.maximum((value - targets) ** 2, (clipped_value - targets) ** 2).mean()
        ratio = jnp.exp(log_prob - batch_.log_prob)
        adv = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
        actor_loss = -jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - cfg.clip_eps, 1 + cfg.clip_eps) * adv).mean()
        entropy = -(jnp.exp(log_probs) * log_probs).sum(-1).mean()
        total = actor_loss + cfg.vf_coef * value_loss - cfg.ent_coef * entropy
        return total, (value_loss, actor_loss, entropy)

    def train(key):
        k_init, k_reset, k_run = jax.random.split(key, 3)
        obs, env_state = reset(jax.random.split(k_reset, cfg.num_envs), env_params)
        obs = embed(obs)
        net_params = net.init(k_init, jnp.zeros(obs.shape[1:], obs.dtype))
        state = TrainState(net_params, tx.init(net_params), jnp.int32(0))

        def env_step(carry, key):
            state, env_state, obs = carry
            k_act, k_step = jax.random.split(key)
            logits, value = net.apply(state.params, obs)
            action = jax.random.categorical(k_act, logits)
            log_prob = _chosen(jax.nn.log_softmax(logits), action)
            next_obs, env_state, reward, terminated, truncated, info = step(
                jax.random.split(k_step, cfg.num_envs), env_state, action, env_params)
            next_obs = embed(next_obs)
            # A time limit is no end: bootstrap from the value of the truncated episode's last observation.
            _, final_value = net.apply(state.params, embed(info["final_observation"]))
            reward = reward + cfg.gamma * final_value * (truncated & ~terminated)
            transition = Transition(obs, action, log_prob, value, reward, terminated | truncated,
                                    info["returned_episode"], info["returned_episode_returns"],
                                    info["intervened"], info["metres"])
            return (state, env_state, next_obs), transition

        def update(carry, key):
            state, env_state, obs = carry
            k_roll, k_perm = jax.random.split(key)
            (state, env_state, obs), traj = jax.lax.scan(env_step, (state, env_state, obs),
                                                         jax.random.split(k_roll, cfg.num_steps))
            _, last_value = net.apply(state.params, obs)

            def gae(carry, t):
                advantage, next_value = carry
                live = 1.0 - t.done.astype(jnp.float32)
                delta = t.reward + cfg.gamma * next_value * live - t.value
                advantage = delta + cfg.gamma * cfg.gae_lambda * live * advantage
                return (advantage, t.value), advantage

            _, advantages = jax.lax.scan(gae, (jnp.zeros_like(last_value), last_value), traj, reverse=True)
            targets = advantages + traj.value
            flat = lambda x: x.reshape((batch,) + x.shape[2:])
            data = (jax.tree.map(flat, traj), flat(advantages), flat(targets))

            def epoch(state, key):
                order = jax.random.permutation(key, batch)
                shuffled = jax.tree.map(lambda x: x[order].reshape((cfg.num_minibatches, minibatch) + x.shape[1:]),
                                        data)

                def minibatch_step(state, mb):
                    (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.params, *mb)
                    updates, opt_state = tx.update(grads, state.opt_state, state.params)
                    return TrainState(optax.apply_updates(state.params, updates), opt_state, state.step), (loss, *aux)

                return jax.lax.scan(minibatch_step, state, shuffled)

            state, losses = jax.lax.scan(epoch, state, jax.random.split(k_perm, cfg.update_epochs))
            state = state._replace(step=state.step + 1)
            ended = traj.returned.astype(jnp.float32)
            metrics = {
                "episode_return": jnp.where(ended.sum() > 0, (traj.episode_return * ended).sum()
                                            / jnp.maximum(ended.sum(), 1.0), jnp.nan),
                "episodes": ended.sum(),
                "interventions_per_100m": 100.0 * traj.intervened.sum() / jnp.maximum(traj.metres.sum(), 1e-6),
                "loss": losses[0].mean(), "value_loss": losses[1].mean(), "actor_loss": losses[2].mean(),
                "entropy": losses[3].mean(),
            }
            return (state, env_state, obs), metrics

        (state, _, _), metrics = jax.lax.scan(update, (state, env_state, obs),
                                              jax.random.split(k_run, cfg.num_updates))
        return state, metrics

    return train


def training_courses(key, n: int, length_m: int = 200, max_curvature: float = 0.15, width_m: float = 2.0) -> list:
    """``n`` random courses to learn on (:func:`jaxtrail.drive.courses.random_course` of
    ``fold_in(key, i)``), none of them a course the papers drove: a policy trained here and
    driven on ``straight100``, ``zigzag300`` and ``zigzag500`` meets courses it never saw.
    ``max_curvature`` 0.15 rad per metre reaches the zigzags' 8 m turns (0.125)."""
    from jaxtrail.drive.courses import random_course

    if isinstance(n, bool) or int(n) != n or n < 1:
        raise ValueError(f"n: expected an int >= 1, got {n!r}")
    return [random_course(jax.random.fold_in(key, i), length_m, max_curvature=max_curvature, width_m=width_m)
            for i in range(int(n))]


def classifier_features(ground_model, ground_params, aerial_model=None, aerial_params=None) -> Callable:
    """``features(obs) -> Float[Array, "3"]`` or ``"6"``: the frozen classifiers' class
    probabilities of an image observation (``"ground"``: the ground CNN's; ``"images"``, a
    ``{"ground", "aerial"}`` dict: the ground CNN's, then the aerial CNN's), the decisions
    the papers' fusion heads take as their ``decision`` input. The parameters are closed
    over (constants of the compiled program: they are not trained)."""

    def probabilities(model, params, image):
        return model.apply(params, prepare_images(image[None], model.image_size))[1]["probs"][0]

    def features(obs):
        if not isinstance(obs, dict):
            return probabilities(ground_model, ground_params, obs)
        if aerial_model is None:
            raise ValueError("classifier_features: an observation of both images needs the aerial classifier too")
        return jnp.concatenate([probabilities(ground_model, ground_params, obs["ground"]),
                                probabilities(aerial_model, aerial_params, obs["aerial"])])

    return features


def greedy_policy(hidden: tuple[int, ...], features: Callable | None = None) -> Callable:
    """A :mod:`jaxtrail.drive.episodes` policy of a trained network:
    ``policy((net_params, bound, latency_s), key, obs, state)`` takes the most probable class
    (one-hot). Its input: :func:`jaxtrail.drive.rl.geometry` of ``state`` (``features``
    None; ``bound`` the course's :func:`jaxtrail.drive.rl.departure_bound`), else
    ``features`` of the images, as ``{"ground", "aerial"}`` (the network was trained on
    ``"images"`` observations). ``latency_s``: the decision's latency. One function object
    per arguments (``features`` by identity), so that equal calls share compiled episodes."""
    return _greedy_policy(tuple(int(h) for h in hidden), features)


@functools.lru_cache(maxsize=16)
def _greedy_policy(hidden: tuple[int, ...], features: Callable | None) -> Callable:
    net = network(hidden)

    def policy(policy_params, key, obs, state):
        net_params, bound, latency_s = policy_params
        x = geometry(state, bound) if features is None else features({"ground": obs.ground, "aerial": obs.aerial})
        logits, _ = net.apply(net_params, x)
        return Decision(jax.nn.one_hot(jnp.argmax(logits), 3), jnp.asarray(latency_s, jnp.float32), jnp.bool_(False))

    return policy


__all__ = ["ActorCritic", "PPOConfig", "TrainState", "classifier_features", "greedy_policy", "make_train", "network", "training_courses"]
