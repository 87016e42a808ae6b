"""The trail as an environment with gymnax's interface: pure ``reset`` and ``step``.

``TrailEnv(world)`` follows ``gymnax.environments.environment.Environment`` (gymnax 1.1)
without importing gymnax: ``reset(key, params) -> (obs, state)`` and
``step(key, state, action, params) -> (obs, state, reward, terminated, truncated, info)``,
which resets automatically when an episode ends (gymnax's convention: the finished
episode's last observation is ``info["final_observation"]``), over the non-resetting
``reset_env`` and ``step_env -> (obs, state, reward, terminated, info)``. ``terminated``
is the course's end, ``truncated`` the step cap ``params.max_steps_in_episode``. Everything
is a pytree of arrays, so ``jax.jit``, ``jax.vmap`` and ``lax.scan`` apply, and gymnax's
wrappers (``gymnax.wrappers.LogWrapper``, ...) wrap it.

* **Observation**: both camera images of the new pose, ``Observation(ground, aerial)``,
  ``UInt8[Array, "H W 3"]`` each (:func:`jaxtrail.drive.scenery.render_views`); with
  ``render=False`` the images are empty ``[0]`` arrays and only the geometry runs.
* **Action**: ``Float[Array, "4"]``: the class probabilities ``P(ML), P(GS), P(MR)`` the
  controller turns into a command, and the decision's latency in seconds (how long the
  robot drives on under its previous command). A 3-value action takes
  ``params.latency_s``.
* **Step**: one decision's cycle (:func:`jaxtrail.drive.robot.advance`): the whole latency
  under the previous command (``speed x latency`` metres, blind), then one metre under the new
  one, ``blind + 1`` metres in ``latency + 1 / speed`` seconds; the next observation is taken
  at the end of the cycle. The aerial robot keeps station over the cycle's seconds
  (:func:`jaxtrail.drive.robot.follow`). A departure (lateral offset
  beyond half the trail's width plus ``margin_m``, or a heading error beyond
  ``max_heading_error_deg``) is an intervention: the robot is put back on the centreline
  at its nearest point, heading along it, and its drone on its station. The episode
  terminates at the course's end (arclength within 1 m of it) and is truncated after
  ``max_steps_in_episode`` decisions.
* **Reward**: progress along the centreline in metres (arclength gained).

After an episode ends (``state.done``: terminated or truncated), ``step_env`` leaves the
state as it is (reward 0), so a loop of ``step_env`` holds a finished episode still.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxtrail.drive.courses import Course, course as named_course
from jaxtrail.drive.robot import (Controller, DroneState, RobotState, Station, advance, command, follow,
                                  relative_to_course, station_of)
from jaxtrail.drive.scenery import Scenery, course_scenery, render_views
from jaxtrail.world.config import WorldConfig, validate


class Rules(NamedTuple):
    """The departure rule and the oracle's look-ahead (metres, degrees)."""

    margin_m: float = 0.5
    max_heading_error_deg: float = 60.0
    lookahead_m: float = 5.0


class EnvParams(NamedTuple):
    """Everything an episode varies (arrays or floats: traced, so a new value never
    recompiles). ``scenery`` holds the course (its trail), ``width_m`` its width."""

    scenery: Scenery
    width_m: jax.Array
    controller: Controller = Controller()
    rules: Rules = Rules()
    station: Station = Station()
    latency_s: float = 0.0
    max_steps_in_episode: int = 750


class View(NamedTuple):
    """The robot against the course: ``s`` [m], ``lateral`` [m, left +], ``heading_error``
    [rad], ``alpha_deg`` (the trail ``lookahead_m`` ahead, the labels' convention)."""

    s: jax.Array
    lateral: jax.Array
    heading_error: jax.Array
    alpha_deg: jax.Array


class EnvState(NamedTuple):
    """The robot, its drone, where the robot stands (``view``), the seconds driven, the
    decisions taken (``time``, gymnax's step count), the interventions so far, and
    ``done`` (terminated or truncated)."""

    robot: RobotState
    drone: DroneState
    view: View
    time_s: jax.Array
    time: jax.Array
    interventions: jax.Array
    done: jax.Array


class Observation(NamedTuple):
    """The two cameras' images, ``UInt8[Array, "H W 3"]`` each."""

    ground: jax.Array
    aerial: jax.Array


def _view(params: EnvParams, robot: RobotState) -> View:
    return View(*relative_to_course(params.scenery.scene.centreline, robot.position, robot.yaw,
                                    params.rules.lookahead_m))


