"""The ground robot: unicycle kinematics, one decision per metre, and the papers' controller.

Frame: x, y on the ground, yaw counter-clockwise from +x (as :mod:`jaxtrail.world`).

* **Controller** (docs/METHOD.md, control and platform): yaw rate proportional to
  ``P(MR) - P(ML)``, positive steering right (clockwise), and speed proportional to ``P(GS)``
  with a floor: ``speed = max(min_speed, speed_gain P(GS))``,
  ``yaw_rate = -yaw_gain (P(MR) - P(ML))``.
* **One decision per metre**: each decision moves the robot 1 m along its path. A decision's
  command takes effect after its latency ``L``: for the first ``min(1, v_prev L)`` metres the
  robot moves on under the previous command (travelling blind), then under the new one. A
  latency longer than a metre's travel is cut at that metre: the next decision's image is taken
  at the end of it, as in the papers' one-decision-per-metre runs.
* **Kinematics**: constant speed and yaw rate over a stretch of ``d`` metres turn the heading
  by ``yaw_rate d / speed``; positions are integrated in :data:`SUBSTEPS` midpoint steps.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxtrail.labels import GS, ML, MR

SUBSTEPS = 4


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


def command(probs, controller: Controller = Controller()):
    """``(speed, yaw_rate)`` of the reactive controller for class probabilities ``[3]``."""
    probs = jnp.asarray(probs, jnp.float32)
    speed = jnp.maximum(controller.min_speed, controller.speed_gain * probs[GS])
    yaw_rate = -controller.yaw_gain * (probs[MR] - probs[ML])
    return speed, yaw_rate


def _drive(position, yaw, speed, yaw_rate, distance):
    """Moves ``distance`` metres at constant speed and yaw rate (midpoint sub-steps)."""
    turn = yaw_rate * distance / jnp.maximum(speed, 1e-6) / SUBSTEPS
    step = distance / SUBSTEPS

    def body(carry, _):
        p, y = carry
        mid = y + 0.5 * turn
        return (p + step * jnp.stack([jnp.cos(mid), jnp.sin(mid)]), y + turn), None

    (position, yaw), _ = jax.lax.scan(body, (position, yaw), None, length=SUBSTEPS)
    return position, yaw


def advance(state: RobotState, speed, yaw_rate, latency_s) -> tuple[RobotState, jax.Array]:
    """One decision: a metre of travel, the new command taking effect after ``latency_s``.

    Returns:
      ``(state, blind_m)``: the state with the new command in effect, and the metres
      travelled under the previous command.
    """
    blind = jnp.clip(state.speed * latency_s, 0.0, 1.0)
    position, yaw = _drive(state.position, state.yaw, state.speed, state.yaw_rate, blind)
    position, yaw = _drive(position, yaw, speed, yaw_rate, 1.0 - blind)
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


__all__ = ["Controller", "RobotState", "SUBSTEPS", "advance", "command", "relative_to_course"]
