"""Disturbances: seeded events along a course that turn the ground robot into a limited-view pose.

A disturbance is a slip or an obstacle that turns the ground robot ``low_deg`` to
``high_deg`` degrees away from the trail, to the left or the right, as the limited-view data
turn it (:mod:`jaxtrail.world.pairs`, ``WorldConfig.limited_view_yaw_deg``): its heading error
is set to ``side x angle`` (the trail's direction at its nearest point plus the angle), its
position and the command in effect are kept. Its drone is not turned: it keeps the station it
had (behind the robot, facing the trail) and catches up over the next decisions by its own
station keeping (:func:`jaxtrail.drive.robot.follow`), so the first decision after a
disturbance sees a limited-view ground image beside a basic aerial one, as in the papers' set.

**Where**: event ``j`` (0, 1, ...) lies at a fixed arclength ``s_j = s_{j-1} + gap_j`` of the
course (``s_{-1} = 0``). The gaps are ``min_gap_m`` plus an exponential draw whose mean makes
the mean gap ``100 / rate_per_100m`` metres, so the course has ``rate_per_100m`` events per
100 m of its length on average and no two closer than ``min_gap_m``. Gap, side and angle of
event ``j`` come from ``fold_in(key(seed), j)``, the seed drawn once from the episode's key
(:func:`seed_of`): every policy row that drives an episode's key meets the same events at the
same arclengths, with the same angles (common random numbers across rows).

**When** (:meth:`jaxtrail.drive.env.TrailEnv.step_env`): an event fires at the end of the first
decision's cycle that reaches its arclength, unless that cycle ended in an intervention or an
earlier disturbance is still pending (it then fires at the first cycle end after that), so at
most one disturbance is pending at a time and none is lost. ``rate_per_100m`` 0: none.

**Recovery**: a pending disturbance is *recovered* at the first later cycle end where the heading
error is within ``Rules.recovery_heading_deg`` and the lateral offset within
``Rules.recovery_lateral_m`` with no intervention in between, after the metres driven since it
fired (``recovery_m``); it *failed* if an intervention comes first; it is *unresolved* if the
episode ends first.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxtrail.specs import DISTURBANCE_DEFAULTS

#: ``fold_in`` tag of the disturbances' stream in the episode's reset key.
STREAM = 0x0D15


class Disturbances(NamedTuple):
    """The events of a course (module docstring): ``rate_per_100m`` events per 100 m of the
    course (0: none), each turning the ground robot ``low_deg`` to ``high_deg`` degrees away
    from the trail, no two closer than ``min_gap_m`` metres."""

    rate_per_100m: float = 0.0
    low_deg: float = DISTURBANCE_DEFAULTS["low_deg"]
    high_deg: float = DISTURBANCE_DEFAULTS["high_deg"]
    min_gap_m: float = DISTURBANCE_DEFAULTS["min_gap_m"]


def check(d: Disturbances, where: str = "disturbances") -> Disturbances:
    """``d`` if its values make events (Python numbers only; traced values pass unchecked).

    Raises:
      ValueError: naming the field of ``where`` that is wrong.
    """
    try:
        rate, low, high, gap = (float(v) for v in d)
    except (TypeError, jax.errors.ConcretizationTypeError):
        return d
    if not rate >= 0:
        raise ValueError(f"{where}.rate_per_100m: must be >= 0, got {rate!r}")
    if not 0 < low <= high <= 180:
        raise ValueError(f"{where}: the angles must satisfy 0 < low_deg <= high_deg <= 180, got {low!r}, {high!r}")
    if not gap >= 0:
        raise ValueError(f"{where}.min_gap_m: must be >= 0, got {gap!r}")
    if rate > 0 and not 100.0 / rate > gap:
        raise ValueError(f"{where}.rate_per_100m: {rate!r} per 100 m leaves a mean gap of {100.0 / rate:g} m, "
                         f"not more than min_gap_m {gap!r}")
    return d


def seed_of(key) -> jax.Array:
    """The disturbances' seed (``uint32 []``) of the episode whose reset key is ``key``."""
    return jax.random.bits(jax.random.fold_in(key, STREAM), (), jnp.uint32)


def event(seed, j, d: Disturbances) -> tuple[jax.Array, jax.Array]:
    """Event ``j``'s ``(gap_m, heading_deg)``: metres after event ``j - 1`` (after the start
    for ``j = 0``; ``inf`` when the rate is 0) and the heading error it sets (signed:
    positive turns the robot left of the trail)."""
    u = jax.random.uniform(jax.random.fold_in(jax.random.key(seed), j), (3,))
    rate = jnp.asarray(d.rate_per_100m, jnp.float32)
    min_gap = jnp.asarray(d.min_gap_m, jnp.float32)
    mean_gap = 100.0 / jnp.maximum(rate, 1e-9)
    gap = min_gap + (mean_gap - min_gap) * -jnp.log1p(-u[0])
    gap = jnp.where(rate > 0, gap, jnp.inf)
    side = jnp.where(u[1] < 0.5, 1.0, -1.0)
    angle = d.low_deg + (jnp.asarray(d.high_deg, jnp.float32) - d.low_deg) * u[2]
    return gap, side * angle


__all__ = ["Disturbances", "STREAM", "check", "event", "seed_of"]
