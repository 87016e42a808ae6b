"""Augmentation (SPEC section 2): the label-swapping mirror, affine warp, noise."""

import dataclasses

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtrail import augment, labels



def _images(seed, shape=(2, 12, 16, 3)):
    return jnp.asarray(np.random.default_rng(seed).random(shape), jnp.float32)


def test_mirror_twice_is_identity_and_swaps_labels_once():
    ground, aerial = _images(0), _images(1)
    label = jnp.array([labels.ML, labels.MR])
    g1, a1, l1 = augment.mirror_pair(ground, aerial, label)
    np.testing.assert_array_equal(l1, [labels.MR, labels.ML])
    np.testing.assert_array_equal(g1, ground[:, :, ::-1])
    np.testing.assert_array_equal(a1, aerial[:, :, ::-1])
    g2, a2, l2 = augment.mirror_pair(g1, a1, l1)
    np.testing.assert_array_equal(g2, ground)
    np.testing.assert_array_equal(a2, aerial)
    np.testing.assert_array_equal(l2, label)
    _, _, gs = augment.mirror_pair(ground[0], aerial[0], jnp.int32(labels.GS))
    assert int(gs) == labels.GS


def test_no_label_keeping_mirror_exists():
    fields = {f.name for f in dataclasses.fields(augment.AugmentConfig)}
    assert [f for f in fields if "mirror" in f] == ["mirror_prob"]
    cfg = augment.AugmentConfig(mirror_prob=1.0, affine=False, noise_variance=0.0)
    batch = {"ground": _images(2), "aerial": _images(3), "label": jnp.array([labels.ML, labels.GS])}
    out = augment.augment_batch(jax.random.key(0), batch, cfg)
    np.testing.assert_array_equal(out["label"], [labels.MR, labels.GS])
    np.testing.assert_array_equal(out["ground"], batch["ground"][:, :, ::-1])
    np.testing.assert_array_equal(out["aerial"], batch["aerial"][:, :, ::-1])


def test_random_mirror_flips_the_pair_together():
    ground = _images(4, (12, 16, 3))
    batch = {"ground": jnp.stack([ground] * 16), "aerial": jnp.stack([ground] * 16),
             "label": jnp.full((16,), labels.ML)}
    cfg = augment.AugmentConfig(mirror_prob=0.5, affine=False, noise_variance=0.0)
    out = augment.augment_batch(jax.random.key(1), batch, cfg)
    flipped = np.asarray(out["label"]) == labels.MR
    assert 0 < flipped.sum() < 16
    np.testing.assert_array_equal(out["ground"], out["aerial"])  # same coin for both views
    for i in range(16):
        expect = ground[:, ::-1] if flipped[i] else ground
        np.testing.assert_array_equal(out["ground"][i], expect)
    g, a, l = augment.random_mirror(jax.random.key(2), ground, ground, jnp.int32(0), prob=1.0)
    np.testing.assert_array_equal(g, ground[:, ::-1])
    assert int(l) == labels.MR


def test_warp_affine_matches_opencv():
    rng = np.random.default_rng(5)
    image = cv2.GaussianBlur(rng.random((20, 24, 3)).astype(np.float32), (5, 5), 1.5)
    matrix = augment.affine_matrix(12.0, 1.07, jnp.array([2.0, -1.5]), (20, 24))
    reference_matrix = cv2.getRotationMatrix2D((11.5, 9.5), 12.0, 1.07)
    reference_matrix[:, 2] += [2.0, -1.5]
    np.testing.assert_allclose(matrix, reference_matrix, atol=1e-5)
    expected = cv2.warpAffine(image, reference_matrix, (24, 20), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_REPLICATE)
    np.testing.assert_allclose(augment.warp_affine(jnp.asarray(image), matrix), expected, atol=1e-4)


def test_identity_affine_is_identity():
    image = _images(6)
    eye = augment.affine_matrix(0.0, 1.0, jnp.zeros(2), (12, 16))
    np.testing.assert_allclose(augment.warp_affine(image, eye), image, atol=1e-6)


def test_affine_and_noise_keep_shape_and_range():
    image = _images(7)
    warped = augment.random_affine(jax.random.key(3), image)
    noisy = augment.gaussian_noise(jax.random.key(4), image)
    for out in (warped, noisy):
        assert out.shape == image.shape and out.dtype == jnp.float32
        assert float(out.min()) >= 0.0 and float(out.max()) <= 1.0
    assert not np.allclose(warped, image)
    gray = jnp.full((64, 64, 3), 0.5, jnp.float32)
    noise = np.asarray(augment.gaussian_noise(jax.random.key(5), gray)) - 0.5
    assert abs(noise.var() - 0.01) < 0.001 and abs(noise.mean()) < 0.005


def test_sample_affine_stays_in_range():
    keys = jax.random.split(jax.random.key(8), 200)
    mats = jax.vmap(lambda k: augment.sample_affine(k, (40, 40)))(keys)
    linear = np.asarray(mats[:, :, :2])
    scale = np.sqrt(np.abs(np.linalg.det(linear)))
    angle = np.degrees(np.arctan2(linear[:, 0, 1], linear[:, 0, 0]))
    assert scale.min() >= 0.9 - 1e-5 and scale.max() <= 1.1 + 1e-5
    assert np.abs(angle).max() <= 15.0 + 1e-3 and np.abs(angle).max() > 10.0
    # The centre moves by the translation alone: at most 10% of the size.
    centre = mats[:, :, :2] @ jnp.array([19.5, 19.5]) + mats[:, :, 2] - 19.5
    assert float(jnp.abs(centre).max()) <= 4.0 + 1e-4


def test_augment_batch_is_keyed_jittable_and_deterministic():
    batch = {"image": _images(9, (4, 12, 16, 3)), "label": jnp.array([0, 1, 2, 0]),
             "location": jnp.arange(4)}
    run = jax.jit(lambda key, b: augment.augment_batch(key, b, augment.AugmentConfig()))
    out1, out2 = run(jax.random.key(0), batch), run(jax.random.key(0), batch)
    other = run(jax.random.key(1), batch)
    for name in batch:
        assert out1[name].shape == batch[name].shape and out1[name].dtype == batch[name].dtype
        np.testing.assert_array_equal(out1[name], out2[name])
    np.testing.assert_array_equal(out1["location"], batch["location"])
    assert not np.array_equal(out1["image"], other["image"])
    assert float(out1["image"].min()) >= 0.0 and float(out1["image"].max()) <= 1.0


@pytest.mark.parametrize("field,value", [("mirror_prob", 1.5), ("max_scale", 1.0), ("noise_variance", -1.0)])
def test_bad_config_raises(field, value):
    with pytest.raises(ValueError, match=field):
        augment.AugmentConfig(**{field: value})


def test_batch_without_images_raises():
    with pytest.raises(ValueError, match="image keys"):
        augment.augment_batch(jax.random.key(0), {"label": jnp.zeros(2, jnp.int32)})
