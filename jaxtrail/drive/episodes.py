"""Episodes: decisions in a ``lax.while_loop`` over :class:`jaxtrail.drive.env.TrailEnv`,
vmapped over episodes and policies.

A policy is a pure function ``policy(policy_params, key, obs, state) -> Decision``: the
class probabilities the controller steers by, the decision's latency, and whether it was
fused. ``policy_params`` are arrays (a grid of thresholds, say, is a leading axis to vmap
over); ``state`` is the environment's (:class:`jaxtrail.drive.env.EnvState`), which a
geometric policy reads and an image policy ignores. :func:`oracle` steers from the true
trail direction (to check a course and the controller, not the classifiers), :func:`always`
says one class; :mod:`jaxtrail.drive.policies` builds the papers' policies from a run.

Decision ``i`` sees the images rendered with key ``observation_key(key, i)`` (
:func:`observation_key`) at the pose recorded after decision ``i - 1`` (the start for
``i = 0``), so any decision's images can be rendered again from the records.

An episode takes at most ``params.max_steps_in_episode`` decisions and stops at the course's end; its
per-decision records are ``[steps]`` arrays whose entries after the end are inactive
(``active`` False). Its disturbances (:mod:`jaxtrail.drive.disturbances`) are drawn from its
reset key, the key of decision 0's images, so every policy row that drives the episode's key
meets the same events at the same arclengths. The loop is a ``while_loop``, not a scan, so that a batch of episodes
stops when its last episode finishes rather than at the step cap (under ``vmap``, finished
episodes wait, unchanged, for the rest).
"""

from __future__ import annotations

import functools
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from jaxtrail.checks import check_compiled_fits
from jaxtrail.drive.env import EnvParams, TrailEnv
from jaxtrail.labels import DEFAULT_BETA_DEG, label_from_angle


class Decision(NamedTuple):
    """A policy's output: ``probs`` [3], ``latency_s`` [], ``fused`` [] bool."""

    probs: jax.Array
    latency_s: jax.Array
    fused: jax.Array


class EpisodeResult(NamedTuple):
    """Per decision ``[T]`` arrays (``T``: the records' length, the step cap unless
    :func:`run_episodes` is given a longer one), and the totals.

    Attributes:
      position: ``[T, 2]`` the robot after each decision, ``yaw`` ``[T]``, ``s`` ``[T]`` its
      arclength. drone: ``[T, 2]`` its drone, ``drone_yaw`` ``[T]``.
      lateral: ``[T]`` offset after the metre (0 after an intervention). intervened: ``[T]``.
      blind_m: ``[T]`` metres under a stale command. latency_s: ``[T]``. fused: ``[T]``.
      probs: ``[T, 3]`` what the controller steered by. active: ``[T]`` before the end.
      disturbed: ``[T]`` a disturbance fired at the decision's end
      (:mod:`jaxtrail.drive.disturbances`), ``disturbance_deg`` ``[T]`` the heading error it
      set; recovered: ``[T]`` a pending disturbance recovered there, ``recovery_m`` ``[T]``
      the metres that took; failed: ``[T]`` a pending disturbance ended in that decision's
      intervention.
      interventions: total. disturbances, recoveries: totals (a disturbance neither
      recovered nor failed is unresolved at the end). metres: travelled (a decision's cycle: its blind metres and its metre
      under its own command, or less where the clock ended it, :func:`jaxtrail.drive.robot.advance`). progress_m: the
      arclength reached. time_s: to finish (or to the last decision). finished: reached
      the end before the step cap.
    """

    position: jax.Array
    yaw: jax.Array
    drone: jax.Array
    drone_yaw: jax.Array
    s: jax.Array
    lateral: jax.Array
    intervened: jax.Array
    blind_m: jax.Array
    latency_s: jax.Array
    fused: jax.Array
    probs: jax.Array
    active: jax.Array
    disturbed: jax.Array
    disturbance_deg: jax.Array
    recovered: jax.Array
    recovery_m: jax.Array
    failed: jax.Array
    interventions: jax.Array
    disturbances: jax.Array
    recoveries: jax.Array
    metres: jax.Array
    progress_m: jax.Array
    time_s: jax.Array
    finished: jax.Array


def oracle(beta_deg: float = DEFAULT_BETA_DEG, latency_s: float = 0.0) -> Callable:
    """The policy a perfect classifier would be: the one-hot label of the true trail angle.

    One function object per ``(beta_deg, latency_s)``: ``run_episodes`` takes the policy as a
    static argument, so equal calls share its compiled episodes."""
    return _oracle(float(beta_deg), float(latency_s))


@functools.lru_cache(maxsize=64)
def _oracle(beta_deg: float, latency_s: float) -> Callable:
    def policy(policy_params, key, obs, state):
        probs = jax.nn.one_hot(label_from_angle(state.view.alpha_deg, beta_deg), 3)
        return Decision(probs, jnp.float32(latency_s), jnp.bool_(False))

    return policy


