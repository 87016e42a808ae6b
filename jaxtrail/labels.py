"""The three trail-following decisions and the rule that maps an angle to one.

Class ids are fixed everywhere in jaxtrail: ``ML = 0`` (move left), ``GS = 1``
(go straight), ``MR = 2`` (move right).

``alpha`` is the signed horizontal angle, in degrees, from the camera's optical
axis to the direction the trail leads (docs/METHOD.md, labels). Negative means the trail
heads to the left of the image, so the robot must move left.

Boundary rule (SF-Cooper's, extended to the whole circle):

* ``-beta <= alpha <= +beta``  -> GS  (both edges of the straight band are GS;
  DL-Cooper instead puts ``+beta`` in MR, we do not).
* ``alpha < -beta``            -> ML, including ``alpha = -90`` exactly.
* ``alpha > +beta``            -> MR, including ``alpha = +90`` exactly.

The papers' ranges stop at +-90 degrees (``+90`` itself is in no range there);
we give ``+-90`` and anything beyond (a robot turned past the trail) the label of
its side, so every finite angle has exactly one label. Angles are wrapped to
``(-180, 180]`` first, so ``-180`` and ``180`` both mean MR.
"""

from __future__ import annotations

from typing import Any

import numpy as np

ML, GS, MR = 0, 1, 2
NUM_CLASSES = 3
CLASS_NAMES = ("ML", "GS", "MR")
CLASS_LONG_NAMES = ("move left", "go straight", "move right")
DEFAULT_BETA_DEG = 15.0


def _xp(x: Any):
    """NumPy for NumPy/Python inputs, jax.numpy for JAX arrays and tracers."""
    if type(x).__module__.startswith("jax") or hasattr(x, "aval"):
        import jax.numpy as jnp

        return jnp
    return np


def wrap_degrees(angle_deg):
    """Wraps angles to ``(-180, 180]`` degrees (NumPy or JAX)."""
    xp = _xp(angle_deg)
    angle = xp.asarray(angle_deg)
    wrapped = xp.mod(angle + 180.0, 360.0) - 180.0
    wrapped = xp.where(wrapped == -180.0, 180.0, wrapped)
    # Angles already in range are returned as they are: the shift by 180 would round
    # away their last bits in float32 (15 + one ulp would become 15, a boundary value).
    return xp.where((angle > -180.0) & (angle <= 180.0), angle, wrapped)


def label_from_angle(alpha_deg, beta_deg=DEFAULT_BETA_DEG):
    """Maps the trail angle to a class id by the boundary rule in the module doc.

    Args:
      alpha_deg: ``Float[Array, "..."]`` signed angle in degrees (NumPy or JAX).
      beta_deg: half-width of the go-straight band, 15 degrees in the papers.

    Returns:
      ``Int[Array, "..."]`` class ids (int32), same array library as the input.
    """
    xp = _xp(alpha_deg)
    if isinstance(beta_deg, (int, float)) and beta_deg < 0:
        raise ValueError(f"beta_deg must be >= 0, got {beta_deg}")
    alpha = wrap_degrees(alpha_deg)
    label = xp.where(alpha < -beta_deg, ML, xp.where(alpha > beta_deg, MR, GS))
    return label.astype(xp.int32)


def mirror_label(label):
    """The label of the left/right mirrored image: ML <-> MR, GS stays GS."""
    xp = _xp(label)
    label = xp.asarray(label)
    return (NUM_CLASSES - 1 - label).astype(label.dtype)


def check_labels(label, where: str = "labels"):
    """Raises ``ValueError`` naming ``where`` if any label is outside 0..2."""
    arr = np.asarray(label)
    bad = (arr < 0) | (arr >= NUM_CLASSES) | (arr != np.round(arr))
    if np.any(bad):
        first = arr[bad].ravel()[0].item()
        raise ValueError(
            f"{where}: label {first!r} is outside 0..{NUM_CLASSES - 1} "
            f"({int(bad.sum())} bad of {arr.size}); ids are ML=0, GS=1, MR=2"
        )
    return arr.astype(np.int32)
