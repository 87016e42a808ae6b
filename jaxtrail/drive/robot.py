"""The ground robot: unicycle kinematics, one decision per metre, and the papers' controller.

Frame: x, y on the ground, yaw counter-clockwise from +x (as :mod:`jaxtrail.world`).

* **Controller** (docs/METHOD.md, control and platform): yaw rate proportional to
  ``P(MR) - P(ML)``, positive steering right (clockwise), and speed proportional to ``P(GS)``
  with a floor: ``speed = max(min_speed, speed_gain P(GS))``,
  ``yaw_rate = -yaw_gain (P(MR) - P(ML))``.
* **A decision's cycle**: a decision's image is taken at the end of the previous cycle; its
  command takes effect after its latency ``L``, the robot moving on under the previous command
  (speed ``v_prev``, travelling blind) for the whole latency, ``v_prev L`` metres, with no cap;
  then it drives one metre under the new command, and the next image is taken at the end of
  that metre. A cycle is ``v_prev L + 1`` metres and ``L + 1 / v_new`` seconds: one decision per
  metre driven under its own command, as in the papers' one-decision-per-metre runs, and a
  latency that only delays the command (at ``L = 0`` a cycle is the metre).
* **Kinematics**: constant speed and yaw rate over a stretch of ``d`` metres turn the heading
  by ``yaw_rate d / speed`` along a circular arc, integrated exactly (the chord
  ``d sinc(turn / 2)`` along the stretch's mean heading), however long the stretch.
* **The aerial robot** (:class:`Station`, :func:`follow`): a following drone keeps station
  ``back_m`` behind its partner along the partner's heading and ``height_m`` above the
  ground beneath it, facing the partner's heading. Its position and yaw controllers are
  first order with time constant ``time_constant_s``: over a decision of ``dt`` seconds the
  drone closes ``1 - exp(-dt / time_constant_s)`` of its gap to the station (0 s: it sits
  on the station). Without feed-forward such a drone trails its moving station by about
  ``speed x time_constant_s`` (0.5 s: 0.2 to 0.5 m at 0.4 to 1 m/s, so with ``back_m``
  0.25 m it flies 0.45 to 0.75 m behind, inside the data's 0 to 1 m). With
  ``same_command=True`` it instead executes the ground robot's
  command as its own unicycle (the papers' literal "both take the same command"), so its
  errors and the ground robot's drift apart.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxtrail.labels import GS, ML, MR

class Controller(NamedTuple):
    """The reactive controller's gains (rad/s per unit probability; m/s)."""

    yaw_gain: float = 0.2
    speed_gain: float = 1.0
    min_speed: float = 0.4


class RobotState(NamedTuple):
    """Attributes: ``position`` [2], ``yaw`` [], the command in effect ``speed`` [] and
    ``yaw_rate`` []."""

    position: jax.Array
    yaw: jax.Array
    speed: jax.Array
    yaw_rate: jax.Array


class Station(NamedTuple):
    """Where the aerial robot flies: ``back_m`` behind its partner, ``height_m`` above the
    ground, reaching its station with first-order ``time_constant_s``; ``same_command``:
    it flies the ground robot's command instead (see the module docstring)."""

    back_m: float = 0.25
    height_m: float = 4.0
    time_constant_s: float = 0.5
    same_command: bool = False


class DroneState(NamedTuple):
    """Attributes: ``position`` [2] on the ground plane, ``yaw`` [] (the drone's height is
    ``Station.height_m`` above the ground beneath it)."""

    position: jax.Array
    yaw: jax.Array


def station_of(state: RobotState, station: Station) -> DroneState:
    """The drone's station behind ``state``."""
    back = station.back_m * jnp.stack([jnp.cos(state.yaw), jnp.sin(state.yaw)])
    return DroneState(state.position - back, state.yaw)


def follow(drone: DroneState, before: RobotState, moved: RobotState, dt, latency_s, station: Station) -> DroneState:
    """The drone after a decision of ``dt`` seconds that took its partner from ``before`` to
    ``moved`` (``latency_s``: the decision's latency).

    Station keeping moves it ``1 - exp(-dt / time_constant_s)`` of the way to its station
    behind ``moved`` (position, and yaw along the shorter arc). With
    ``station.same_command`` it flies the partner's cycle as its own unicycle: the latency
    under the old command, then a metre under the new one (:func:`advance` from its own pose).
    """
    if station.same_command:
        own = RobotState(drone.position, drone.yaw, before.speed, before.yaw_rate)
        flown, _ = advance(own, moved.speed, moved.yaw_rate, latency_s)
        return DroneState(flown.position, flown.yaw)
    target = station_of(moved, station)
    gain = 1.0 - jnp.exp(-jnp.asarray(dt, jnp.float32) / jnp.maximum(station.time_constant_s, 1e-6))
    turn = jnp.mod(target.yaw - drone.yaw + jnp.pi, 2 * jnp.pi) - jnp.pi
    return DroneState(drone.position + gain * (target.position - drone.position), drone.yaw + gain * turn)