def always(label: int, latency_s: float = 0.0) -> Callable:
    """A policy that always says ``label`` (ML = 0, GS = 1, MR = 2); one function object per
    arguments, as :func:`oracle`."""
    if label not in (0, 1, 2):
        raise ValueError(f"label: expected 0 (ML), 1 (GS) or 2 (MR), got {label!r}")
    return _always(int(label), float(latency_s))


@functools.lru_cache(maxsize=64)
def _always(label: int, latency_s: float) -> Callable:
    return lambda policy_params, key, obs, state: Decision(jax.nn.one_hot(label, 3), jnp.float32(latency_s),
                                                           jnp.bool_(False))


def observation_key(key, i: int):
    """The key of the images decision ``i`` of the episode of ``key`` sees (see the module
    docstring): the reset's key for ``i = 0``, else the key of decision ``i - 1``'s step."""
    k_reset, k_loop = jax.random.split(key)
    if i == 0:
        return k_reset
    return jax.random.split(jax.random.fold_in(k_loop, i - 1))[1]


def observation_keys(key, n: int):
    """``[observation_key(key, i) for i in range(n)]`` as one array of keys, from one compiled
    call (compiled per power-of-two bucket of ``n``, then cut), where the loop dispatched three
    operations per decision."""
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise ValueError(f"n: expected an int >= 1, got {n!r}")
    return _observation_keys(key, 1 << (int(n) - 1).bit_length())[:int(n)]


@functools.partial(jax.jit, static_argnums=1)
def _observation_keys(key, n: int):
    k_reset, k_loop = jax.random.split(key)
    later = jax.vmap(lambda i: jax.random.split(jax.random.fold_in(k_loop, i))[1])(jnp.arange(n - 1))
    return jnp.concatenate([k_reset[None], later])


def run_episode(key, env: TrailEnv, params: EnvParams, policy: Callable, policy_params=None,
                steps: int | None = None) -> EpisodeResult:
    """One episode from the course's start (pure: jit it, vmap it over keys or parameters).

    Args:
      key: the episode's key (sensor noise, nuisances, the policy's own draws).
      env, params: the environment and its parameters.
      policy, policy_params: the policy (see the module docstring) and its arrays.
      steps: the records' length (static); ``None``: ``params.max_steps_in_episode``, which must then
        be a Python int.
    """
    steps = int(params.max_steps_in_episode if steps is None else steps)
    k_reset, k_loop = jax.random.split(key)
    obs, state = env.reset_env(k_reset, params)
    zeros = lambda *shape, dtype=jnp.float32: jnp.zeros((steps, *shape), dtype)
    records = {"position": zeros(2), "yaw": zeros(), "drone": zeros(2), "drone_yaw": zeros(), "s": zeros(),
               "lateral": zeros(), "intervened": zeros(dtype=bool),
               "blind_m": zeros(), "latency_s": zeros(), "fused": zeros(dtype=bool), "probs": zeros(3),
               "active": zeros(dtype=bool), "disturbed": zeros(dtype=bool), "disturbance_deg": zeros(),
               "recovered": zeros(dtype=bool), "recovery_m": zeros(), "failed": zeros(dtype=bool)}

    def cond(carry):
        i, _, state, _, _ = carry
        return (i < steps) & ~state.done

    def body(carry):
        i, obs, state, records, metres = carry
        k_policy, k_env = jax.random.split(jax.random.fold_in(k_loop, i))
        decision = policy(policy_params, k_policy, obs, state)
        action = jnp.concatenate([jnp.asarray(decision.probs, jnp.float32),
                                  jnp.asarray(decision.latency_s, jnp.float32)[None]])
        obs, state, _, _, info = env.step_env(k_env, state, action, params)
        row = {"position": state.robot.position, "yaw": state.robot.yaw, "drone": state.drone.position,
               "drone_yaw": state.drone.yaw, "s": state.view.s, "lateral": info["lateral"],
               "intervened": info["intervened"], "blind_m": info["blind_m"], "latency_s": info["latency_s"],
               "fused": jnp.asarray(decision.fused, bool) & info["active"], "probs": action[:3],
               "active": info["active"],
               **{k: info[k] for k in ("disturbed", "disturbance_deg", "recovered", "recovery_m", "failed")}}
        records = {k: records[k].at[i].set(row[k]) for k in records}
        return i + 1, obs, state, records, metres + info["metres"]

    # The constant carries start from a zero that depends on the key: under vmap they are then
    # batched from the start, and the loop's batching rule batches the body once, where constant
    # carries (found batched after a first pass, then all batched by the batched stop test) took
    # it three passes over the body (renders, classifiers, heads): about half of the episodes'
    # tracing. Adding zero changes no value.
    anchor = jax.random.key_data(k_loop).reshape(-1)[0] * 0
    carry = (jnp.int32(0), obs, state, records, jnp.float32(0.0))
    carry = jax.tree.map(lambda v: v + anchor.astype(v.dtype) if v.dtype != bool else v | (anchor > 0), carry)
    _, _, state, records, metres = jax.lax.while_loop(cond, body, carry)
    return EpisodeResult(
        **records, interventions=state.interventions, disturbances=state.disturbances,
        recoveries=state.recoveries, metres=metres,
        progress_m=state.view.s, time_s=state.time_s,
        finished=state.view.s >= params.scenery.length_m - 1.0)


