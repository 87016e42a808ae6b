"""The trail as a ``gymnax`` environment to learn a policy on (DL-Cooper's future work).

:class:`GymnaxTrailEnv` subclasses ``gymnax.environments.environment.Environment`` (gymnax
1.1, the ``rl`` extra: ``pip install "jaxtrail[rl]"``), with ``gymnax.environments.spaces``,
so gymnax's wrappers (``LogWrapper``, ``FlattenObservationWrapper``, ``GymnaxToGymWrapper``)
and PureJaxRL-style training loops take it as any gymnax environment. Its dynamics are
:meth:`jaxtrail.drive.env.TrailEnv.step_env`'s (a decision's cycle, the departure rule,
the disturbances) and its parameters are :class:`jaxtrail.drive.env.EnvParams`, so that
:meth:`stacked_params` of several courses (padded to one shape) vmap over courses.

* **Observations** (``observation``):

  - ``"geometry"`` (no rendering): ``Float[Array, "6"]`` where the robot stands, in units a
    network takes as they are: its lateral offset over the departure bound
    (``width_m / 2 + rules.margin_m``: beyond +-1 is a departure), the sine and cosine of its
    heading error, the angle to the trail ``rules.lookahead_m`` ahead (radians, positive:
    the trail leads right), and the command in effect (speed in m/s, yaw rate in rad/s).
  - ``"ground"``: the ground robot's camera image, ``UInt8[Array, "H W 3"]``.
  - ``"images"``: both cameras, a ``{"ground", "aerial"}`` dict of such images
    (a gymnax ``Dict`` space).

  ``flatten=True`` makes every observation one flat vector (the images' bytes, ground then
  aerial), a gymnax ``Box`` (what ``FlattenObservationWrapper`` does, for the dict too).
* **Actions** (``action``):

  - ``"discrete"``: ``Discrete(3)``, the class ML (0), GS (1) or MR (2) the papers'
    controller turns into a command (its one-hot probabilities): the decision a classifier
    makes. An integer outside 0..2 is clipped into it.
  - ``"continuous"``: ``Box(0, 1, (3,))``, the probabilities ``P(ML), P(GS), P(MR)`` the
    controller steers by (as a classifier's softmax): clipped to [0, 1]; one that is not
    finite makes a clear go-straight.

  Either way ``info["invalid_action"]`` flags an action that was clipped or replaced, and
  each decision's latency is ``params.latency_s`` (0 by default).
* **Reward**: the metres of centreline gained, minus ``intervention_penalty`` for each
  intervention (a departure: the robot is put back on the trail, :mod:`jaxtrail.drive.env`).
  ``info["intervened"]`` and ``info["metres"]`` count what the papers measure
  (interventions per 100 m).

``step`` resets automatically at an episode's end (gymnax's convention, the last observation
in ``info["final_observation"]``); ``step_env`` and ``reset_env`` are the pure parts.
"""

from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp
from gymnax.environments import environment, spaces

from jaxtrail.drive.courses import Course
from jaxtrail.drive.env import EnvParams, EnvState, TrailEnv, departure_bound
from jaxtrail.world.config import WorldConfig

OBSERVATIONS = ("geometry", "ground", "images")
ACTIONS = ("discrete", "continuous")
#: What a geometric observation holds, in order (module docstring).
GEOMETRY = ("lateral_over_bound", "sin_heading_error", "cos_heading_error", "lookahead_angle_rad", "speed_mps",
            "yaw_rate_radps")


def geometry(state: EnvState, bound) -> jax.Array:
    """The ``"geometry"`` observation of ``state`` (module docstring): ``Float[Array, "6"]``;
    ``bound``: :func:`departure_bound` of the episode's params."""
    view, robot = state.view, state.robot
    return jnp.stack([view.lateral / bound, jnp.sin(view.heading_error), jnp.cos(view.heading_error),
                      jnp.deg2rad(view.alpha_deg), robot.speed, robot.yaw_rate]).astype(jnp.float32)


