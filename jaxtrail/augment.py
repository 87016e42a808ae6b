"""Training-set augmentation as pure, keyed JAX functions (docs/METHOD.md, data).

Everything here is jittable and vmappable and runs inside the training step.
Images are float32 in ``[0, 1]`` with shape ``[..., H, W, 3]``; leading axes are
treated as one stack that shares a single random draw (use :func:`augment_batch`
for independent draws per example).

The three augmentations of the papers (SF-Cooper section 5.1, DL-Cooper section V.A):

* left/right mirror WITH label swap (ML <-> MR, GS stays GS). The ground image and
  its aerial partner are mirrored together so the pair stays consistent. A mirror
  that keeps the label (Caffe's ``mirror: true``) would teach the network that a
  trail heading left means "move right"; it deliberately does not exist here.
* mild affine distortion: +-10% translation, +-15 degree rotation (the papers print
  "15%"; degrees is our reading), +-10% scale,
  about the image centre, bilinear sampling with a replicated border (the same
  convention as ``cv2.warpAffine(..., flags=INTER_LINEAR,
  borderMode=BORDER_REPLICATE)``, so :func:`warp_affine` can be checked against
  OpenCV; see :func:`affine_matrix`).
* additive Gaussian noise, mean 0, variance 0.01, then clipped back to ``[0, 1]``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxtrail import labels
from jaxtrail.specs import AugmentConfig  # a plain dataclass, no JAX (jaxtrail.specs)

#: Batch keys that hold images; every one present is augmented.
IMAGE_KEYS = ("ground", "aerial", "image")


#: No augmentation at all (evaluation, tests).
NO_AUGMENT = AugmentConfig(mirror_prob=0.0, affine=False, noise_variance=0.0)


def mirror_image(image: jax.Array) -> jax.Array:
    """Flips ``Float[Array, "... H W C"]`` left/right (the width axis)."""
    return jnp.flip(image, axis=-2)


def mirror_pair(ground: jax.Array, aerial: jax.Array, label: jax.Array):
    """Mirrors a ground/aerial pair together and swaps ML <-> MR (docs/METHOD.md, data).

    Args:
      ground: ``Float[Array, "... H W 3"]`` ground image(s).
      aerial: ``Float[Array, "... H W 3"]`` aerial image(s) (may be ``None``).
      label: ``Int[Array, "..."]`` class ids.

    Returns:
      ``(ground, aerial, label)`` mirrored; applying it twice is the identity.
    """
    mirrored_aerial = None if aerial is None else mirror_image(aerial)
    return mirror_image(ground), mirrored_aerial, labels.mirror_label(label)


def random_mirror(key: jax.Array, ground, aerial, label, prob: float = 0.5):
    """With probability ``prob``, :func:`mirror_pair`; one coin for the whole input.

    Args:
      key: PRNG key.
      ground: ``Float[Array, "... H W 3"]``.
      aerial: ``Float[Array, "... H W 3"]`` or ``None``.
      label: ``Int[Array, "..."]``.
      prob: mirror probability (a Python float or a traced scalar).

    Returns:
      ``(ground, aerial, label)``, all mirrored or none.
    """
    flip = jax.random.bernoulli(key, prob)
    mg, ma, ml = mirror_pair(ground, aerial, label)
    ground = jnp.where(flip, mg, ground)
    aerial = None if aerial is None else jnp.where(flip, ma, aerial)
    label = jnp.where(flip, ml, label)
    return ground, aerial, label


def affine_matrix(angle_deg, scale, translate_xy, image_size) -> jax.Array:
    """The forward 2x3 affine map (source pixel -> destination pixel).

    Rotation by ``angle_deg`` (counter-clockwise on screen, as OpenCV's
    ``getRotationMatrix2D``) and isotropic ``scale`` about the image centre, then a
    shift of ``translate_xy`` pixels. Pixel ``(x, y)`` = (column, row), pixel
    centres at integers, the same convention as ``cv2.warpAffine``.

    Args:
      angle_deg: scalar rotation in degrees.
      scale: scalar zoom factor.
      translate_xy: ``Float[Array, "2"]`` shift in pixels (x, y).
      image_size: static ``(H, W)``.

    Returns:
      ``Float[Array, "2 3"]`` matrix ``M`` with ``dst = M @ [x, y, 1]``.
    """
    height, width = image_size
    center = jnp.array([(width - 1) / 2.0, (height - 1) / 2.0], jnp.float32)
    theta = jnp.deg2rad(jnp.asarray(angle_deg, jnp.float32))
    cos, sin = jnp.cos(theta) * scale, jnp.sin(theta) * scale
    linear = jnp.stack([jnp.stack([cos, sin]), jnp.stack([-sin, cos])])
    offset = center - linear @ center + jnp.asarray(translate_xy, jnp.float32)
    return jnp.concatenate([linear, offset[:, None]], axis=1)


def warp_affine(image: jax.Array, matrix: jax.Array) -> jax.Array:
    """Warps by a forward affine map, bilinear, replicated border (like OpenCV).

    Each destination pixel reads the source at ``M^-1 @ dst`` and interpolates
    its four neighbours; coordinates outside the image are clamped to the edge,
    so outputs are convex combinations of inputs and stay in the input's range.

    Args:
      image: ``Float[Array, "... H W C"]``; all leading axes share the warp.
      matrix: ``Float[Array, "2 3"]`` forward map from :func:`affine_matrix`.

    Returns:
      ``Float[Array, "... H W C"]`` warped image, same dtype.
    """
    *lead, height, width, channels = image.shape
    stack = image.reshape((-1, height, width, channels))
    linear, offset = matrix[:, :2], matrix[:, 2]
    inverse = jnp.linalg.inv(linear)
    ys, xs = jnp.meshgrid(
        jnp.arange(height, dtype=jnp.float32), jnp.arange(width, dtype=jnp.float32), indexing="ij"
    )
    dst = jnp.stack([xs.ravel(), ys.ravel()]) - offset[:, None]  # [2, H*W]
    src = inverse @ dst
    src_x = jnp.clip(src[0], 0.0, width - 1.0)
    src_y = jnp.clip(src[1], 0.0, height - 1.0)
    x0, y0 = jnp.floor(src_x), jnp.floor(src_y)
    wx, wy = src_x - x0, src_y - y0
    x0i, y0i = x0.astype(jnp.int32), y0.astype(jnp.int32)
    x1i, y1i = jnp.minimum(x0i + 1, width - 1), jnp.minimum(y0i + 1, height - 1)
    flat = stack.reshape((stack.shape[0], height * width, channels))

    def tap(yi, xi):
        return jnp.take(flat, yi * width + xi, axis=1)  # [N, H*W, C]

    def weight(w):
        return w.astype(image.dtype)[None, :, None]

    top = tap(y0i, x0i) * weight(1 - wx) + tap(y0i, x1i) * weight(wx)
    bottom = tap(y1i, x0i) * weight(1 - wx) + tap(y1i, x1i) * weight(wx)
    warped = top * weight(1 - wy) + bottom * weight(wy)
    return warped.reshape((*lead, height, width, channels))


def sample_affine(key: jax.Array, image_size, config: AugmentConfig = AugmentConfig()):
    """Draws one random distortion matrix within the configured ranges.

    Rotation, scale and the two shifts are uniform in +-``max_*``.

    Args:
      key: PRNG key.
      image_size: static ``(H, W)``.
      config: ranges.

    Returns:
      ``Float[Array, "2 3"]`` forward matrix for :func:`warp_affine`.
    """
    height, width = image_size
    k_rot, k_scale, k_shift = jax.random.split(key, 3)
    angle = jax.random.uniform(k_rot, (), minval=-config.max_rotate_deg, maxval=config.max_rotate_deg)
    scale = 1.0 + jax.random.uniform(k_scale, (), minval=-config.max_scale, maxval=config.max_scale)
    shift = jax.random.uniform(k_shift, (2,), minval=-config.max_translate, maxval=config.max_translate)
    shift = shift * jnp.array([width, height], jnp.float32)
    return affine_matrix(angle, scale, shift, image_size)


def random_affine(key: jax.Array, image: jax.Array, config: AugmentConfig = AugmentConfig()):
    """Applies one random affine distortion to ``Float[Array, "... H W C"]``."""
    matrix = sample_affine(key, image.shape[-3:-1], config)
    return warp_affine(image, matrix)


def gaussian_noise(key: jax.Array, image: jax.Array, variance: float = 0.01) -> jax.Array:
    """Adds N(0, ``variance``) noise per value, then clips to ``[0, 1]``.

    Args:
      key: PRNG key.
      image: ``Float[Array, "... H W C"]`` in ``[0, 1]``.
      variance: noise variance (the papers: 0.01, i.e. standard deviation 0.1).

    Returns:
      Noisy image, same shape and dtype, in ``[0, 1]``.
    """
    noise = jax.random.normal(key, image.shape, image.dtype) * jnp.sqrt(jnp.asarray(variance, image.dtype))
    return jnp.clip(image + noise, 0.0, 1.0)


def augment_example(key: jax.Array, example: dict, config: AugmentConfig = AugmentConfig()) -> dict:
    """Augments one example: joint mirror, then per-image affine and noise.

    Args:
      key: PRNG key.
      example: dict with ``label`` (int scalar) and any of :data:`IMAGE_KEYS`
        (``Float[Array, "H W 3"]`` in [0, 1]); other entries pass through.
      config: the augmentation settings.

    Returns:
      A new dict with the same keys and shapes.
    """
    present = [name for name in IMAGE_KEYS if name in example]
    if not present:
        raise ValueError(f"augment: example has none of the image keys {IMAGE_KEYS}; keys: {sorted(example)}")
    if "label" not in example:
        raise ValueError("augment: example has no 'label' (the mirror must swap it)")
    out = dict(example)
    k_mirror, k_rest = jax.random.split(key)
    if config.mirror_prob > 0:
        # One coin for the whole example, so ground and aerial stay a consistent pair.
        flip = jax.random.bernoulli(k_mirror, config.mirror_prob)
        for name in present:
            out[name] = jnp.where(flip, mirror_image(out[name]), out[name])
        out["label"] = jnp.where(flip, labels.mirror_label(out["label"]), out["label"])
    for index, name in enumerate(present):
        k_affine, k_noise = jax.random.split(jax.random.fold_in(k_rest, index))
        image = out[name]
        if config.affine:
            image = random_affine(k_affine, image, config)
        if config.noise_variance > 0:
            image = gaussian_noise(k_noise, image, config.noise_variance)
        out[name] = image
    return out


def augment_batch(key: jax.Array, batch: dict, config: AugmentConfig = AugmentConfig()) -> dict:
    """Augments every example of a batch with its own random draw.

    Args:
      key: PRNG key for the batch.
      batch: dict with ``label`` ``Int[Array, "B"]`` and any of :data:`IMAGE_KEYS`
        as ``Float[Array, "B H W 3"]`` in [0, 1]; other ``[B, ...]`` entries pass
        through unchanged.
      config: the augmentation settings (static).

    Returns:
      A new dict, same keys, shapes and dtypes.
    """
    if "label" not in batch:
        raise ValueError("augment_batch: batch has no 'label'")
    batch_size = batch["label"].shape[0]
    keys = jax.random.split(key, batch_size)
    return jax.vmap(lambda k, ex: augment_example(k, ex, config))(keys, batch)