@functools.partial(jax.jit, static_argnames=("env", "policy", "steps", "row_axes"))
def _episodes(keys, params, policy_params, *, env, policy, steps, row_axes):
    one = lambda k, pp: run_episode(k, env, params, policy, pp, steps)
    if row_axes is None:
        return jax.vmap(one, in_axes=(0, None))(keys, policy_params)
    # Rows x episodes as one batch axis: one vmap of the episode (a nested vmap batched the
    # episode's loop twice, the second time over the first's batched body: it traced and
    # compiled about twice as long).
    axes = jax.tree.broadcast(row_axes, policy_params, is_leaf=lambda x: x is None)
    rows = {jnp.shape(leaf)[axis] for axis, leaf in zip(jax.tree.leaves(axes, is_leaf=lambda x: x is None),
                                                       jax.tree.leaves(policy_params)) if axis is not None}
    (n_rows,) = rows
    n_keys = keys.shape[0]
    flat_keys = jnp.tile(keys, n_rows)
    flat_params = jax.tree.map(
        lambda axis, leaf: leaf if axis is None else jnp.repeat(jnp.moveaxis(leaf, axis, 0), n_keys, axis=0),
        axes, policy_params, is_leaf=lambda x: x is None)
    flat_axes = jax.tree.map(lambda axis: None if axis is None else 0, axes, is_leaf=lambda x: x is None)
    out = jax.vmap(one, in_axes=(0, flat_axes))(flat_keys, flat_params)
    return jax.tree.map(lambda x: x.reshape((n_rows, n_keys) + x.shape[1:]), out)


_TOTALS = ("interventions", "disturbances", "recoveries", "metres", "progress_m", "time_s", "finished")


def first_records(result: EpisodeResult, steps: int) -> EpisodeResult:
    """``result`` with only its first ``steps`` per-decision records (the totals as they
    are), for any leading batch axes: :func:`run_episodes`'s records cut to a cap (NumPy or
    JAX arrays)."""
    axis = jnp.ndim(result.interventions)  # the records' axis follows the batch axes
    cut = lambda name, x: x if name in _TOTALS else x[(slice(None),) * axis + (slice(0, int(steps)),)]
    return EpisodeResult(**{name: cut(name, x) for name, x in result._asdict().items()})


def episode_keys(key, episodes: int):
    """The episodes' keys :func:`run_episodes` drives with (split from ``key``)."""
    return jax.random.split(key, int(episodes))


def run_episodes(key, env: TrailEnv, params: EnvParams, policy: Callable, episodes: int, policy_params=None, *,
                 row_axes=None, steps: int | None = None) -> EpisodeResult:
    """``episodes`` episodes in one jitted, vmapped call (their keys split from ``key``).

    Args:
      row_axes: ``None``, or a pytree prefix of ``policy_params`` (as ``jax.vmap``'s
        ``in_axes``) marking the leaves with a leading axis ``R`` of policy rows (say,
        thresholds) to vmap over too: the results are then ``[R, episodes, ...]``, else
        ``[episodes, ...]``. Every row drives the same episodes' keys (common random numbers),
        so the same disturbances.
      steps: the records' length ``T`` (static), at least the step cap
        ``params.max_steps_in_episode`` (a Python int); ``None``: the cap. The cap is passed
        traced, so courses of different caps share one compiled call of one ``T`` (the
        records after a course's own cap are inactive: slice them off to compare).

    The compiled call is kept per (env, policy, records' length, row axes) and the shapes of
    ``params`` and ``policy_params``: other courses padded to the same shapes (see
    :func:`jaxtrail.drive.scenery.sceneries`), new keys, caps or parameter values reuse it.
    ``policy`` and ``env`` are static arguments: equal ones must be one object, as
    :func:`oracle`, :func:`always` and :func:`jaxtrail.drive.policies.make_policy` return
    for equal arguments (a new closure per call would trace and compile the episodes again).
    """
    if isinstance(episodes, bool) or int(episodes) != episodes or episodes < 1:
        raise ValueError(f"episodes: expected an int >= 1, got {episodes!r}")
    cap = int(params.max_steps_in_episode)
    steps = cap if steps is None else int(steps)
    if steps < cap:
        raise ValueError(f"steps: the records' length {steps} is shorter than the step cap {cap}")
    params = params._replace(max_steps_in_episode=jnp.int32(cap))
    keys = episode_keys(key, episodes)
    # Compiled first (JAX keeps it: the call below reuses it) so that a request whose buffers
    # cannot fit is refused with XLA's estimate instead of failing inside the call.
    compiled = _episodes.lower(keys, params, policy_params, env=env, policy=policy, steps=steps,
                               row_axes=row_axes).compile()
    check_compiled_fits(compiled, int(episodes), "episodes (each with all its policy rows)", "episode")
    return _episodes(keys, params, policy_params, env=env, policy=policy, steps=steps, row_axes=row_axes)


__all__ = ["Decision", "EpisodeResult", "always", "episode_keys", "first_records", "observation_key", "observation_keys",
           "oracle", "run_episode", "run_episodes"]
