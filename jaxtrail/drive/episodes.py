"""Episodes: one ``lax.scan`` over decisions, vmappable over episodes, with interventions.

At each decision the policy gives class probabilities, the controller a command, and the
robot drives a metre (the command taking effect after the decision's latency:
:func:`jaxtrail.drive.robot.advance`). A **departure** (lateral offset beyond half the
trail's width plus ``margin_m``, or a heading error beyond ``max_heading_error_deg``) counts
as an intervention: the robot is put back on the centreline at its nearest point, heading
along it, and continues, as human operators do in the trail-following literature. An
episode ends at the course's end (later decisions leave the state as it is).

Policies are functions ``policy(key, view) -> (probs [3], latency_s)`` of a
:class:`View` of the robot against the course; :func:`oracle` steers from the true trail
direction (to check a course and the controller), :func:`always` says one class.
"""

from __future__ import annotations

import functools
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from jaxtrail.drive.courses import Course
from jaxtrail.drive.robot import Controller, RobotState, advance, command, relative_to_course
from jaxtrail.labels import DEFAULT_BETA_DEG, label_from_angle


class EpisodeConfig(NamedTuple):
    """Attributes: the controller, the departure rule (``margin_m`` beyond half the width,
    ``max_heading_error_deg``), the oracle's ``lookahead_m`` and the decisions' cap
    (``None``: 1.5 x the course's length)."""

    controller: Controller = Controller()
    margin_m: float = 0.5
    max_heading_error_deg: float = 60.0
    lookahead_m: float = 5.0
    max_decisions: int | None = None


class View(NamedTuple):
    """What a geometric policy sees: ``s`` [m], ``lateral`` [m], ``heading_error`` [rad],
    ``alpha_deg`` (the trail ``lookahead_m`` ahead, labels' convention)."""

    s: jax.Array
    lateral: jax.Array
    heading_error: jax.Array
    alpha_deg: jax.Array


class EpisodeResult(NamedTuple):
    """Per decision ``[T]`` arrays, and the totals.

    Attributes:
      position: ``[T, 2]`` after each decision. lateral: ``[T]``. intervened: ``[T]`` bool.
      blind_m: ``[T]`` metres travelled under a stale command. active: ``[T]`` bool (before
      the end). interventions: total. metres: travelled (active decisions). time_s: to
      finish (or to the last active decision).
    """

    position: jax.Array
    lateral: jax.Array
    intervened: jax.Array
    blind_m: jax.Array
    active: jax.Array
    interventions: jax.Array
    metres: jax.Array
    time_s: jax.Array


def oracle(beta_deg: float = DEFAULT_BETA_DEG, latency_s: float = 0.0) -> Callable:
    """The policy a perfect classifier would be: the one-hot label of the true trail angle."""

    def policy(key, view: View):
        return jax.nn.one_hot(label_from_angle(view.alpha_deg, beta_deg), 3), jnp.float32(latency_s)

    return policy


def always(label: int, latency_s: float = 0.0) -> Callable:
    """A policy that always says ``label`` (ML = 0, GS = 1, MR = 2)."""
    if label not in (0, 1, 2):
        raise ValueError(f"label: expected 0 (ML), 1 (GS) or 2 (MR), got {label!r}")
    return lambda key, view: (jax.nn.one_hot(label, 3), jnp.float32(latency_s))


def make_step(course: Course, policy: Callable, config: EpisodeConfig = EpisodeConfig()):
    """``(init, step, decisions)``: the episode's start carry, one decision
    ``step(carry, key) -> (carry, outputs)`` (pure), and the decisions' cap.

    :func:`run_episode` scans ``step``; stepping it from Python gives the same episode.
    """
    vertices = course.vertices
    length = float(course.length_m)
    steps = int(config.max_decisions or round(1.5 * length))
    start_dir = vertices[1] - vertices[0]
    state = RobotState(vertices[0], jnp.arctan2(start_dir[1], start_dir[0]),
                       jnp.float32(config.controller.min_speed), jnp.float32(0.0))
    half_width = course.width_m / 2 + config.margin_m
    max_heading = jnp.deg2rad(config.max_heading_error_deg)

    def decide(carry, key):
        state, done, time_s = carry
        s, lateral, heading_error, alpha = relative_to_course(vertices, state.position, state.yaw, config.lookahead_m)
        probs, latency = policy(key, View(s, lateral, heading_error, alpha))
        speed, yaw_rate = command(probs, config.controller)
        moved, blind = advance(state, speed, yaw_rate, latency)
        s1, lateral1, heading1, _ = relative_to_course(vertices, moved.position, moved.yaw, config.lookahead_m)
        departed = (jnp.abs(lateral1) > half_width) | (jnp.abs(heading1) > max_heading)
        # An intervention: back on the centreline at the nearest point, heading along it.
        i = jnp.clip(jnp.floor(s1).astype(jnp.int32), 0, vertices.shape[0] - 2)
        tangent = vertices[i + 1] - vertices[i]
        on_line = vertices[i] + (s1 - i) * tangent
        reset = RobotState(on_line, jnp.arctan2(tangent[1], tangent[0]), moved.speed, jnp.float32(0.0))
        moved = jax.tree.map(lambda r, m: jnp.where(departed, r, m), reset, moved)
        active = ~done
        new = jax.tree.map(lambda m, o: jnp.where(active, m, o), moved, state)
        time_s = time_s + jnp.where(active, blind / jnp.maximum(state.speed, 1e-6)
                                    + (1.0 - blind) / jnp.maximum(speed, 1e-6), 0.0)
        done = done | (s1 >= length - 1.0)
        out = (new.position, jnp.where(departed, 0.0, lateral1), departed & active, jnp.where(active, blind, 0.0), active)
        return (new, done, time_s), out

    return (state, jnp.bool_(False), jnp.float32(0.0)), decide, steps


def run_episode(key, course: Course, policy: Callable, config: EpisodeConfig = EpisodeConfig()) -> EpisodeResult:
    """One episode from the course's start, heading along it (pure; jit and vmap over ``key``)."""
    init, step, steps = make_step(course, policy, config)
    keys = jax.random.split(key, steps)
    (_, _, time_s), (position, lateral, intervened, blind, active) = jax.lax.scan(step, init, keys)
    return EpisodeResult(position, lateral, intervened, blind, active, jnp.sum(intervened),
                         jnp.sum(active).astype(jnp.float32), time_s)


@functools.partial(jax.jit, static_argnames=("policy", "config"))
def _episodes(keys, vertices, heights, width_m, *, policy, config):
    course = Course("", vertices, heights, width_m)
    return jax.vmap(lambda k: run_episode(k, course, policy, config))(keys)


def run_episodes(key, course: Course, policy: Callable, episodes: int, config: EpisodeConfig = EpisodeConfig()):
    """``episodes`` episodes in one jitted, vmapped call (their keys split from ``key``).

    The compiled call is kept per (policy, config, course length and episodes): another
    course of the same length, or new keys, reuse it. ``policy`` is a static argument, so
    keep one policy object (``oracle()`` builds a new one each call).
    """
    if isinstance(episodes, bool) or int(episodes) != episodes or episodes < 1:
        raise ValueError(f"episodes: expected an int >= 1, got {episodes!r}")
    return _episodes(jax.random.split(key, int(episodes)), course.vertices, course.heights,
                     jnp.float32(course.width_m), policy=policy, config=config)


__all__ = ["EpisodeConfig", "EpisodeResult", "View", "always", "make_step", "oracle", "run_episode", "run_episodes"]
