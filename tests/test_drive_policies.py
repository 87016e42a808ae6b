"""The papers' policies in the loop: one table of rows (ground, aerial, always, gated, a grid) in one call."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtrail import drive, fusion, models, world
from jaxtrail.drive import policies

WORLD = world.WorldConfig(image_size=(16, 16))
ENV = drive.TrailEnv(WORLD, render=True, flat=True)
LAT = policies.Latencies(ground=0.01, aerial=0.02, extra={"decision": 0.5, "feature": 0.7}, profile="test")


@pytest.fixture(scope="module")
def setup():
    ground = models.create("tiny", image_size=16)
    aerial = models.create("tiny", image_size=16)
    g_params, a_params = ground.init(jax.random.key(1)), aerial.init(jax.random.key(2))
    rng = np.random.default_rng(0)
    labels = rng.integers(0, 3, 60)
    probs = np.eye(3, dtype=np.float32)[labels] * 0.6 + 0.4 * rng.dirichlet(np.ones(3), 60).astype(np.float32)
    head = fusion.make("softmax")
    fitted = head.fit(jax.random.key(0), (probs, probs[::-1]), jnp.asarray(labels))
    combos = [policies.Combo("softmax_decision", head, "decision", fitted)]
    policy = policies.make_policy(ground, aerial, combos)
    rows = [policies.row(policies.GATED, 0, 0.0, LAT, "decision"), policies.row(policies.GATED, 0, 1.0, LAT, "decision"),
            policies.row(policies.GATED, 0, 0.6, LAT, "decision"), policies.row(policies.AERIAL, 0, 0.0, LAT, "decision")]
    table = policies.PolicyParams(g_params, a_params, (fitted,), policies.stack_rows(rows))
    params = ENV.params(drive.course("straight100"), jax.random.key(0), max_steps_in_episode=8)
    out = jax.device_get(drive.run_episodes(jax.random.key(4), ENV, params, policy, 2, table,
                                            row_axes=policies.ROW_AXES))
    return {"out": out, "ground": (ground, g_params), "aerial": (aerial, a_params), "combos": combos,
            "head": (head, fitted), "params": params, "policy": policy, "table": table}


def test_thresholds_zero_and_one_are_ground_alone_and_always_fused(setup):
    out = setup["out"]
    fused = np.asarray(out.fused)  # [R, E, T]
    assert out.position.shape[:2] == (4, 2)
    assert not fused[0].any() and fused[1].all() and not fused[3].any()
    np.testing.assert_allclose(out.latency_s[0], 0.01, atol=1e-7)  # l_g
    np.testing.assert_allclose(out.latency_s[1], 0.51, atol=1e-6)  # l_g + l_extra
    np.testing.assert_allclose(out.latency_s[3], 0.02, atol=1e-7)  # the aerial robot alone
    partial = fused[2]
    np.testing.assert_allclose(out.latency_s[2], np.where(partial, 0.51, 0.01), atol=1e-6)


def test_each_decision_is_the_networks_and_heads_on_what_was_seen(setup):
    """Decision 0 of each row, from the reset's images: ground probabilities alone, the head's
    one-hot class when fused, the aerial probabilities for the aerial row."""
    key = jax.random.split(jax.random.key(4), 2)[0]
    obs, _ = ENV.reset_env(jax.random.split(key)[0], setup["params"])
    (g_model, g_params), (a_model, a_params) = setup["ground"], setup["aerial"]
    p_g = g_model.apply(g_params, models.prepare_images(obs.ground[None], 16))[1]["probs"][0]
    p_a = a_model.apply(a_params, models.prepare_images(obs.aerial[None], 16))[1]["probs"][0]
    head, fitted = setup["head"]
    fused = jax.nn.one_hot(head.predict_labels(fitted, (p_g[None], p_a[None]))[0], 3)
    probs = setup["out"].probs[:, 0, 0]
    np.testing.assert_allclose(probs[0], p_g, atol=1e-5)
    np.testing.assert_allclose(probs[1], fused, atol=1e-6)
    np.testing.assert_allclose(probs[3], p_a, atol=1e-5)
    expect = fused if float(jnp.max(p_g)) < 0.6 else p_g
    np.testing.assert_allclose(probs[2], expect, atol=1e-5)


def test_latency_profiles():
    papers = policies.latencies("papers")
    assert papers.ground == 0.18 and papers.extra["decision"] == pytest.approx(1.74)
    assert papers.aerial > papers.ground
    summary = {"kinds": {"decision": {"l_g": 0.001, "l_extra": 0.004, "link": {"bandwidth_bps": 1e6,
                                                                               "round_trip_s": 0.01,
                                                                               "value_bytes": 4}},
                         "feature": {"l_g": 0.001, "l_extra": 0.009}}}
    measured = policies.latencies("measured", summary)
    assert measured.extra == {"decision": 0.004, "feature": 0.009}
    assert measured.aerial == pytest.approx(0.001 + 8 * 12 / 1e6 + 0.01)  # l_g + three values over the link
    with pytest.raises(ValueError, match="latency profile"):
        policies.latencies("fast")
    with pytest.raises(ValueError, match="no 'kinds'"):
        policies.latencies("measured", {})
