"""The papers' policies in the loop: one table of rows (ground, aerial, always, gated, a grid) in one call."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtrail import drive, fusion, models, world
from jaxtrail.drive import policies, robot
from jaxtrail.fusion import calibrate

#: Compile- or render-bound: in the whole suite, not in the fast tier (pytest -m "not slow").
pytestmark = pytest.mark.slow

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
    # Jitted: op by op, every operation of a fit is a compile of its own.
    fitted = jax.jit(head.fit)(jax.random.key(0), (probs, probs[::-1]), jnp.asarray(labels))
    svm = fusion.make("svm")
    svm_fitted = jax.jit(svm.fit)(jax.random.key(0), (probs, probs[::-1]), jnp.asarray(labels))
    slope = float(calibrate.fit_slope(jax.jit(svm.predict)(svm_fitted, (probs, probs[::-1])), labels))
    combos = [policies.Combo("softmax_decision", head, "decision", fitted),
              policies.Combo("svm_decision", svm, "decision", svm_fitted, slope)]
    policy = policies.make_policy(ground, aerial, combos)
    rows = [policies.row(policies.GATED, 0, 0.0, LAT, "decision"), policies.row(policies.GATED, 0, 1.0, LAT, "decision"),
            policies.row(policies.GATED, 0, 0.6, LAT, "decision"), policies.row(policies.AERIAL, 0, 0.0, LAT, "decision"),
            policies.row(policies.GATED, 1, 1.0, LAT, "decision")]
    table = policies.policy_params(g_params, a_params, combos, policies.stack_rows(rows))
    params = ENV.params(drive.course("straight100"), jax.random.key(0), max_steps_in_episode=8)
    out = jax.device_get(drive.run_episodes(jax.random.key(4), ENV, params, policy, 2, table,
                                            row_axes=policies.ROW_AXES))
    return {"out": out, "ground": (ground, g_params), "aerial": (aerial, a_params), "combos": combos,
            "head": (head, fitted), "svm": (svm, svm_fitted, slope), "params": params, "policy": policy,
            "table": table}


def test_thresholds_zero_and_one_are_ground_alone_and_always_fused(setup):
    out = setup["out"]
    fused = np.asarray(out.fused)  # [R, E, T]
    assert out.position.shape[:2] == (5, 2)
    assert not fused[0].any() and fused[1].all() and not fused[3].any()
    np.testing.assert_allclose(out.latency_s[0], 0.01, atol=1e-7)  # l_g
    np.testing.assert_allclose(out.latency_s[1], 0.51, atol=1e-6)  # l_g + l_extra
    np.testing.assert_allclose(out.latency_s[3], 0.02, atol=1e-7)  # the aerial robot alone
    partial = fused[2]
    np.testing.assert_allclose(out.latency_s[2], np.where(partial, 0.51, 0.01), atol=1e-6)


def test_each_decision_is_the_networks_and_heads_on_what_was_seen(setup):
    """Decision 0 of each row, from the reset's images: ground probabilities alone, the head's
    class probabilities when fused (SOFTMAX's own, the SVM's calibrated with its slope), the
    aerial probabilities for the aerial row; a fused row steers by command(those probabilities)."""
    key = jax.random.split(jax.random.key(4), 2)[0]
    (g_model, g_params), (a_model, a_params) = setup["ground"], setup["aerial"]
    head, fitted = setup["head"]
    svm, svm_fitted, slope = setup["svm"]

    @jax.jit  # the reference, computed apart from the episodes' program (one compile, not one per operation)
    def reference(key, params):
        obs, start = ENV.reset_env(jax.random.split(key)[0], params)
        p_g = g_model.apply(g_params, models.prepare_images(obs.ground[None], 16))[1]["probs"][0]
        p_a = a_model.apply(a_params, models.prepare_images(obs.aerial[None], 16))[1]["probs"][0]
        fused = head.predict_proba(fitted, (p_g[None], p_a[None]))[0]
        svm_scores = svm.predict(svm_fitted, (p_g[None], p_a[None]))
        return start, p_g, p_a, fused, svm_scores, calibrate.calibrated_proba(svm_scores, slope)[0]

    start, p_g, p_a, fused, svm_scores, svm_probs = reference(key, setup["params"])
    assert int(jnp.argmax(svm_probs)) == int(svm.predict_labels(svm_fitted, (p_g[None], p_a[None]))[0])
    assert 0.0 < float(jnp.max(svm_probs)) < 1.0  # a confidence, not a one-hot class
    out = setup["out"]
    probs = out.probs[:, 0, 0]
    # Two compiled programs (the episodes' and the reference) round the render and the CNNs
    # apart: a few 1e-6 in the probabilities (a wrong image or network is off by far more).
    np.testing.assert_allclose(probs[0], p_g, atol=3e-5)
    np.testing.assert_allclose(probs[1], fused, atol=3e-5)
    np.testing.assert_allclose(probs[3], p_a, atol=3e-5)
    expect = fused if float(jnp.max(p_g)) < 0.6 else p_g
    np.testing.assert_allclose(probs[2], expect, atol=3e-5)
    np.testing.assert_allclose(probs[4], svm_probs, atol=3e-5)
    # Steering: the fused rows' first metre is the controller's command of the head's probabilities.
    controller = setup["params"].controller

    @jax.jit
    def first_metre(p, latency_s):
        speed, yaw_rate = robot.command(p, controller)
        return robot.advance(start.robot, speed, yaw_rate, latency_s, robot.own_seconds(speed, controller.max_cycle_s))[0]

    for r, p in ((1, fused), (4, svm_probs)):
        moved = first_metre(p, out.latency_s[r, 0, 0])
        np.testing.assert_allclose(out.position[r, 0, 0], np.asarray(moved.position), atol=1e-4)
        assert float(out.yaw[r, 0, 0]) == pytest.approx(float(moved.yaw), abs=1e-5)


def test_a_head_that_gives_scores_needs_its_slope(setup):
    svm, svm_fitted, _ = setup["svm"]
    with pytest.raises(ValueError, match=r"\['svm_decision'\] give scores, not probabilities"):
        policies.make_policy(setup["ground"][0], setup["aerial"][0],
                             [policies.Combo("svm_decision", svm, "decision", svm_fitted)])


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


def test_equal_policies_are_one_object_so_a_second_call_compiles_nothing(setup):
    """``run_episodes`` takes the policy as a static argument: a policy rebuilt from equal
    networks and heads (as every ``jaxtrail drive`` call and stage rebuilds it) must be the
    same object, or the episodes trace and compile again."""
    (ground, _), (aerial, _) = setup["ground"], setup["aerial"]
    fresh_ground = models.create("tiny", image_size=16)
    combos = [c._replace(head=fusion.make(c.name.split("_")[0])) for c in setup["combos"]]
    assert policies.make_policy(fresh_ground, aerial, combos) is setup["policy"]
    assert fusion.make("svm") is fusion.make("svm") and fusion.make("dnn") is fusion.make("dnn")
    assert drive.oracle(15.0, 0.1) is drive.oracle(15, 0.1) and drive.always(1, 0.0) is drive.always(1)
    assert policies.make_policy(ground, aerial, combos[:1]) is not setup["policy"]

    from jaxtrail.drive import episodes
    before = episodes._episodes._cache_size()
    again = jax.device_get(drive.run_episodes(jax.random.key(4), ENV, setup["params"],
                                              policies.make_policy(fresh_ground, aerial, combos), 2, setup["table"],
                                              row_axes=policies.ROW_AXES))
    assert episodes._episodes._cache_size() == before
    np.testing.assert_array_equal(again.position, setup["out"].position)
