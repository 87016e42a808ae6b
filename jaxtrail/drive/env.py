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
  ``params.latency_s``. **Invalid actions** (checked in the step, where nothing can be
  raised): probabilities are clipped to [0, 1] and a negative latency to 0; an action with a
  non-finite probability (NaN, inf) is replaced by a clear go-straight ``(0, 1, 0)`` and a
  non-finite latency by ``params.latency_s``; ``info["invalid_action"]`` says the action was
  out of range or not finite (the step's numbers stay finite either way).
* **Step**: one decision's cycle (:func:`jaxtrail.drive.robot.advance`): the whole latency
  under the previous command (``speed x latency`` metres, blind), then one metre or
  ``controller.max_cycle_s`` seconds under the new one, whichever comes first
  (:func:`jaxtrail.drive.robot.own_seconds`; a turn on the spot drives no metre), ``blind + own``
  metres in ``latency + own`` seconds; the next observation is taken at the end of the cycle. The aerial robot keeps station over the cycle's seconds
  (:func:`jaxtrail.drive.robot.follow`).
* **Departures** (:class:`Rules`), judged at the end of each cycle: a lateral offset beyond half
  the trail's width plus ``margin_m``, or a heading error beyond ``max_heading_error_deg`` held
  for ``heading_hold_s`` seconds (counted from the first cycle end where it is beyond the angle,
  over consecutive cycle ends where it still is; 0: the first such end). A departure is an
  intervention: the robot is put back on the centreline at its nearest point, heading along it,
  and its drone on its station.
* **Disturbances** (``params.disturbances``, :mod:`jaxtrail.drive.disturbances`; none by
  default, rate 0): seeded events at fixed arclengths of the course, drawn from the reset's
  key, that turn the ground robot ``low_deg`` to ``high_deg`` degrees (60 to 90 by default)
  away from the trail at the end of a cycle; each is then recovered (heading and lateral
  offset back within ``Rules.recovery_heading_deg`` and ``recovery_lateral_m``), failed (an
  intervention first) or unresolved at the episode's end.
* **End**: the episode terminates at the course's end (arclength within 1 m of it) and is
  truncated after ``max_steps_in_episode`` decisions.
* **Reward**: progress along the centreline in metres (arclength gained).

After an episode ends (``state.done``: terminated or truncated), ``step_env`` leaves the
state as it is (reward 0), so a loop of ``step_env`` holds a finished episode still.
"""

from __future__ import annotations

import functools
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxtrail.drive import disturbances as _disturbances
from jaxtrail.drive.courses import Course, course as named_course
from jaxtrail.drive.disturbances import Disturbances
from jaxtrail.drive.robot import (Controller, DroneState, RobotState, Station, advance, command, follow,
                                  own_seconds, relative_to_course, station_of)
from jaxtrail.drive.scenery import Scenery, course_scenery, render_views, sceneries
from jaxtrail.specs import RULES_DEFAULTS
from jaxtrail.world.config import WorldConfig, validate


class Rules(NamedTuple):
    """The departure rule (module docstring), the oracle's look-ahead, and when a disturbed
    robot is back on the trail (metres, degrees, seconds)."""

    margin_m: float = RULES_DEFAULTS["margin_m"]
    max_heading_error_deg: float = RULES_DEFAULTS["max_heading_error_deg"]
    lookahead_m: float = RULES_DEFAULTS["lookahead_m"]
    heading_hold_s: float = RULES_DEFAULTS["heading_hold_s"]
    recovery_heading_deg: float = RULES_DEFAULTS["recovery_heading_deg"]
    recovery_lateral_m: float = RULES_DEFAULTS["recovery_lateral_m"]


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
    disturbances: Disturbances = Disturbances()


class View(NamedTuple):
    """The robot against the course: ``s`` [m], ``lateral`` [m, left +], ``heading_error``
    [rad], ``alpha_deg`` (the trail ``lookahead_m`` ahead, the labels' convention)."""

    s: jax.Array
    lateral: jax.Array
    heading_error: jax.Array
    alpha_deg: jax.Array


class EnvState(NamedTuple):
    """The robot, its drone, where the robot stands (``view``), the seconds driven, the
    decisions taken (``time``, gymnax's step count), the interventions so far, ``done``
    (terminated or truncated), and the departure rule's and the disturbances' state:

    * ``heading_over_s``: seconds the heading error has been beyond the rule's angle;
    * ``events_seed`` (uint32), ``next_event_s``, ``next_event_deg``: the disturbances' seed,
      the next event's arclength (``inf``: none) and the heading error it sets;
    * ``disturbances``, ``recoveries``: events fired and recovered so far;
    * ``pending``: a fired disturbance is neither recovered nor failed yet, ``pending_m`` the
      metres driven since it fired.
    """

    robot: RobotState
    drone: DroneState
    view: View
    time_s: jax.Array
    time: jax.Array
    interventions: jax.Array
    done: jax.Array
    heading_over_s: jax.Array
    events_seed: jax.Array
    next_event_s: jax.Array
    next_event_deg: jax.Array
    disturbances: jax.Array
    recoveries: jax.Array
    pending: jax.Array
    pending_m: jax.Array


class Box(NamedTuple):
    """Elementwise bounds of an array, with gymnax's ``spaces.Box`` interface (without
    importing gymnax): ``low``, ``high`` and their ``shape`` and ``dtype``."""

    low: np.ndarray
    high: np.ndarray

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(np.shape(self.low))

    @property
    def dtype(self):
        return np.asarray(self.low).dtype

    def sample(self, key) -> jax.Array:
        """A uniform draw between the bounds (an infinite upper bound draws from ``low`` to ``low + 1``)."""
        high = jnp.where(jnp.isfinite(self.high), self.high, jnp.asarray(self.low) + 1.0)
        return jax.random.uniform(key, self.shape, minval=self.low, maxval=high).astype(self.dtype)

    def contains(self, x) -> jax.Array:
        x = jnp.asarray(x)
        return jnp.all(x >= self.low) & jnp.all(x <= self.high)


class Observation(NamedTuple):
    """The two cameras' images, ``UInt8[Array, "H W 3"]`` each."""

    ground: jax.Array
    aerial: jax.Array


def departure_bound(params: EnvParams) -> jax.Array:
    """The lateral offset beyond which the robot departs: ``width_m / 2 + rules.margin_m``."""
    return jnp.asarray(params.width_m / 2 + params.rules.margin_m, jnp.float32)


def _checked_action(action, default_latency):
    """``(action [4], invalid)``: the probabilities clipped to [0, 1] (a clear go-straight
    where one is not finite), the latency clipped to >= 0 (``default_latency`` where it is
    not finite or not given); ``invalid``: anything was out of range or not finite."""
    probs = action[:3]
    latency = action[3] if action.shape[0] == 4 else jnp.float32(default_latency)
    finite = jnp.all(jnp.isfinite(probs))
    clipped = jnp.clip(probs, 0.0, 1.0)
    probs = jnp.where(finite, clipped, jnp.asarray([0.0, 1.0, 0.0], jnp.float32))
    invalid = ~finite | jnp.any(clipped != action[:3])
    if action.shape[0] == 4:
        invalid = invalid | ~jnp.isfinite(latency) | (latency < 0)
    latency = jnp.where(jnp.isfinite(latency), jnp.maximum(latency, 0.0), jnp.float32(default_latency))
    return jnp.concatenate([probs, latency[None].astype(jnp.float32)]), invalid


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

    @functools.cached_property
    def default_params(self) -> EnvParams:
        """``straight100`` with the scenery of key 0 (built once per environment)."""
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
        if "disturbances" in fields:
            _disturbances.check(fields["disturbances"])
        return EnvParams(scenery, jnp.float32(course.width_m), **fields)

    def stacked_params(self, courses: Sequence[Course], key, **fields) -> EnvParams:
        """Parameters of several courses stacked along a leading axis, to ``vmap`` over
        (``in_axes=0`` for the params): each course's scenery from its own key
        (:func:`jaxtrail.drive.courses.course_key` of ``key``), padded to common shapes
        (:func:`jaxtrail.drive.scenery.sceneries`: the trail continued straight, absent trees,
        zero-height hills, which no camera and no geometry sees), each with its own width and
        step cap (1.5 x its length unless ``max_steps_in_episode`` is given); other fields of
        :class:`EnvParams` by name, shared."""
        courses = list(courses)
        built = sceneries(key, courses, self.world)
        one = [self.params(c, scenery=sc, **fields) for c, sc in zip(courses, built)]
        return jax.tree.map(lambda *leaves: jnp.stack([jnp.asarray(x) for x in leaves]), *one)

    def observation_space(self, params: EnvParams | None = None):
        """Shapes and dtype of an observation (a ``Observation`` of ``jax.ShapeDtypeStruct``)."""
        shape = (*self.world.image_size, 3) if self.render else (0,)
        return Observation(jax.ShapeDtypeStruct(shape, jnp.uint8), jax.ShapeDtypeStruct(shape, jnp.uint8))

    def action_space(self, params: EnvParams | None = None) -> "Box":
        """An action's bounds as a :class:`Box` (gymnax's ``Box`` interface: ``low``, ``high``,
        ``shape``, ``dtype``, ``sample``, ``contains``): probabilities in [0, 1], a latency
        >= 0 seconds. :class:`jaxtrail.drive.rl.GymnaxTrailEnv` has gymnax's own spaces."""
        return Box(np.array([0.0, 0.0, 0.0, 0.0], np.float32), np.array([1.0, 1.0, 1.0, np.inf], np.float32))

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

    def initial_state(self, params: EnvParams, key=None) -> EnvState:
        """The robot at the course's start heading along it, its drone on station, at rest
        (speed ``min_speed``, no turn); its disturbances drawn from ``key`` (the reset's key,
        :func:`jaxtrail.drive.disturbances.seed_of`; ``None``: seed 0)."""
        vertices = params.scenery.scene.centreline
        start = vertices[1] - vertices[0]
        robot = RobotState(vertices[0], jnp.arctan2(start[1], start[0]),
                           jnp.float32(params.controller.min_speed), jnp.float32(0.0))
        seed = jnp.uint32(0) if key is None else _disturbances.seed_of(key)
        gap, deg = _disturbances.event(seed, 0, params.disturbances)
        return EnvState(robot, station_of(robot, params.station), _view(params, robot), jnp.float32(0.0),
                        jnp.int32(0), jnp.int32(0), jnp.bool_(False), jnp.float32(0.0), seed, gap, deg,
                        jnp.int32(0), jnp.int32(0), jnp.bool_(False), jnp.float32(0.0))

    def reset_env(self, key, params: EnvParams):
        """:meth:`initial_state` (its disturbances from ``key``) and its observation."""
        state = self.initial_state(params, key)
        return self.observe(key, state, None, params), state

    def is_truncated(self, state: EnvState, params: EnvParams):
        return state.time >= params.max_steps_in_episode

    def is_terminated(self, state: EnvState, params: EnvParams):
        return state.view.s >= params.scenery.length_m - 1.0

    def step_env(self, key, state: EnvState, action, params: EnvParams):
        """One decision without the automatic reset (see the module docstring).

        In order: the cycle (robot, then drone); the departure rule and, on a departure, the
        put-back; a pending disturbance recovered or failed; then a due disturbance fired
        (none on a cycle that ended in an intervention or while one is pending).

        Returns:
          ``(obs, state, reward, terminated, info)``; ``info``: ``intervened`` (bool),
          ``blind_m`` (metres under the previous command), ``metres`` (the cycle's,
          ``blind_m`` plus those under its own command: 1, or less where the clock ended it),
          ``lateral`` (at the cycle's end, 0 after an intervention), ``dt`` (seconds the cycle
          took, ``latency_s + min(1 / speed, max_cycle_s)``), ``latency_s``,
          ``active`` (the decision was taken before the end), ``disturbed`` (a disturbance
          fired at the cycle's end), ``disturbance_deg`` (the heading error it set, 0 if
          none), ``recovered`` (a pending disturbance was recovered at the cycle's end),
          ``recovery_m`` (the metres that took, 0 if none), ``failed`` (a pending
          disturbance ended in this cycle's intervention), ``invalid_action`` (the action was
          out of range or not finite: module docstring); each 0 (False) when inactive.
        """
        action = jnp.asarray(action, jnp.float32)
        if action.shape not in ((3,), (4,)):
            raise ValueError(f"action: expected 3 probabilities and an optional latency, got shape {action.shape}")
        action, invalid = _checked_action(action, params.latency_s)
        latency = action[3]
        rules = params.rules
        speed, yaw_rate = command(action[:3], params.controller)
        robot = state.robot
        own_s = own_seconds(speed, params.controller.max_cycle_s)
        moved, blind, own_m, own_s = advance(robot, speed, yaw_rate, latency, own_s)
        dt = jnp.maximum(latency, 0.0) + own_s  # blind / robot.speed = latency
        drone = follow(state.drone, robot, moved, dt, latency, self._station(params))
        view = _view(params, moved)
        # The departure rule: the lateral offset at once, the heading error held.
        half_width = departure_bound(params)
        angle = jnp.deg2rad(rules.max_heading_error_deg)
        over = jnp.abs(view.heading_error) > angle
        held = jnp.where(over & (jnp.abs(state.view.heading_error) > angle), state.heading_over_s + dt, 0.0)
        departed = (jnp.abs(view.lateral) > half_width) | (over & (held >= rules.heading_hold_s))
        vertices = params.scenery.scene.centreline
        i = jnp.clip(jnp.floor(view.s).astype(jnp.int32), 0, vertices.shape[0] - 2)
        tangent = vertices[i + 1] - vertices[i]
        put_back = RobotState(vertices[i] + (view.s - i) * tangent, jnp.arctan2(tangent[1], tangent[0]),
                              moved.speed, jnp.float32(0.0))
        pick = lambda c, a, b: jax.tree.map(lambda x, y: jnp.where(c, x, y), a, b)
        moved = pick(departed, put_back, moved)
        drone = pick(departed, station_of(moved, params.station), drone)
        view = pick(departed, _view(params, moved), view)
        held = jnp.where(departed, 0.0, held)
        # A pending disturbance: recovered (back within the bounds) or failed (an intervention).
        metres = blind + own_m
        pending_m = state.pending_m + metres
        failed = state.pending & departed
        back = ((jnp.abs(view.heading_error) <= jnp.deg2rad(rules.recovery_heading_deg))
                & (jnp.abs(view.lateral) <= rules.recovery_lateral_m))
        recovered = state.pending & ~departed & back
        pending = state.pending & ~failed & ~recovered
        # A due disturbance: the heading error set to the event's, position and command kept.
        fire = ~pending & ~departed & (view.s >= state.next_event_s)
        turned = moved._replace(yaw=moved.yaw - view.heading_error + jnp.deg2rad(state.next_event_deg))
        moved = pick(fire, turned, moved)
        view = pick(fire, _view(params, moved), view)
        gap, deg = _disturbances.event(state.events_seed, state.disturbances + 1, params.disturbances)
        time_ = state.time + 1
        terminated = view.s >= params.scenery.length_m - 1.0
        done = terminated | (time_ >= params.max_steps_in_episode)
        new = EnvState(moved, drone, view, state.time_s + dt, time_, state.interventions + departed.astype(jnp.int32),
                       done, jnp.where(fire, 0.0, held), state.events_seed,
                       jnp.where(fire, state.next_event_s + gap, state.next_event_s),
                       jnp.where(fire, deg, state.next_event_deg), state.disturbances + fire.astype(jnp.int32),
                       state.recoveries + recovered.astype(jnp.int32), pending | fire,
                       jnp.where(fire, 0.0, jnp.where(pending, pending_m, 0.0)))
        active = ~state.done
        new = jax.tree.map(lambda x, y: jnp.where(active, x, y), new, state)
        reward = jnp.where(active, new.view.s - state.view.s, 0.0)
        info = {
            "intervened": departed & active,
            "blind_m": jnp.where(active, blind, 0.0),
            "metres": jnp.where(active, metres, 0.0),
            "lateral": jnp.where(active & ~departed, view.lateral, 0.0),
            "dt": jnp.where(active, dt, 0.0),
            "latency_s": jnp.where(active, latency, 0.0),
            "active": active,
            "disturbed": fire & active,
            "disturbance_deg": jnp.where(fire & active, state.next_event_deg, 0.0),
            "recovered": recovered & active,
            "recovery_m": jnp.where(recovered & active, pending_m, 0.0),
            "failed": failed & active,
            "invalid_action": invalid & active,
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


__all__ = ["Box", "EnvParams", "EnvState", "Observation", "Rules", "TrailEnv", "View", "departure_bound"]