def command(probs, controller: Controller = Controller()):
    """``(speed, yaw_rate)`` of the reactive controller for class probabilities ``[3]``."""
    probs = jnp.asarray(probs, jnp.float32)
    speed = jnp.maximum(controller.min_speed, controller.speed_gain * probs[GS])
    yaw_rate = -controller.yaw_gain * (probs[MR] - probs[ML])
    return speed, yaw_rate


def _drive(position, yaw, speed, yaw_rate, distance):
    """Moves ``distance`` metres at constant speed and yaw rate: the exact circular arc."""
    turn = yaw_rate * distance / jnp.maximum(speed, 1e-6)
    mid = yaw + 0.5 * turn
    chord = distance * jnp.sinc(0.5 * turn / jnp.pi)  # jnp.sinc(x) = sin(pi x) / (pi x)
    return position + chord * jnp.stack([jnp.cos(mid), jnp.sin(mid)]), yaw + turn


def advance(state: RobotState, speed, yaw_rate, latency_s) -> tuple[RobotState, jax.Array]:
    """One decision's cycle (module docstring): ``latency_s`` seconds under the previous
    command (``state.speed x latency_s`` metres, no cap), then one metre under the new one.

    Returns:
      ``(state, blind_m)``: the state with the new command in effect, and the metres
      travelled under the previous command (the cycle drove ``blind_m + 1`` metres in
      ``latency_s + 1 / speed`` seconds).
    """
    blind = jnp.maximum(state.speed * jnp.asarray(latency_s, jnp.float32), 0.0)
    position, yaw = _drive(state.position, state.yaw, state.speed, state.yaw_rate, blind)
    position, yaw = _drive(position, yaw, speed, yaw_rate, 1.0)
    return RobotState(position, yaw, jnp.asarray(speed, jnp.float32), jnp.asarray(yaw_rate, jnp.float32)), blind


def relative_to_course(vertices, position, yaw, lookahead_m: float = 5.0):
    """Where the robot stands against the centreline.

    Returns:
      ``(s, lateral, heading_error, alpha_deg)``: arclength of the nearest point [m],
      signed lateral offset (positive: left of the centreline) [m], heading error (yaw minus
      the centreline's heading, wrapped) [rad], and the angle from the robot's heading to the
      centreline point ``lookahead_m`` ahead, in the labels' convention (positive: the trail
      leads to the right, docs/METHOD.md, labels) [deg].
    """
    a, b = vertices[:-1], vertices[1:]
    ab = b - a
    t = jnp.clip(jnp.sum((position[None] - a) * ab, axis=1) / jnp.maximum(jnp.sum(ab * ab, axis=1), 1e-12), 0.0, 1.0)
    nearest = a + t[:, None] * ab
    d2 = jnp.sum((position[None] - nearest) ** 2, axis=1)
    i = jnp.argmin(d2)
    s = i + t[i]
    tangent = ab[i] / jnp.maximum(jnp.linalg.norm(ab[i]), 1e-12)
    offset = position - nearest[i]
    lateral = tangent[0] * offset[1] - tangent[1] * offset[0]
    wrap = lambda x: jnp.mod(x + jnp.pi, 2 * jnp.pi) - jnp.pi
    heading_error = wrap(yaw - jnp.arctan2(tangent[1], tangent[0]))
    ahead = jnp.clip(s + lookahead_m, 0.0, vertices.shape[0] - 1.0)
    j = jnp.clip(jnp.floor(ahead).astype(jnp.int32), 0, vertices.shape[0] - 2)
    target = vertices[j] + (ahead - j) * (vertices[j + 1] - vertices[j])
    bearing = jnp.arctan2(target[1] - position[1], target[0] - position[0])
    alpha = jnp.rad2deg(wrap(yaw - bearing))
    return s, lateral, heading_error, alpha


__all__ = ["Controller", "DroneState", "RobotState", "Station", "advance", "command", "follow",
           "relative_to_course", "station_of"]
