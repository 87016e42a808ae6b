import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from jaxtrail import labels
from jaxtrail.labels import GS, ML, MR, label_from_angle, mirror_label


@pytest.mark.parametrize(
    "alpha, expected",
    [(0.0, GS), (15.0, GS), (-15.0, GS), (15.0001, MR), (-15.0001, ML), (89.9, MR), (90.0, MR),
     (-90.0, ML), (120.0, MR), (-120.0, ML), (180.0, MR), (-180.0, MR), (360.0 + 10.0, GS)],
)
def test_boundary_rule(alpha, expected):
    assert int(label_from_angle(np.float32(alpha))) == expected
    assert int(label_from_angle(jnp.float32(alpha))) == expected


def test_custom_beta_and_array_types():
    alpha = np.array([-10.0, -5.0, 5.0, 10.0])
    np.testing.assert_array_equal(label_from_angle(alpha, beta_deg=5.0), [ML, GS, GS, MR])
    out = label_from_angle(jnp.asarray(alpha))
    assert isinstance(out, jnp.ndarray) and out.dtype == jnp.int32
    assert isinstance(label_from_angle(alpha), np.ndarray)


def test_mirror_swaps_left_and_right():
    np.testing.assert_array_equal(mirror_label(np.array([ML, GS, MR])), [MR, GS, ML])
    np.testing.assert_array_equal(mirror_label(jnp.array([ML, GS, MR])), [MR, GS, ML])


@given(st.floats(-179.0, 179.0, allow_nan=False))
def test_mirrored_angle_gives_mirrored_label(alpha):
    assert int(label_from_angle(-alpha)) == int(mirror_label(label_from_angle(alpha)))
    assert int(mirror_label(mirror_label(label_from_angle(alpha)))) == int(label_from_angle(alpha))


def test_check_labels_names_the_bad_value():
    with pytest.raises(ValueError, match="label 3 is outside"):
        labels.check_labels(np.array([0, 1, 3]), where="labels.csv")


def test_one_float_step_past_beta_is_not_go_straight():
    for xp in (np, jnp):
        above = np.nextafter(np.float32(15.0), np.float32(90.0))
        below = np.nextafter(np.float32(-15.0), np.float32(-90.0))
        got = labels.label_from_angle(xp.asarray([below, -15.0, 15.0, above], xp.float32))
        np.testing.assert_array_equal(np.asarray(got), [labels.ML, labels.GS, labels.GS, labels.MR])
    np.testing.assert_array_equal(labels.wrap_degrees(np.array([190.0, -190.0, -180.0, 180.0], np.float32)),
                                  [-170.0, 170.0, 180.0, 180.0])
