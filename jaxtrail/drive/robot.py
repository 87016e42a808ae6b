"""The ground robot: unicycle kinematics, one decision per metre (or per clock), and the papers' controller.

Frame: x, y on the ground, yaw counter-clockwise from +x (as :mod:`jaxtrail.world`).

* **Controller** (docs/METHOD.md, control and platform): yaw rate proportional to
  ``P(MR) - P(ML)``, positive steering right (clockwise), and speed proportional to ``P(GS)``
  with a floor that falls as the command becomes a clear turn:
  ``speed = max(min_speed (1 - turn_slowdown |P(MR) - P(ML)|), speed_gain P(GS))``,
  ``yaw_rate = -yaw_gain (P(MR) - P(ML))``. An uncertain command (``P(ML) = P(MR)``, little
  ``P(GS)``) still creeps on at ``min_speed``; a clear turn (``|P(MR) - P(ML)|`` near 1, so
  ``P(GS)`` near 0) is made slowly, nearly on the spot, as a differential-drive robot (the
  papers' TurtleBot) turns, closer to the papers' literal speed ``~ P(GS)`` there. At the
  default ``turn_slowdown = 0.75`` a clear turn runs at a quarter of the floor (0.1 m/s) on a
  ``min_speed (1 - turn_slowdown) / yaw_gain`` = 0.5 m radius, so undoing a 90 degree turn from
  the trail's centre takes half a metre sideways, inside the 1 m a recovery allows and the
  1.5 m margin. ``turn_slowdown = 0`` is a fixed floor (a 2 m radius, which from the centre
  cannot undo a turn of more than about 75 degrees inside a 1.5 m margin); ``1`` turns on the
  spot, where a latency longer than about a second keeps turning past the straight-ahead
  window under the stale command and can swing in place for ever without a metre of progress
  (the oracle did at 1.92 s on zigzag300's first turn).
* **A decision's cycle**: a decision's image is taken at the end of the previous cycle; its
  command takes effect after its latency ``L``, the robot moving on under the previous command
  (speed ``v_prev``, travelling blind) for the whole latency, ``v_prev L`` metres, with no cap;
  then it drives under the new command for one metre or ``max_cycle_s`` seconds, whichever comes
  first (``t = min(1 / v, max_cycle_s)``, ``v t`` metres: a robot turning on the spot travels no
  metre, so a clock ends its decision), and the next image is taken at that end. A cycle is
  ``v_prev L + v t`` metres and ``L + t`` seconds: one decision per metre at any speed of at
  least ``1 / max_cycle_s`` (0.4 m/s at the default 2.5 s, the old floor, so no cycle at or above
  it changed), as in the papers' one-decision-per-metre runs, and a latency that only delays the
  command (at ``L = 0`` a cycle is the metre or the clock's seconds).
* **Kinematics**: constant speed and yaw rate over a stretch of ``t`` seconds turn the heading
  by ``yaw_rate t`` along a circular arc of ``d = speed t`` metres, integrated exactly (the chord
  ``d sinc(turn / 2)`` along the stretch's mean heading; speed 0 turns on the spot), however
  long the stretch.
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
from jaxtrail.specs import CONTROLLER_DEFAULTS, STATION_DEFAULTS

class Controller(NamedTuple):
    """The reactive controller (module docstring): its gains (rad/s and m/s per unit
    probability), the speed floor ``min_speed`` (m/s) for a command that is not a turn, how
    far that floor falls with ``|P(MR) - P(ML)|`` (``turn_slowdown``, 0 to 1; 0: a fixed floor)
    and the longest decision ``max_cycle_s`` under the decision's own command (seconds; the
    decision ends after a metre or these seconds, whichever comes first)."""

    yaw_gain: float = CONTROLLER_DEFAULTS["yaw_gain"]
    speed_gain: float = CONTROLLER_DEFAULTS["speed_gain"]
    min_speed: float = CONTROLLER_DEFAULTS["min_speed"]
    turn_slowdown: float = CONTROLLER_DEFAULTS["turn_slowdown"]
    max_cycle_s: float = CONTROLLER_DEFAULTS["max_cycle_s"]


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

    back_m: float = STATION_DEFAULTS["back_m"]
    height_m: float = STATION_DEFAULTS["height_m"]
    time_constant_s: float = STATION_DEFAULTS["time_constant_s"]
    same_command: bool = STATION_DEFAULTS["same_command"]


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
    under the old command, then the decision's own ``dt - latency_s`` seconds under the new one
    (:func:`advance` from its own pose).
    """
    if station.same_command:
        own = RobotState(drone.position, drone.yaw, before.speed, before.yaw_rate)
        flown, _, _, _ = advance(own, moved.speed, moved.yaw_rate, latency_s,
                                 jnp.maximum(jnp.asarray(dt, jnp.float32) - latency_s, 0.0))
        return DroneState(flown.position, flown.yaw)
    target = station_of(moved, station)
    gain = 1.0 - jnp.exp(-jnp.asarray(dt, jnp.float32) / jnp.maximum(station.time_constant_s, 1e-6))
    turn = jnp.mod(target.yaw - drone.yaw + jnp.pi, 2 * jnp.pi) - jnp.pi
    return DroneState(drone.position + gain * (target.position - drone.position), drone.yaw + gain * turn)


