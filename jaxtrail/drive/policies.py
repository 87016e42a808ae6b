"""The papers' policies in the loop: the two classifiers, the fusion heads and the gate.

One policy function serves every row of a table of policies, so that a whole table drives
in one vmapped call (:func:`jaxtrail.drive.episodes.run_episodes` with ``rows=True``). A
:class:`PolicyRow` is arrays:

* ``mode`` 0, **gated**: the ground robot's CNN decides; where its confidence
  ``psi = max P`` is under ``threshold`` (or ``threshold >= 1``: always) the decision is the
  fusion head ``combo``'s on both robots' decisions or features (docs/METHOD.md, the gate).
  ``threshold`` 0 is the **ground robot alone**, 1 **always fuse**, the run's eq. 7 threshold
  the papers' **gated** system, and any grid of thresholds a sweep.
* ``mode`` 1, **aerial alone**: the aerial robot's CNN decides.

What the controller steers by, for every row the same way: class probabilities. The ground
CNN's for a decision it takes alone (or the aerial CNN's); for a fused decision the fusion
head's: SOFTMAX's and the DNN's own probabilities (``Head.predict_proba``), and for the SVM,
whose scores are one-vs-rest decision values, ``softmax(a f)`` of its decision values ``f``
with the slope ``a`` the fuse stage fitted once on the fusion split's out-of-fold scores
(:mod:`jaxtrail.fusion.calibrate`, ``calibration__<name>`` in ``PRED_DIR/heads.npz``), which
keeps the SVM's decision (its argmax) and gives it a confidence.

A decision's latency: ``l_g`` alone, ``l_g + l_extra`` (the input kind's fusion path: the
aerial view's extraction, the modelled transfer and the head) when fused, and ``l_aerial``
for the aerial robot alone (its own classification and the modelled transfer of its three
values to the ground robot). :func:`latencies` reads them from the latency stage's
``summary.json`` (``"measured"``) or takes the papers' figures (``"papers"``: SF-Cooper
section 5.3.2, l_g = 0.18 s and l_f = 1.92 s, so l_extra = 1.74 s for either input kind,
and l_aerial = l_g plus the link's transfer of three values).
"""

from __future__ import annotations

import functools
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxtrail import models, paper, specs
from jaxtrail.drive.episodes import Decision
from jaxtrail.fusion import calibrate
from jaxtrail.fusion.head import Head
from jaxtrail.latency import WifiLink

LATENCY_PROFILES = specs.LATENCY_PROFILES  # in jaxtrail.specs, where configs check them without JAX
GATED, AERIAL = 0, 1


class Latencies(NamedTuple):
    """Seconds: ``ground`` (l_g), ``aerial`` (l_aerial), ``extra`` ``{input kind: l_extra}``,
    and the ``profile`` they come from."""

    ground: float
    aerial: float
    extra: dict
    profile: str


def latencies(profile: str, summary: dict | None = None, link: WifiLink = WifiLink()) -> Latencies:
    """The latencies of a profile (see the module docstring).

    Args:
      profile: ``"measured"`` or ``"papers"``.
      summary: the latency stage's ``summary.json`` (``"measured"`` needs it; its ``link``
        replaces ``link``).
      link: the link model for the papers' profile.

    Raises:
      ValueError: an unknown profile, or ``"measured"`` without a summary with kinds.
    """
    if profile not in LATENCY_PROFILES:
        raise ValueError(f"latency profile: {profile!r} is not one of {list(LATENCY_PROFILES)}")
    if profile == "papers":
        l_g = paper.THEOREM2_EXAMPLE["ground_latency_s"]
        l_extra = paper.THEOREM2_EXAMPLE["fusion_latency_s"] - l_g
        return Latencies(l_g, l_g + link.transfer_seconds(3), {"decision": l_extra, "feature": l_extra}, profile)
    kinds = (summary or {}).get("kinds")
    if not kinds:
        raise ValueError("latency profile 'measured': the run's latency summary.json has no 'kinds'")
    first = next(iter(kinds.values()))
    recorded = first.get("link") or {}
    link = WifiLink(**{k: recorded[k] for k in ("bandwidth_bps", "round_trip_s", "value_bytes") if k in recorded})
    l_g = float(first["l_g"])
    return Latencies(l_g, l_g + link.transfer_seconds(3), {k: float(v["l_extra"]) for k, v in kinds.items()},
                     profile)


class Combo(NamedTuple):
    """A fitted head: ``name`` (``<head>_<input>``), the ``head``, its ``kind`` and ``params``;
    ``calibration``: the slope ``a`` of ``softmax(a * scores)`` for a head whose scores are
    not probabilities (the SVM; :mod:`jaxtrail.fusion.calibrate`), ``None`` for the others."""

    name: str
    head: Head
    kind: str
    params: object
    calibration: float | None = None