class TrailEnv:
    """A course to follow (see the module docstring).

    Args:
      world: the world whose cameras and look render the observations (static).
      render: render camera images (``False``: geometry only, empty observations).
      flat: the terrain is flat (every hill of zero height): the flat renderer runs.
      same_command: the drone flies the ground robot's commands instead of keeping station.
    """

    def __init__(self, world: WorldConfig, *, render: bool = True, flat: bool = False, same_command: bool = False):
        self.world = validate(world)
        self.render = bool(render)
        self.flat = bool(flat)
        self.same_command = bool(same_command)

    def _key(self):
        return (self.world, self.render, self.flat, self.same_command)

    def __eq__(self, other):  # equal settings, one compiled program (the env is a static argument)
        return isinstance(other, TrailEnv) and self._key() == other._key()

    def __hash__(self):
        return hash(self._key())

    def __repr__(self):
        return f"TrailEnv(render={self.render}, flat={self.flat}, same_command={self.same_command})"

    # gymnax's names ------------------------------------------------------------------
    @property
    def name(self) -> str:
        return "jaxtrail-TrailEnv"

    @property
    def num_actions(self) -> int:
        return 4

    @property
    def default_params(self) -> EnvParams:
        """``straight100`` with the scenery of key 0."""
        return self.params(named_course("straight100"), jax.random.key(0))

    def params(self, course: Course, key=None, *, scenery: Scenery | None = None, **fields) -> EnvParams:
        """Parameters for ``course`` (its scenery from ``key``, or ``scenery``), other fields
        of :class:`EnvParams` by name; ``max_steps_in_episode`` defaults to 1.5 x the
        course's length."""
        if scenery is None:
            if key is None:
                raise ValueError("params: give a key for the course's scenery, or scenery=")
            scenery = course_scenery(key, course, self.world)
        fields.setdefault("max_steps_in_episode", int(round(1.5 * course.length_m)))
        return EnvParams(scenery, jnp.float32(course.width_m), **fields)

    def observation_space(self, params: EnvParams | None = None):
        """Shapes and dtype of an observation (a ``Observation`` of ``jax.ShapeDtypeStruct``)."""
        shape = (*self.world.image_size, 3) if self.render else (0,)
        return Observation(jax.ShapeDtypeStruct(shape, jnp.uint8), jax.ShapeDtypeStruct(shape, jnp.uint8))

    def action_space(self, params: EnvParams | None = None):
        """``(low, high)`` of an action: probabilities in [0, 1], a latency >= 0 seconds."""
        return np.array([0.0, 0.0, 0.0, 0.0], np.float32), np.array([1.0, 1.0, 1.0, np.inf], np.float32)

    # the dynamics --------------------------------------------------------------------
    def observe(self, key, state: EnvState, action, params: EnvParams) -> Observation:
        """Both cameras' images of ``state`` (gymnax's observation hook)."""
        del action
        if not self.render:
            empty = jnp.zeros((0,), jnp.uint8)
            return Observation(empty, empty)
        views = render_views(params.scenery, state.robot.position, state.robot.yaw, state.drone.position,
                             state.drone.yaw, params.station.height_m, state.view.s, key, self.world,
                             flat=self.flat)
        return Observation(views[0], views[1])

    def _station(self, params: EnvParams) -> Station:
        return params.station._replace(same_command=self.same_command)

    def initial_state(self, params: EnvParams) -> EnvState:
        """The robot at the course's start heading along it, its drone on station, at rest
        (speed ``min_speed``, no turn)."""
        vertices = params.scenery.scene.centreline
        start = vertices[1] - vertices[0]
        robot = RobotState(vertices[0], jnp.arctan2(start[1], start[0]),
                           jnp.float32(params.controller.min_speed), jnp.float32(0.0))
        return EnvState(robot, station_of(robot, params.station), _view(params, robot), jnp.float32(0.0),
                        jnp.int32(0), jnp.int32(0), jnp.bool_(False))

    def reset_env(self, key, params: EnvParams):
        """:meth:`initial_state` and its observation."""
        state = self.initial_state(params)
        return self.observe(key, state, None, params), state

    def is_truncated(self, state: EnvState, params: EnvParams):
        return state.time >= params.max_steps_in_episode

    def is_terminated(self, state: EnvState, params: EnvParams):
        return state.view.s >= params.scenery.length_m - 1.0

    def step_env(self, key, state: EnvState, action, params: EnvParams):
        """One decision without the automatic reset (see the module docstring).

        Returns:
          ``(obs, state, reward, terminated, info)``; ``info``: ``intervened`` (bool),
          ``blind_m`` (metres under the previous command), ``metres`` (the cycle's,
          ``blind_m + 1``), ``lateral`` (at the cycle's end, 0 after an intervention),
          ``dt`` (seconds the cycle took, ``latency_s + 1 / speed``), ``latency_s``,
          ``active`` (the decision was taken before the end); each 0 (False) when inactive.
        """
        action = jnp.asarray(action, jnp.float32)
        if action.shape not in ((3,), (4,)):
            raise ValueError(f"action: expected 3 probabilities and an optional latency, got shape {action.shape}")
        latency = action[3] if action.shape == (4,) else jnp.float32(params.latency_s)
        speed, yaw_rate = command(action[:3], params.controller)
        robot = state.robot
        moved, blind = advance(robot, speed, yaw_rate, latency)
        dt = jnp.maximum(latency, 0.0) + 1.0 / jnp.maximum(speed, 1e-6)  # blind / robot.speed = latency
        drone = follow(state.drone, robot, moved, dt, latency, self._station(params))
        view = _view(params, moved)
        half_width = params.width_m / 2 + params.rules.margin_m
        departed = (jnp.abs(view.lateral) > half_width) | (
            jnp.abs(view.heading_error) > jnp.deg2rad(params.rules.max_heading_error_deg))
        vertices = params.scenery.scene.centreline
        i = jnp.clip(jnp.floor(view.s).astype(jnp.int32), 0, vertices.shape[0] - 2)
        tangent = vertices[i + 1] - vertices[i]
        put_back = RobotState(vertices[i] + (view.s - i) * tangent, jnp.arctan2(tangent[1], tangent[0]),
                              moved.speed, jnp.float32(0.0))
        pick = lambda a, b: jax.tree.map(lambda x, y: jnp.where(departed, x, y), a, b)
        moved = pick(put_back, moved)
        drone = pick(station_of(moved, params.station), drone)
        view = pick(_view(params, moved), view)
        time_ = state.time + 1
        terminated = view.s >= params.scenery.length_m - 1.0
        done = terminated | (time_ >= params.max_steps_in_episode)
        new = EnvState(moved, drone, view, state.time_s + dt, time_,
                       state.interventions + departed.astype(jnp.int32), done)
        active = ~state.done
        new = jax.tree.map(lambda x, y: jnp.where(active, x, y), new, state)
        reward = jnp.where(active, new.view.s - state.view.s, 0.0)
        info = {
            "intervened": departed & active,
            "blind_m": jnp.where(active, blind, 0.0),
            "metres": jnp.where(active, blind + 1.0, 0.0),
            "lateral": jnp.where(active & ~departed, view.lateral, 0.0),
            "dt": jnp.where(active, dt, 0.0),
            "latency_s": jnp.where(active, latency, 0.0),
            "active": active,
        }
        return self.observe(key, new, action, params), new, reward, terminated & active, info

    def step(self, key, state: EnvState, action, params: EnvParams | None = None):
        """``step_env``, then gymnax's automatic reset where the episode ended:
        ``(obs, state, reward, terminated, truncated, info)`` (jitted, as gymnax's)."""
        return self._step(key, state, action, self.default_params if params is None else params)

    @functools.partial(jax.jit, static_argnums=0)
    def _step(self, key, state: EnvState, action, params: EnvParams):
        key_step, key_reset = jax.random.split(key)
        obs_step, state_step, reward, terminated, info = self.step_env(key_step, state, action, params)
        truncated = self.is_truncated(state_step, params)
        done = terminated | truncated
        obs_reset, state_reset = self.reset_env(key_reset, params)
        pick = lambda a, b: jax.tree.map(lambda x, y: jnp.where(done, x, y), a, b)
        info = {**info, "terminated": terminated, "truncated": truncated, "final_observation": obs_step}
        return pick(obs_reset, obs_step), pick(state_reset, state_step), reward, terminated, truncated, info

    def reset(self, key, params: EnvParams | None = None):
        """``reset_env`` (jitted, as gymnax's): ``(obs, state)``."""
        return self._reset(key, self.default_params if params is None else params)

    @functools.partial(jax.jit, static_argnums=0)
    def _reset(self, key, params: EnvParams):
        return self.reset_env(key, params)


__all__ = ["EnvParams", "EnvState", "Observation", "Rules", "TrailEnv", "View"]