class GymnaxTrailEnv(environment.Environment):
    """A course to learn on (see the module docstring).

    Args:
      world: the world whose cameras render the image observations (static).
      observation: ``"geometry"``, ``"ground"`` or ``"images"``.
      action: ``"discrete"`` or ``"continuous"``.
      flatten: every observation one flat vector.
      intervention_penalty: reward taken off per intervention (metres of progress).
      flat_terrain: the terrain is flat (the flat renderer; :class:`jaxtrail.drive.env.TrailEnv`'s ``flat``).
      same_command: the drone flies the ground robot's commands instead of keeping station.

    Raises:
      ValueError: an unknown ``observation`` or ``action``, or a negative or non-finite
        ``intervention_penalty``, naming it.
    """

    def __init__(self, world: WorldConfig, *, observation: str = "geometry", action: str = "discrete",
                 flatten: bool = False, intervention_penalty: float = 10.0, flat_terrain: bool = False,
                 same_command: bool = False):
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation: expected one of {OBSERVATIONS}, got {observation!r}")
        if action not in ACTIONS:
            raise ValueError(f"action: expected one of {ACTIONS}, got {action!r}")
        penalty = float(intervention_penalty)
        if not (penalty >= 0 and penalty != float("inf")):
            raise ValueError(f"intervention_penalty: expected a finite number >= 0, got {intervention_penalty!r}")
        self.trail = TrailEnv(world, render=observation != "geometry", flat=flat_terrain, same_command=same_command)
        self.observation = observation
        self.action = action
        self.flatten = bool(flatten)
        self.intervention_penalty = penalty

    def _key(self):
        return (self.trail, self.observation, self.action, self.flatten, self.intervention_penalty)

    def __eq__(self, other):  # equal settings, one compiled program (the env is a static argument)
        return isinstance(other, GymnaxTrailEnv) and self._key() == other._key()

    def __hash__(self):
        return hash(self._key())

    def __repr__(self):
        return (f"GymnaxTrailEnv(observation={self.observation!r}, action={self.action!r}, flatten={self.flatten}, "
                f"intervention_penalty={self.intervention_penalty})")

    # gymnax's names ------------------------------------------------------------------
    @property
    def name(self) -> str:
        return "jaxtrail-GymnaxTrailEnv"

    @property
    def num_actions(self) -> int:
        return 3

    @property
    def default_params(self) -> EnvParams:
        """``straight100`` with the scenery of key 0 (:attr:`jaxtrail.drive.env.TrailEnv.default_params`,
        built once)."""
        return self.trail.default_params

    def params(self, course: Course, key=None, **fields) -> EnvParams:
        """:meth:`jaxtrail.drive.env.TrailEnv.params`."""
        return self.trail.params(course, key, **fields)

    def stacked_params(self, courses: Sequence[Course], key, **fields) -> EnvParams:
        """:meth:`jaxtrail.drive.env.TrailEnv.stacked_params`: courses padded and stacked to vmap over."""
        return self.trail.stacked_params(courses, key, **fields)

    def action_space(self, params: EnvParams | None = None):
        if self.action == "discrete":
            return spaces.Discrete(3)
        return spaces.Box(0.0, 1.0, (3,), jnp.float32)

    def observation_space(self, params: EnvParams | None = None):
        if self.observation == "geometry":
            return spaces.Box(-jnp.inf, jnp.inf, (len(GEOMETRY),), jnp.float32)
        h, w = self.trail.world.image_size
        image = (h, w, 3)
        cameras = 1 if self.observation == "ground" else 2
        if self.flatten:
            return spaces.Box(0, 255, (cameras * h * w * 3,), jnp.uint8)
        if self.observation == "ground":
            return spaces.Box(0, 255, image, jnp.uint8)
        return spaces.Dict({"ground": spaces.Box(0, 255, image, jnp.uint8),
                            "aerial": spaces.Box(0, 255, image, jnp.uint8)})

    # the dynamics --------------------------------------------------------------------
    def _probabilities(self, action):
        """The controller's probabilities ``[3]`` of ``action`` and whether it was clipped
        into range (a continuous one is checked by the trail's step)."""
        if self.action == "discrete":
            action = jnp.asarray(action)
            if action.shape != ():
                raise ValueError(f"action: a discrete action is one integer class, got shape {action.shape}")
            label = action.astype(jnp.int32) if jnp.issubdtype(action.dtype, jnp.integer) else \
                jnp.nan_to_num(action, nan=1.0).round().astype(jnp.int32)
            clipped = jnp.clip(label, 0, 2)
            return jax.nn.one_hot(clipped, 3), (clipped != label) | ~jnp.isfinite(action)
        action = jnp.asarray(action, jnp.float32)
        if action.shape != (3,):
            raise ValueError(f"action: a continuous action is 3 probabilities, got shape {action.shape}")
        return action, jnp.bool_(False)

    def _observe(self, obs, state: EnvState, params: EnvParams):
        if self.observation == "geometry":
            return geometry(state, departure_bound(params))
        cameras = [obs.ground] if self.observation == "ground" else [obs.ground, obs.aerial]
        if self.flatten:  # ground then aerial (a dict's leaves would come in key order: aerial first)
            return jnp.concatenate([image.reshape(-1) for image in cameras])
        return cameras[0] if self.observation == "ground" else {"ground": obs.ground, "aerial": obs.aerial}

    def observe(self, key, state: EnvState, action, params: EnvParams):
        """The observation of ``state`` (module docstring; images rendered with ``key``)."""
        return self._observe(self.trail.observe(key, state, action, params), state, params)

    def reset_env(self, key, params: EnvParams):
        obs, state = self.trail.reset_env(key, params)
        return self._observe(obs, state, params), state

    def step_env(self, key, state: EnvState, action, params: EnvParams):
        """One decision (:meth:`jaxtrail.drive.env.TrailEnv.step_env`): ``(obs, state, reward,
        terminated, info)``, the reward less the intervention penalty."""
        probs, clipped = self._probabilities(action)
        obs, state, progress, terminated, info = self.trail.step_env(key, state, probs, params)
        reward = progress - self.intervention_penalty * info["intervened"].astype(jnp.float32)
        info = {**info, "invalid_action": info["invalid_action"] | (clipped & info["active"]), "progress_m": progress}
        return self._observe(obs, state, params), state, reward, terminated, info

    def is_terminated(self, state: EnvState, params: EnvParams):
        return self.trail.is_terminated(state, params)

    def is_truncated(self, state: EnvState, params: EnvParams):
        return self.trail.is_truncated(state, params)


__all__ = ["ACTIONS", "GEOMETRY", "GymnaxTrailEnv", "OBSERVATIONS", "departure_bound", "geometry"]