def head_proba(head: Head, params, inputs, slope=None) -> jax.Array:
    """The class probabilities ``[m, 3]`` a fused decision steers by (module docstring):
    ``head.predict_proba`` where its scores are probabilities, else
    ``calibrate.calibrated_proba(head.predict(...), slope)``."""
    if head.scores_are_probabilities:
        return head.predict_proba(params, inputs)
    if slope is None:
        raise ValueError(f"head_proba: the {head.name} head's scores are not probabilities; give its calibration slope")
    return calibrate.calibrated_proba(head.predict(params, inputs), slope)


class PolicyRow(NamedTuple):
    """One policy (see the module docstring); every field an array, rows stack."""

    mode: jax.Array
    combo: jax.Array
    threshold: jax.Array
    l_g: jax.Array
    l_aerial: jax.Array
    l_extra: jax.Array


def row(mode: int, combo: int, threshold: float, lat: Latencies, kind: str) -> PolicyRow:
    """A row for ``combo`` (an index into the policy's combos) of input ``kind``."""
    return PolicyRow(np.int32(mode), np.int32(combo), np.float32(threshold), np.float32(lat.ground),
                     np.float32(lat.aerial), np.float32(lat.extra[kind]))


def stack_rows(rows: Sequence[PolicyRow]) -> PolicyRow:
    """Rows stacked on a leading axis (``R``)."""
    if not rows:
        raise ValueError("rows: need at least one policy row")
    return PolicyRow(*(jnp.asarray(np.stack(column)) for column in zip(*rows)))


class PolicyParams(NamedTuple):
    """The arrays an image policy needs: both classifiers' parameters, every combo's head
    parameters, every combo's calibration slope (``slopes``, f32 ``[]`` each; 1 for a head
    whose scores are probabilities, where it is unused) and the row (rows stacked: pass
    :data:`ROW_AXES` as ``row_axes``). Build it with :func:`policy_params`."""

    ground: object
    aerial: object
    heads: tuple
    slopes: tuple
    row: PolicyRow


#: ``run_episodes(..., row_axes=ROW_AXES)``: only the rows carry the leading axis.
ROW_AXES = PolicyParams(None, None, None, None, 0)


def policy_params(ground, aerial, combos: Sequence[Combo], rows: PolicyRow) -> PolicyParams:
    """:class:`PolicyParams` for ``combos`` (their head parameters and slopes, in order)."""
    return PolicyParams(ground, aerial, tuple(c.params for c in combos),
                        tuple(jnp.float32(1.0 if c.calibration is None else c.calibration) for c in combos), rows)


def make_policy(ground_model: models.Model, aerial_model: models.Model, combos: Sequence[Combo]):
    """The image policy of every row (static: the two networks and the heads; the
    parameters come in :class:`PolicyParams`). Returns ``policy(policy_params, key, obs, state)``."""
    combos = tuple(combos)
    if not combos:
        raise ValueError("combos: the policy needs at least one fitted head")
    missing = [c.name for c in combos if not c.head.scores_are_probabilities and c.calibration is None]
    if missing:
        raise ValueError(f"combos: {missing} give scores, not probabilities, and have no calibration slope "
                         "(Combo.calibration: the fuse stage's calibration__<name> in heads.npz)")
    return _image_policy(ground_model, aerial_model, tuple((c.head, c.kind) for c in combos))


@functools.lru_cache(maxsize=64)
def _image_policy(ground_model: models.Model, aerial_model: models.Model, heads: tuple):
    """:func:`make_policy`'s function, one object per static inputs: ``run_episodes`` takes
    the policy as a static argument, so a new closure for the same networks and heads would
    trace and compile the episodes again (about 20 s for the quick profile's courses)."""

    def classify(model, params, image):
        _, aux = model.apply(params, models.prepare_images(image[None], model.image_size))
        return aux["probs"][0], aux["features"][0]

    def policy(policy_params: PolicyParams, key, obs, state):
        del key, state
        p_g, f_g = classify(ground_model, policy_params.ground, obs.ground)
        p_a, f_a = classify(aerial_model, policy_params.aerial, obs.aerial)
        inputs = {"decision": (p_g[None], p_a[None]), "feature": (f_g[None], f_a[None])}
        fused = jnp.stack([head_proba(head, params, inputs[kind], slope)[0]
                           for (head, kind), params, slope in zip(heads, policy_params.heads, policy_params.slopes)])
        r = policy_params.row
        psi = jnp.max(p_g)
        fuse = (psi < r.threshold) | (r.threshold >= 1.0)
        gated = jnp.where(fuse, fused[r.combo], p_g)
        aerial = r.mode == AERIAL
        probs = jnp.where(aerial, p_a, gated)
        latency = jnp.where(aerial, r.l_aerial, r.l_g + jnp.where(fuse, r.l_extra, 0.0))
        return Decision(probs, latency, fuse & ~aerial)

    return policy


__all__ = ["AERIAL", "Combo", "GATED", "LATENCY_PROFILES", "Latencies", "PolicyParams", "PolicyRow", "ROW_AXES",
           "head_proba", "latencies", "make_policy", "policy_params", "row", "stack_rows"]