def command(probs, controller: Controller = Controller()):
    """``(speed, yaw_rate)`` of the reactive controller for class probabilities ``[3]``."""
    probs = jnp.asarray(probs, jnp.float32)
    steer = probs[MR] - probs[ML]
    floor = controller.min_speed * jnp.clip(1.0 - controller.turn_slowdown * jnp.abs(steer), 0.0, 1.0)
    speed = jnp.maximum(floor, controller.speed_gain * probs[GS])
    yaw_rate = -controller.yaw_gain * steer
    return speed, yaw_rate


def own_seconds(speed, max_cycle_s) -> jax.Array:
    """Seconds a decision drives under its own command at ``speed``: a metre or
    ``max_cycle_s``, whichever comes first (``max_cycle_s`` at speed 0)."""
    speed = jnp.asarray(speed, jnp.float32)
    cap = jnp.asarray(max_cycle_s, jnp.float32)
    return jnp.where(speed * cap > 1.0, 1.0 / jnp.maximum(speed, 1e-6), cap)


def _drive(position, yaw, speed, yaw_rate, seconds):
    """Moves ``seconds`` at constant speed and yaw rate: the exact circular arc (on the spot at
    speed 0)."""
    turn = yaw_rate * seconds
    mid = yaw + 0.5 * turn
    chord = speed * seconds * jnp.sinc(0.5 * turn / jnp.pi)  # jnp.sinc(x) = sin(pi x) / (pi x)
    return position + chord * jnp.stack([jnp.cos(mid), jnp.sin(mid)]), yaw + turn


def advance(state: RobotState, speed, yaw_rate, latency_s, own_s=None):
    """One decision's cycle (module docstring): ``latency_s`` seconds under the previous
    command (``state.speed x latency_s`` metres, no cap), then ``own_s`` seconds under the new
    one (``None``: one metre, ``1 / speed``; :func:`own_seconds` gives the metre-or-clock rule).

    Returns:
      ``(state, blind_m, own_m, own_s)``: the state with the new command in effect, the metres
      travelled under the previous command, and the metres and seconds under the new one (the
      cycle drove ``blind_m + own_m`` metres in ``latency_s + own_s`` seconds).
    """
    latency = jnp.maximum(jnp.asarray(latency_s, jnp.float32), 0.0)
    speed = jnp.asarray(speed, jnp.float32)
    own_s = 1.0 / jnp.maximum(speed, 1e-6) if own_s is None else jnp.asarray(own_s, jnp.float32)
    blind = state.speed * latency
    position, yaw = _drive(state.position, state.yaw, state.speed, state.yaw_rate, latency)
    position, yaw = _drive(position, yaw, speed, yaw_rate, own_s)
    moved = RobotState(position, yaw, speed, jnp.asarray(yaw_rate, jnp.float32))
    return moved, blind, speed * own_s, own_s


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
           "own_seconds", "relative_to_course", "station_of"]
