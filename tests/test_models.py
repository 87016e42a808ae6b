"""The per-robot classifiers: Caffe parameter counts, shapes, pure-function behaviour."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtrail import models


# The Caffe reference AlexNet (bvlc_reference_caffenet / the papers' model) with a
# 3-way fc8, written down independently of jaxtrail.models as Caffe's own blob
# shapes: a convolution's weight blob is (out, in / group, kh, kw), an inner
# product's (out, in), every layer has one bias per output.
CAFFE_ALEXNET_BLOBS = {
    "conv1": (96, 3, 11, 11),
    "conv2": (256, 48, 5, 5),  # group 2: each half sees 96 / 2 = 48 channels
    "conv3": (384, 256, 3, 3),
    "conv4": (384, 192, 3, 3),  # group 2
    "conv5": (256, 192, 3, 3),  # group 2
    "fc6": (4096, 9216),  # 6 * 6 * 256 after pool5
    "fc7": (4096, 4096),
    "fc8": (3, 4096),
}
CAFFE_GROUPS = {"conv1": 1, "conv2": 2, "conv3": 1, "conv4": 2, "conv5": 2}
# The known total for this table (with fc8 = 1000 it is the published 60,965,224).
CAFFE_ALEXNET_PARAMS = 56_880_515


def caffe_blobs(params):
    """The model's parameter tree as Caffe blobs: ``{layer: (weight shape, bias shape, groups)}``.

    A grouped convolution is stored as one sub-tree per group (``g0``, ``g1``) of
    HWIO kernels; Caffe stacks the groups along the output axis of one
    (out, in / group, kh, kw) blob. Dense kernels are (in, out), Caffe's (out, in).
    """
    blobs = {}
    for name, layer in params.items():
        if name.startswith("conv"):
            parts = [layer[g] for g in sorted(layer)] if "kernel" not in layer else [layer]
            for part in parts:
                assert set(part) == {"kernel", "bias"}, (name, set(part))
            shapes = {(p["kernel"].shape, p["bias"].shape) for p in parts}
            assert len(shapes) == 1, (name, shapes)  # groups are equal halves
            (kh, kw, cin, cout), (bias,) = shapes.pop()
            assert bias == cout, name
            blobs[name] = ((cout * len(parts), cin, kh, kw), (bias * len(parts),), len(parts))
        else:
            assert set(layer) == {"kernel", "bias"}, (name, set(layer))
            fan_in, out = layer["kernel"].shape
            blobs[name] = ((out, fan_in), layer["bias"].shape, 1)
    return blobs


def caffe_layer_params(shape):
    """Weights plus one bias per output of a Caffe blob shape."""
    return int(np.prod(shape)) + shape[0]


@pytest.mark.parametrize("size", [227, 224])
def test_alexnet_parameter_tree_matches_caffe_layer_by_layer(size):
    model = models.create("alexnet", image_size=(size, size))
    params = jax.eval_shape(model.init, jax.random.key(0))  # the tree init builds, unallocated
    assert all(leaf.dtype == jnp.float32 for leaf in jax.tree_util.tree_leaves(params))
    blobs = caffe_blobs(params)
    assert list(blobs) == list(CAFFE_ALEXNET_BLOBS)  # no missing, extra or renamed layer
    for name, (weight, bias, groups) in blobs.items():
        assert weight == CAFFE_ALEXNET_BLOBS[name], name
        assert bias == (CAFFE_ALEXNET_BLOBS[name][0],), name
        assert groups == CAFFE_GROUPS.get(name, 1), name
        assert models.count_params(params[name]) == caffe_layer_params(CAFFE_ALEXNET_BLOBS[name]), name
    assert models.count_params(params) == CAFFE_ALEXNET_PARAMS
    logits, aux = jax.eval_shape(
        lambda p, x, k: model.apply(p, x, train=True, key=k), params,
        jax.ShapeDtypeStruct((2, size, size, 3), jnp.float32), jax.random.key(1))
    assert logits.shape == (2, 3) and aux["probs"].shape == (2, 3)
    assert aux["features"].shape == (2, 4096) and model.feature_dim == 4096


# Known totals: the published ImageNet CaffeNet/AlexNet count, and 3 classes less one fc8 row.
@pytest.mark.parametrize("num_classes,total", [(1000, 60_965_224), (2, 56_876_418)])
def test_alexnet_num_classes_changes_only_fc8(num_classes, total):
    params = jax.eval_shape(models.create("alexnet", num_classes, image_size=(227, 227)).init,
                            jax.random.key(0))
    blobs = caffe_blobs(params)
    assert blobs["fc8"][:2] == ((num_classes, 4096), (num_classes,))
    for name in CAFFE_ALEXNET_BLOBS:
        if name != "fc8":
            assert blobs[name][0] == CAFFE_ALEXNET_BLOBS[name], name
    assert models.count_params(params) == total


def test_caffe_pooling_rounds_up():
    for n, expect in [(55, 27), (54, 27), (27, 13), (26, 13), (13, 6)]:
        out = models.caffe_max_pool(jnp.zeros((1, n, n, 1)))
        assert out.shape[1:3] == (expect, expect), n
    x = jnp.arange(16.0).reshape((1, 4, 4, 1))
    np.testing.assert_array_equal(models.caffe_max_pool(x)[0, :, :, 0], [[10, 11], [14, 15]])


def test_lrn_matches_the_caffe_formula():
    x = np.random.default_rng(0).normal(size=(1, 2, 3, 7)).astype(np.float32) * 30
    out = np.asarray(models.local_response_norm(jnp.asarray(x)))
    expect = np.empty_like(x)
    for c in range(7):
        window = x[..., max(0, c - 2): c + 3]
        expect[..., c] = x[..., c] / (1 + 1e-4 / 5 * (window ** 2).sum(-1)) ** 0.75
    np.testing.assert_allclose(out, expect, rtol=1e-5)


@pytest.mark.parametrize("name,dim", [("tiny", 128), ("small", 256)])
def test_small_models_shapes(name, dim):
    model = models.create(name, image_size=(16, 16))
    params = jax.eval_shape(model.init, jax.random.key(0))
    logits, aux = jax.eval_shape(model.apply, params, jax.ShapeDtypeStruct((3, 16, 16, 3), jnp.float32))
    assert logits.shape == (3, 3) and aux["probs"].shape == (3, 3)
    assert aux["features"].shape == (3, dim) and model.feature_dim == dim


def test_pure_under_jit_vmap_and_grad():
    model = models.create("tiny", image_size=(16, 16))
    images = jnp.asarray(np.random.default_rng(1).random((3, 16, 16, 3)), jnp.float32)

    @jax.jit
    def run(keys):
        stacked = jax.vmap(model.init)(keys)
        logits, aux = jax.vmap(lambda p: model.apply(p, images))(stacked)
        grads = jax.grad(lambda p: model.apply(p, images)[0].sum())(jax.tree_util.tree_map(lambda x: x[0], stacked))
        return stacked, logits, aux, grads

    stacked, logits, aux, grads = run(jax.random.split(jax.random.key(2), 2))
    assert logits.shape == (2, 3, 3) and aux["features"].shape == (2, 3, 128)
    np.testing.assert_allclose(aux["probs"].sum(-1), 1.0, rtol=1e-5)
    np.testing.assert_allclose(aux["probs"], jax.nn.softmax(logits), rtol=1e-5)
    assert jax.tree_util.tree_structure(grads) == jax.tree_util.tree_structure(stacked)
    again, _, _, _ = run(jax.random.split(jax.random.key(2), 2))
    np.testing.assert_array_equal(again["fc2"]["kernel"], stacked["fc2"]["kernel"])
    assert not np.array_equal(stacked["fc2"]["kernel"][0], stacked["fc2"]["kernel"][1])


def test_alexnet_dropout_needs_a_key():
    model = models.create("alexnet", image_size=(67, 67))
    params = jax.eval_shape(model.init, jax.random.key(0))
    with pytest.raises(ValueError, match="dropout key"):
        jax.eval_shape(lambda p, x: model.apply(p, x, train=True), params,
                       jax.ShapeDtypeStruct((1, 67, 67, 3), jnp.float32))


def test_weight_decay_mask_skips_biases():
    params = jax.eval_shape(models.create("tiny", image_size=(16, 16)).init, jax.random.key(0))
    mask = models.weight_decay_mask(params)
    assert mask["conv1"]["kernel"] and not mask["conv1"]["bias"]


def test_prepare_images_scales_and_resizes():
    images = jnp.full((2, 20, 30, 3), 255, jnp.uint8)
    out = models.prepare_images(images, (16, 16))
    assert out.shape == (2, 16, 16, 3) and out.dtype == jnp.float32
    np.testing.assert_allclose(out, 1.0, rtol=1e-6)


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="resnet"):
        models.create("resnet")
    with pytest.raises(ValueError, match="too small"):
        models.create("alexnet", image_size=(32, 32))
    model = models.create("tiny", image_size=(16, 16))
    params = jax.eval_shape(model.init, jax.random.key(0))
    with pytest.raises(ValueError, match="images must be"):
        jax.eval_shape(model.apply, params, jax.ShapeDtypeStruct((1, 8, 8, 3), jnp.float32))


def test_config_round_trip():
    cfg = models.ModelConfig("small", image_size=(32, 40))
    assert models.ModelConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="unknown fields"):
        models.ModelConfig.from_dict({**cfg.to_dict(), "depth": 3})


@pytest.mark.parametrize("size,k,stride,pad", [(9, 3, 1, 1), (23, 11, 4, 0), (10, 3, 2, 1)])
def test_conv2d_gradients_match_lax(size, k, stride, pad):
    x = jax.random.normal(jax.random.key(0), (2, size, size, 3))
    w = jax.random.normal(jax.random.key(1), (k, k, 3, 4))
    pads = ((pad, pad), (pad, pad))

    def loss(conv):
        return jax.jit(jax.grad(lambda x, w: jnp.sum(conv(x, w) ** 2), argnums=(0, 1)))(x, w)

    ours = loss(lambda x, w: models.conv2d(x, w, (stride, stride), pads))
    ref = loss(lambda x, w: jax.lax.conv_general_dilated(x, w, (stride, stride), pads,
                                                         dimension_numbers=("NHWC", "HWIO", "NHWC")))
    for a, b in zip(ours, ref):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-3)


def test_pooling_gradients_match_reduce_window():
    x = jax.random.normal(jax.random.key(2), (1, 7, 7, 2))
    ours = jax.grad(lambda x: jnp.sum(models.caffe_max_pool(x) ** 2))(x)
    ref = jax.grad(lambda x: jnp.sum(jax.lax.reduce_window(
        jnp.pad(x, ((0, 0), (0, 0), (0, 0), (0, 0))), -jnp.inf, jax.lax.max, (1, 3, 3, 1), (1, 2, 2, 1),
        "VALID") ** 2))(x)
    np.testing.assert_allclose(ours, ref, rtol=1e-6)
    y = jax.random.normal(jax.random.key(3), (1, 6, 6, 2))
    np.testing.assert_allclose(
        jax.grad(lambda y: jnp.sum(models.max_pool_2x2(y) ** 2))(y),
        jax.grad(lambda y: jnp.sum(jax.lax.reduce_window(y, -jnp.inf, jax.lax.max, (1, 2, 2, 1), (1, 2, 2, 1),
                                                         "VALID") ** 2))(y), rtol=1e-6)


def _pool_reference(x, window, stride, ceil):
    """Max pooling by reduce_window, padded with -inf as Caffe's ceil rounding (or cropped: floor)."""
    pads = []
    for n in x.shape[1:3]:
        out = (-(-(n - window) // stride) if ceil else (n - window) // stride) + 1
        pads.append((0, (out - 1) * stride + window - n))
    if not ceil:
        x = x[:, : x.shape[1] + pads[0][1], : x.shape[2] + pads[1][1]]
        pads = [(0, 0), (0, 0)]
    return jax.lax.reduce_window(x, -jnp.inf, jax.lax.max, (1, window, window, 1), (1, stride, stride, 1),
                                 ((0, 0), *pads, (0, 0)))


@pytest.mark.parametrize("size", [5, 8, 13])
@pytest.mark.parametrize("pool,window,stride,ceil", [(models.caffe_max_pool, 3, 2, True),
                                                     (models.max_pool_2x2, 2, 2, False)])
def test_pooling_values_and_gradients_at_odd_and_even_sizes(size, pool, window, stride, ceil):
    x = jax.random.normal(jax.random.key(size), (2, size, size + 1, 3))
    weights = jax.random.normal(jax.random.key(99), pool(x).shape)
    np.testing.assert_array_equal(pool(x), _pool_reference(x, window, stride, ceil))
    ours = jax.jit(jax.grad(lambda x: jnp.sum(pool(x) * weights)))(x)
    ref = jax.grad(lambda x: jnp.sum(_pool_reference(x, window, stride, ceil) * weights))(x)
    np.testing.assert_allclose(ours, ref, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("pool", [models.caffe_max_pool, models.max_pool_2x2])
def test_pooling_with_relu_is_relu_then_pooling(pool):
    x = jax.random.normal(jax.random.key(6), (2, 9, 8, 3)).at[0, :4, :4].set(-1.0)  # some windows all negative
    weights = jax.random.normal(jax.random.key(7), pool(x).shape)
    np.testing.assert_array_equal(pool(x, relu=True), pool(jax.nn.relu(x)))
    ours = jax.jit(jax.grad(lambda x: jnp.sum(pool(x, relu=True) * weights)))(x)
    ref = jax.grad(lambda x: jnp.sum(pool(jax.nn.relu(x)) * weights))(x)
    np.testing.assert_allclose(ours, ref, rtol=1e-6)
    assert np.all(np.asarray(ours)[0, :4, :4] == 0)


def test_pooling_ties_send_the_gradient_to_the_first_maximum():
    x = jnp.zeros((1, 4, 4, 1))  # every window ties
    grad = np.asarray(jax.grad(lambda x: jnp.sum(models.max_pool_2x2(x)))(x))[0, :, :, 0]
    np.testing.assert_array_equal(grad, [[1, 0, 1, 0], [0, 0, 0, 0], [1, 0, 1, 0], [0, 0, 0, 0]])
    grad = np.asarray(jax.grad(lambda x: jnp.sum(models.caffe_max_pool(x)))(jnp.zeros((1, 5, 5, 1))))[0, :, :, 0]
    np.testing.assert_array_equal(grad, [[1, 0, 1, 0, 0], [0] * 5, [1, 0, 1, 0, 0], [0] * 5, [0] * 5])
    assert grad.sum() == 4  # one unit per output window, none lost


def test_lrn_gradient_matches_autodiff_of_the_formula():
    x = jax.random.normal(jax.random.key(4), (2, 3, 3, 11)) * 40.0
    g = jax.random.normal(jax.random.key(5), x.shape)

    def formula(x):
        squared = jnp.pad(jnp.square(x), ((0, 0), (0, 0), (0, 0), (2, 2)))
        window = sum(squared[..., i : i + x.shape[-1]] for i in range(5))
        return x / (1.0 + 1e-4 / 5 * window) ** 0.75

    np.testing.assert_allclose(models.local_response_norm(x), formula(x), rtol=1e-5)
    ours = jax.jit(jax.grad(lambda x: jnp.sum(models.local_response_norm(x) * g)))(x)
    ref = jax.grad(lambda x: jnp.sum(formula(x) * g))(x)
    np.testing.assert_allclose(ours, ref, rtol=1e-4, atol=1e-5)


@pytest.mark.slow
def test_image_sizes_and_dtypes_at_the_boundary():
    from jaxtrail import world

    assert models.create("tiny", image_size=48).config.image_size == (48, 48)
    assert models.create("tiny", image_size=[40, 56]).config.image_size == (40, 56)
    assert world.WorldConfig(image_size=32).image_size == (32, 32)
    assert world.WorldConfig(yaw_offsets_deg=[-30, 0, 30]).yaw_offsets_deg == (-30, 0, 30)
    for bad in ((48,), 0, "48", (48, 0), True):
        with pytest.raises(ValueError, match="image_size"):
            models.create("tiny", image_size=bad)
    model = models.create("tiny", image_size=48)
    params = model.init(jax.random.key(0))
    with pytest.raises(ValueError, match="floats in \\[0, 1\\], got dtype uint8"):
        model.apply(params, np.zeros((1, 48, 48, 3), np.uint8))
    assert models.prepare_images(np.zeros((1, 40, 40, 3), np.uint8), 48).shape == (1, 48, 48, 3)
