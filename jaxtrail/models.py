"""The per-robot classifiers as pure ``init`` / ``apply`` functions (docs/METHOD.md, per-robot classifiers).

``create(name, num_classes=3, image_size=(H, W))`` returns a :class:`Model` with

* ``init(key) -> params`` and
* ``apply(params, images, *, train=False, key=None) -> (logits, aux)``,

where ``images`` is ``Float[Array, "B H W 3"]`` in ``[0, 1]``, ``logits`` is
``Float[Array, "B num_classes"]``, ``aux["probs"]`` the softmax ("decision") and
``aux["features"]`` ``Float[Array, "B D"]`` the vector the fusion heads consume
(FC7 with D = 4,096 for AlexNet, the penultimate layer for the small models).
Both are plain functions of arrays: they work under ``jit``, ``vmap`` and ``grad``.
The modules are Flax Linen; users never touch them.

Architectures:

* ``"alexnet"``: the Caffe reference model the papers used (docs/METHOD.md, per-robot classifiers):
  conv1 96@11x11/4, LRN, max-pool 3/2; conv2 256@5x5 pad 2 in 2 groups, LRN,
  pool; conv3 384@3x3; conv4 384@3x3 in 2 groups; conv5 256@3x3 in 2 groups;
  pool; fc6 4096 + dropout 0.5; fc7 4096 + dropout 0.5; fc8 with ``num_classes``
  outputs. Pooling rounds up as Caffe does, so 224x224 and 227x227 inputs both
  reach 6x6x256 before fc6 and have the same parameter count. Initialisation
  follows the reference prototxt (Gaussian std 0.01, 0.005 for fc6/fc7; bias 1
  on conv2/4/5 and fc6/fc7, 0 elsewhere).
* ``"small"``: conv 32-64-128-256 (3x3, ReLU, 2x2 max-pool each), fc 256, fc out.
* ``"tiny"``: conv 16-32-64, fc 128, fc out. The CPU "quick" profile uses it.

Grouped convolutions are two convolutions on the channel halves, concatenated
(the same maths as Caffe's ``group: 2``), so every convolution is a plain one
whose gradients :func:`conv2d` writes. Pooling and LRN have written-out
gradients too; docs/PERF.md ("The CPU training step") has the measurements.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from jaxtrail import labels
from jaxtrail import specs
from jaxtrail.checks import as_image_size
from jaxtrail.specs import MODEL_NAMES, ModelConfig  # noqa: F401 (MODEL_NAMES re-exported); plain dataclasses, no JAX

# Caffe's AlexNet LRN (docs/METHOD.md, per-robot classifiers): local_size 5, alpha 1e-4, beta 0.75, k 1.
LRN_SIZE, LRN_ALPHA, LRN_BETA, LRN_K = 5, 1e-4, 0.75, 1.0


# name -> (conv widths, hidden width)
_SMALL_FAMILY = specs.SMALL_FAMILY


def _lrn_window_sum(v: jax.Array) -> jax.Array:
    """Sum over the ``LRN_SIZE`` channels centred on each channel (zero-padded)."""
    half = LRN_SIZE // 2
    padded = jnp.pad(v, ((0, 0), (0, 0), (0, 0), (half, half)))
    channels = v.shape[-1]
    return sum(padded[..., i : i + channels] for i in range(LRN_SIZE))


def _lrn_scale(x: jax.Array) -> jax.Array:
    return LRN_K + (LRN_ALPHA / LRN_SIZE) * _lrn_window_sum(jnp.square(x))


def _pow_minus_beta(scale: jax.Array) -> jax.Array:
    # scale ** -0.75 = rsqrt(scale) * sqrt(rsqrt(scale)); cheaper than a general power.
    inv = jax.lax.rsqrt(scale)
    return inv * jnp.sqrt(inv)


@jax.custom_vjp
def local_response_norm(x: jax.Array) -> jax.Array:
    """Caffe's across-channel LRN: ``x / (k + alpha/n * sum_window x^2) ** beta``.

    The gradient is written out (``dx = g s^-b - 2 a b / n * x * W(g y / s)``,
    ``W`` the same channel window): two passes over the activations, where
    autodiff of the window's pad and slices made XLA:CPU write one full-size
    temporary per window tap (experiments/bench_classifiers.py).

    Args:
      x: ``Float[Array, "B H W C"]`` (float32; other dtypes are computed in float32).

    Returns:
      Same shape and dtype; the window of ``LRN_SIZE`` channels is centred and zero-padded.
    """
    return _lrn_fwd(x)[0]


def _lrn_fwd(x):
    v = x.astype(jnp.float32)
    scale = _lrn_scale(v)
    return (v * _pow_minus_beta(scale)).astype(x.dtype), (x, scale)


def _lrn_bwd(residuals, g):
    x, scale = residuals
    v, g = x.astype(jnp.float32), g.astype(jnp.float32)
    inv = _pow_minus_beta(scale)
    inner = _lrn_window_sum(g * v * inv / scale)
    grad = g * inv - (2.0 * LRN_ALPHA * LRN_BETA / LRN_SIZE) * v * inner
    return (grad.astype(x.dtype),)


local_response_norm.defvjp(_lrn_fwd, _lrn_bwd)


def _pool_geometry(size: int, window: int, stride: int, ceil: bool) -> tuple[int, int]:
    """(output size, padding after) of one spatial axis."""
    out = (-(-(size - window) // stride) if ceil else (size - window) // stride) + 1
    return out, (out - 1) * stride + window - size


@functools.partial(jax.custom_vjp, nondiff_argnums=(1, 2, 3, 4, 5))
def _max_pool(x: jax.Array, window: int, stride: int, ceil: bool, size: tuple[int, int], relu: bool) -> jax.Array:
    return _max_pool_fwd(x, window, stride, ceil, size, relu)[0]


def _max_pool_fwd(x, window, stride, ceil, size, relu):
    (out_h, pad_h), (out_w, pad_w) = (_pool_geometry(n, window, stride, ceil) for n in size)
    # Rows/columns past the end are -inf (Caffe's rounding reads them, so they never win);
    # floor rounding crops them instead.
    padded = jnp.pad(x, ((0, 0), (0, max(pad_h, 0)), (0, max(pad_w, 0)), (0, 0)), constant_values=-jnp.inf)
    best = index = None
    for tap in range(window * window):
        dy, dx = divmod(tap, window)
        view = jax.lax.slice(padded, (0, dy, dx, 0),
                             (x.shape[0], dy + (out_h - 1) * stride + 1, dx + (out_w - 1) * stride + 1, x.shape[3]),
                             (1, stride, stride, 1))
        if best is None:
            best, index = view, jnp.zeros(view.shape, jnp.int8)
        else:  # the first maximum wins ties, as in Caffe and PyTorch
            better = view > best
            best, index = jnp.where(better, view, best), jnp.where(better, jnp.int8(tap), index)
    if relu:  # relu(max(x)) == max(relu(x)); a window whose maximum is <= 0 passes no gradient
        positive = best > 0
        best, index = jnp.where(positive, best, jnp.zeros((), best.dtype)), jnp.where(positive, index, jnp.int8(-1))
    return best, index


def _max_pool_bwd(window, stride, ceil, size, relu, index, g):
    (_, pad_h), (_, pad_w) = (_pool_geometry(n, window, stride, ceil) for n in size)
    zero = jnp.zeros((), g.dtype)
    grad = None
    for tap in range(window * window):
        dy, dx = divmod(tap, window)
        # This tap's share, placed at its strided positions of the padded input.
        part = jax.lax.pad(jnp.where(index == tap, g, zero), zero,
                           ((0, 0, 0), (dy, window - 1 - dy, stride - 1), (dx, window - 1 - dx, stride - 1),
                            (0, 0, 0)))
        grad = part if grad is None else grad + part
    # Drop the -inf padding (ceil) or restore the cropped trailing rows (floor).
    grad = jax.lax.pad(grad, zero, ((0, 0, 0), (0, -pad_h, 0), (0, -pad_w, 0), (0, 0, 0)))
    return (grad,)


_max_pool.defvjp(_max_pool_fwd, _max_pool_bwd)


def caffe_max_pool(x: jax.Array, window: int = 3, stride: int = 2, *, relu: bool = False) -> jax.Array:
    """Max pooling with Caffe's ceil rounding: ``out = ceil((n - window) / stride) + 1``.

    Written as the maximum of ``window**2`` strided slices of the (-inf padded)
    input, recording which tap won; the gradient sends each output's gradient
    back to that tap (the first maximum on ties). One pass each way, where
    ``reduce_window``'s ``select_and_scatter`` or autodiff of the chained
    maximums cost several on XLA:CPU.

    Args:
      x: ``Float[Array, "B H W C"]``.
      window, stride: static pooling window and stride.
      relu: pool ``relu(x)`` (the same values as pooling first, then relu), with
        one pass each way: the backward pass needs neither ``x`` nor a mask.

    Returns:
      ``Float[Array, "B H' W' C"]``.
    """
    return _max_pool(x, window, stride, True, tuple(x.shape[1:3]), relu)


def max_pool_2x2(x: jax.Array, *, relu: bool = False) -> jax.Array:
    """2x2 max pooling, stride 2 (odd trailing rows/columns dropped); gradients and ``relu`` as :func:`caffe_max_pool`."""
    return _max_pool(x, 2, 2, False, tuple(x.shape[1:3]), relu)

_CONV_DIMS = ("NHWC", "HWIO", "NHWC")


@functools.partial(jax.custom_vjp, nondiff_argnums=(2, 3))
def conv2d(x: jax.Array, kernel: jax.Array, stride: tuple[int, int], padding) -> jax.Array:
    """NHWC x HWIO convolution whose gradients stay fast inside ``lax.scan`` on CPU.

    Same maths as ``lax.conv_general_dilated`` (tests check the gradients agree).
    JAX's own transpose rules emit convolutions with swapped kernel dimensions;
    outside a loop XLA:CPU canonicalises them, but inside a while loop (our
    ``lax.scan`` over an epoch) it fell back to a generic emitter 40-70x slower
    (jax-ml/jax#12868). Here the backward pass is written as two canonical
    NHWC/HWIO convolutions with the operands transposed explicitly behind an
    ``optimization_barrier``, so XLA cannot fold the transposes back in.

    Args:
      x: ``Float[Array, "B H W I"]``.
      kernel: ``Float[Array, "KH KW I O"]``.
      stride: static ``(sh, sw)``.
      padding: static ``((lo_h, hi_h), (lo_w, hi_w))``.

    Returns:
      ``Float[Array, "B P Q O"]``.
    """
    return jax.lax.conv_general_dilated(x, kernel, stride, padding, dimension_numbers=_CONV_DIMS)


def _conv2d_fwd(x, kernel, stride, padding):
    return conv2d(x, kernel, stride, padding), (x, kernel)


def _conv2d_bwd(stride, padding, residuals, grad_out):
    x, kernel = residuals
    kh, kw = kernel.shape[:2]
    height, width = x.shape[1:3]
    out_h, out_w = grad_out.shape[1:3]
    (lo_h, hi_h), (lo_w, hi_w) = padding
    # d/dx: the output gradient, dilated by the stride, convolved with the
    # spatially flipped kernel with input/output channels swapped.
    flipped = jax.lax.optimization_barrier(jnp.flip(kernel, (0, 1)).transpose(0, 1, 3, 2))
    grad_x = jax.lax.conv_general_dilated(
        grad_out, flipped, (1, 1),
        ((kh - 1 - lo_h, height - 1 - (out_h - 1) * stride[0] + lo_h),
         (kw - 1 - lo_w, width - 1 - (out_w - 1) * stride[1] + lo_w)),
        lhs_dilation=stride, dimension_numbers=_CONV_DIMS)
    # d/dkernel: input channels as the batch, examples as the features, the
    # output gradient as a kernel dilated by the stride.
    x_t = jax.lax.optimization_barrier(x.transpose(3, 1, 2, 0))
    grad_t = jax.lax.optimization_barrier(grad_out.transpose(1, 2, 0, 3))
    grad_kernel = jax.lax.conv_general_dilated(
        x_t, grad_t, (1, 1), ((lo_h, hi_h), (lo_w, hi_w)), rhs_dilation=stride, dimension_numbers=_CONV_DIMS)
    return grad_x, grad_kernel[:, :kh, :kw, :].transpose(1, 2, 0, 3)


conv2d.defvjp(_conv2d_fwd, _conv2d_bwd)


def _same_padding(size: int, kernel: int, stride: int) -> tuple[int, int]:
    out = -(-size // stride)
    total = max((out - 1) * stride + kernel - size, 0)
    return (total // 2, total - total // 2)


class Conv(nn.Module):
    """A 2-D convolution layer (params ``kernel`` HWIO and ``bias``) on :func:`conv2d`."""

    features: int
    kernel_size: tuple[int, int]
    strides: tuple[int, int] = (1, 1)
    padding: Any = "SAME"  # "SAME", "VALID" or an int (symmetric)
    kernel_init: Any = nn.initializers.lecun_normal()
    bias_init: Any = nn.initializers.zeros
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x):
        kh, kw = self.kernel_size
        kernel = self.param("kernel", self.kernel_init, (kh, kw, x.shape[-1], self.features), jnp.float32)
        bias = self.param("bias", self.bias_init, (self.features,), jnp.float32)
        if self.padding == "SAME":
            pads = (_same_padding(x.shape[1], kh, self.strides[0]), _same_padding(x.shape[2], kw, self.strides[1]))
        elif self.padding == "VALID":
            pads = ((0, 0), (0, 0))
        else:
            pads = ((int(self.padding),) * 2, (int(self.padding),) * 2)
        y = conv2d(x.astype(self.dtype), kernel.astype(self.dtype), tuple(self.strides), pads)
        return y + bias.astype(self.dtype).reshape((1, 1, 1, -1))


def _gauss(std: float):
    return nn.initializers.normal(stddev=std)


class _GroupedConv(nn.Module):
    """Caffe ``group: 2``: two convolutions on the channel halves, concatenated."""

    features: int
    kernel: int
    padding: int
    bias: float
    dtype: Any

    @nn.compact
    def __call__(self, x):
        half = x.shape[-1] // 2
        outs = []
        for g, part in enumerate((x[..., :half], x[..., half:])):
            outs.append(
                Conv(
                    self.features // 2,
                    (self.kernel, self.kernel),
                    padding=self.padding,
                    kernel_init=_gauss(0.01),
                    bias_init=nn.initializers.constant(self.bias),
                    dtype=self.dtype,
                    name=f"g{g}",
                )(part)
            )
        return jnp.concatenate(outs, axis=-1)


class AlexNet(nn.Module):
    """Caffe reference AlexNet with a ``num_classes``-way fc8 (docs/METHOD.md, per-robot classifiers)."""

    num_classes: int = 3
    lrn: bool = True
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x, train: bool = False):
        # Caffe subtracts the mean image; centring [0, 1] inputs at 0.5 and scaling
        # back to the 0..255 range keeps the reference initialisation's scales.
        x = ((x - 0.5) * 255.0).astype(self.dtype)
        norm = local_response_norm if self.lrn else (lambda v: v)
        x = Conv(96, (11, 11), strides=(4, 4), padding="VALID", kernel_init=_gauss(0.01),
                    dtype=self.dtype, name="conv1")(x)
        x = caffe_max_pool(norm(nn.relu(x)))
        x = _GroupedConv(256, 5, 2, 1.0, self.dtype, name="conv2")(x)
        x = caffe_max_pool(norm(nn.relu(x)))
        x = nn.relu(Conv(384, (3, 3), padding=1, kernel_init=_gauss(0.01), dtype=self.dtype,
                            name="conv3")(x))
        x = nn.relu(_GroupedConv(384, 3, 1, 1.0, self.dtype, name="conv4")(x))
        x = caffe_max_pool(_GroupedConv(256, 3, 1, 1.0, self.dtype, name="conv5")(x), relu=True)
        x = x.reshape((x.shape[0], -1))
        x = nn.relu(nn.Dense(4096, kernel_init=_gauss(0.005), bias_init=nn.initializers.ones,
                             dtype=self.dtype, name="fc6")(x))
        x = nn.Dropout(0.5, deterministic=not train)(x)
        fc7 = nn.relu(nn.Dense(4096, kernel_init=_gauss(0.005), bias_init=nn.initializers.ones,
                               dtype=self.dtype, name="fc7")(x))
        x = nn.Dropout(0.5, deterministic=not train)(fc7)
        logits = nn.Dense(self.num_classes, kernel_init=_gauss(0.01), dtype=self.dtype, name="fc8")(x)
        # FC7 as the papers' "feature": the ReLU output (Caffe's relu7 is in place).
        return logits.astype(jnp.float32), fc7.astype(jnp.float32)


class SmallCNN(nn.Module):
    """A VGG-like CPU-sized CNN: ``[conv3x3-ReLU-pool2] * len(widths)``, fc, fc."""

    widths: tuple[int, ...]
    hidden: int
    num_classes: int = 3
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x, train: bool = False):
        del train  # no dropout: the small models are trained for few epochs.
        x = (x - 0.5).astype(self.dtype)
        for i, width in enumerate(self.widths):
            x = max_pool_2x2(Conv(width, (3, 3), padding="SAME", dtype=self.dtype, name=f"conv{i + 1}")(x), relu=True)
        x = x.reshape((x.shape[0], -1))
        features = nn.relu(nn.Dense(self.hidden, dtype=self.dtype, name="fc1")(x))
        logits = nn.Dense(self.num_classes, dtype=self.dtype, name="fc2")(features)
        return logits.astype(jnp.float32), features.astype(jnp.float32)


@dataclasses.dataclass(frozen=True)
class Model:
    """A classifier as two pure functions plus the config that rebuilds it.

    Attributes:
      config: the :class:`ModelConfig`.
      module: the Flax Linen module (an implementation detail).
      uses_dropout: whether ``apply(..., train=True)`` needs a ``key``.
    """

    config: ModelConfig
    module: nn.Module
    uses_dropout: bool

    @property
    def name(self) -> str:
        return self.config.name

    @property
    def image_size(self) -> tuple[int, int]:
        return self.config.image_size

    def init(self, key: jax.Array):
        """Returns the parameter pytree for ``key`` (float32 leaves)."""
        dummy = jnp.zeros((1, *self.config.image_size, 3), jnp.float32)
        return self.module.init({"params": key}, dummy, train=False)["params"]

    def apply(self, params, images: jax.Array, *, train: bool = False, key: jax.Array | None = None):
        """Runs the classifier.

        Args:
          params: from :meth:`init`.
          images: ``Float[Array, "B H W 3"]`` in [0, 1], ``(H, W) == image_size``.
          train: dropout on (needs ``key`` for AlexNet).
          key: PRNG key for dropout.

        Returns:
          ``(logits, aux)``: ``Float[Array, "B C"]`` and a dict with ``probs``
          ``Float[Array, "B C"]`` and ``features`` ``Float[Array, "B D"]``.
        """
        if not jnp.issubdtype(jnp.asarray(images).dtype, jnp.floating):
            raise ValueError(f"{self.name}: images must be floats in [0, 1], got dtype {jnp.asarray(images).dtype} "
                             "(uint8 images: divide by 255 first, as jaxtrail.augment and the data batches do)")
        if images.ndim != 4 or tuple(images.shape[1:]) != (*self.config.image_size, 3):
            raise ValueError(
                f"{self.name}: images must be [B, {self.config.image_size[0]}, "
                f"{self.config.image_size[1]}, 3], got {tuple(images.shape)}"
            )
        rngs = None
        if train and self.uses_dropout:
            if key is None:
                raise ValueError(f"{self.name}: apply(train=True) needs a dropout key")
            rngs = {"dropout": key}
        logits, features = self.module.apply({"params": params}, images, train=train, rngs=rngs)
        return logits, {"probs": jax.nn.softmax(logits, axis=-1), "features": features}

    @property
    def feature_dim(self) -> int:
        if self.name == "alexnet":
            return 4096
        return _SMALL_FAMILY[self.name][1]


def create(name: str = "tiny", num_classes: int = labels.NUM_CLASSES, image_size=(48, 48), *,
           dtype: str = "float32", lrn: bool = True) -> Model:
    """Builds a classifier by name (see the module docstring).

    Args:
      name: ``"alexnet"``, ``"small"`` or ``"tiny"``.
      num_classes: number of outputs (3).
      image_size: ``(H, W)``; AlexNet runs at the papers' 224x224 or Caffe's 227x227.
      dtype: compute dtype, "float32" or "bfloat16".
      lrn: AlexNet only; keep the local response normalisation (Caffe does).

    Returns:
      A :class:`Model`.
    """
    return from_config(ModelConfig(name, num_classes, as_image_size(image_size), dtype, lrn))


def from_config(config: ModelConfig) -> Model:
    """Builds the :class:`Model` a :class:`ModelConfig` describes."""
    dtype = jnp.dtype(config.dtype)
    if config.name == "alexnet":
        module = AlexNet(num_classes=config.num_classes, lrn=config.lrn, dtype=dtype)
        return Model(config, module, uses_dropout=True)
    widths, hidden = _SMALL_FAMILY[config.name]
    module = SmallCNN(widths=widths, hidden=hidden, num_classes=config.num_classes, dtype=dtype)
    return Model(config, module, uses_dropout=False)


def prepare_images(images: jax.Array, image_size) -> jax.Array:
    """Turns stored images into model input: float32 in [0, 1] at ``image_size``.

    Args:
      images: ``UInt8[Array, "B H W 3"]`` (0..255) or float in [0, 1].
      image_size: static ``(H', W')`` the model expects (an int: a square).

    Returns:
      ``Float[Array, "B H' W' 3"]``, bilinearly resized when the sizes differ
      (e.g. the papers rescale their frames to 224x224).
    """
    images = jnp.asarray(images)
    if images.ndim != 4 or images.shape[-1] != 3:
        raise ValueError(f"images must be [B, H, W, 3], got {tuple(images.shape)}")
    if jnp.issubdtype(images.dtype, jnp.integer):
        images = images.astype(jnp.float32) / 255.0
    else:
        images = images.astype(jnp.float32)
    size = as_image_size(image_size)
    if tuple(images.shape[1:3]) != size:
        images = jax.image.resize(images, (images.shape[0], *size, 3), "bilinear", antialias=False)
        images = jnp.clip(images, 0.0, 1.0)
    return images


def count_params(params) -> int:
    """Total number of scalar parameters in a pytree."""
    return int(sum(math.prod(leaf.shape) for leaf in jax.tree_util.tree_leaves(params)))


def weight_decay_mask(params) -> Any:
    """True for weight matrices/kernels, False for biases (Caffe's decay_mult 0 on biases)."""
    return jax.tree_util.tree_map_with_path(
        lambda path, leaf: getattr(path[-1], "key", "") != "bias", params
    )

