"""The SOFTMAX head (multinomial logistic regression by Newton or L-BFGS) against scikit-learn,
against each other, seeds, views."""


import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from sklearn.linear_model import LogisticRegression

from jaxtrail import fusion
from jaxtrail.fusion import dnn, softmax
from helpers import decision_data

SMALL = dnn.DNNConfig(transform_units=8, fusion_units=8, max_epochs=25, batch_size=32)

softmax_fit = jax.jit(softmax.fit_with_info, static_argnames="solver")


@pytest.mark.parametrize("solver", ["newton", "lbfgs"])
def test_softmax_agrees_with_sklearn_multinomial(solver):
    train, labels = decision_data(0, 300)
    test, _ = decision_data(1, 300)
    l2 = 1e-3
    params, info = softmax_fit(jax.random.key(0), train, labels, softmax.default_hparams()._replace(l2=l2),
                               solver=solver)
    assert float(info.grad_norm) < 1e-4
    # scikit-learn minimises C * sum CE + |W|^2 / 2, i.e. mean CE + |W|^2 / (2 C n).
    reference = LogisticRegression(C=1.0 / (l2 * 300), tol=1e-10, max_iter=10_000)
    reference.fit(np.concatenate(train, axis=1), labels)
    ours = np.asarray(softmax.predict_labels(params, test))
    assert np.mean(ours == reference.predict(np.concatenate(test, axis=1))) >= 0.99
    probs = softmax.predict(params, test)
    assert probs.shape == (300, 3)
    np.testing.assert_allclose(np.asarray(probs).sum(-1), 1.0, rtol=1e-5)


@pytest.mark.slow
@pytest.mark.parametrize("solver,max_steps", [("newton", 1), ("lbfgs", 5)])
def test_softmax_seeds_vmapped_equal_separate_and_deterministic(solver, max_steps):
    train, labels = decision_data(2, 120)
    hp = softmax.default_hparams()._replace(max_steps=max_steps)  # unconverged: seeds differ
    keys = jax.random.split(jax.random.key(3), 3)
    fit = jax.vmap(lambda k, x, y, h: softmax.fit(k, x, y, h, solver=solver), in_axes=(0, None, None, None))
    batched = jax.jit(fit)(keys, train, labels, hp)
    for s in range(3):
        single, _ = softmax_fit(keys[s], train, labels, hp, solver=solver)
        _assert_same_fit(jax.tree.map(lambda x: x[s], batched), single, train)
    again, _ = softmax_fit(keys[0], train, labels, hp, solver=solver)
    chex.assert_trees_all_equal(again, softmax_fit(keys[0], train, labels, hp, solver=solver)[0])
    assert not np.allclose(batched.weights[0], batched.weights[1])


def _assert_same_fit(batched, single, inputs):
    """A vmapped member against its separate fit. The two compiled programs round their
    products apart in the last bit, and the decision inputs' Hessian is ill-conditioned
    along directions that do not move the logits on these inputs (each view's three
    probabilities sum to 1, like the bias column; only the penalty, ~l2, curves them): a
    Newton step carries that last bit ~1e3 times into those directions of the weights.
    The class probabilities, which those directions leave alone, agree to float32 rounding."""
    np.testing.assert_allclose(np.asarray(softmax.predict(batched, inputs)),
                               np.asarray(softmax.predict(single, inputs)), atol=1e-6)
    chex.assert_trees_all_close(batched, single, atol=1e-3)


@pytest.mark.slow
def test_newton_members_vmapped_equal_their_separate_fits():
    """Members that stop at different iterations (l2, tol, seeds, a step cap of 2): each
    vmapped member takes its own separate fit's iterations and ends where it does; a member
    that has stopped stays exactly as it was while the others go on."""
    train, labels = decision_data(4, 400)
    base = softmax.default_hparams()
    hps = softmax.SoftmaxHParams(l2=jnp.asarray([1e-4, 1e-4, 1e-2, 1e-1, 1e-4], jnp.float32),
                                 max_steps=jnp.asarray([500, 500, 500, 500, 2], jnp.int32),
                                 tol=jnp.asarray([1e-5, 1e-5, 1e-5, 1e-7, 1e-5], jnp.float32),
                                 init_scale=jnp.broadcast_to(base.init_scale, (5,)))
    keys = jax.random.split(jax.random.key(5), 5)
    fit = jax.jit(jax.vmap(lambda k, x, y, h: softmax.fit_with_info(k, x, y, h, solver="newton"),
                           in_axes=(0, None, None, 0)))
    batched, info = fit(keys, train, labels, hps)
    steps = np.asarray(info.steps)
    assert steps[4] == 2 and not bool(info.converged[4]) and bool(np.all(info.converged[:4]))
    assert len(set(steps.tolist())) > 2, steps  # the members did stop at different iterations
    for i in range(5):
        hp = jax.tree.map(lambda a: a[i], hps)
        single, single_info = softmax_fit(keys[i], train, labels, hp, solver="newton")
        assert int(single_info.steps) == steps[i]
        assert bool(single_info.converged) == bool(info.converged[i])
        np.testing.assert_allclose(float(single_info.loss), float(info.loss[i]), rtol=1e-6)
        _assert_same_fit(jax.tree.map(lambda a: a[i], batched), single, train)
    # Frozen exactly: in the same program, the capped member equals a run where every member
    # stops at 2 steps (bit for bit), though the others here went on for more iterations.
    capped, capped_info = fit(keys, train, labels, hps._replace(max_steps=jnp.full((5,), 2, jnp.int32)))
    chex.assert_trees_all_equal(jax.tree.map(lambda a: a[4], batched), jax.tree.map(lambda a: a[4], capped))
    assert float(capped_info.loss[4]) == float(info.loss[4])


@pytest.mark.slow
@pytest.mark.parametrize("l2", [1e-4, 1e-2])
def test_newton_and_lbfgs_reach_the_same_optimum(l2):
    train, labels = decision_data(6, 1200)
    test, _ = decision_data(7, 4000)
    hp = softmax.default_hparams()._replace(l2=l2)
    newton, newton_info = softmax_fit(jax.random.key(0), train, labels, hp, solver="newton")
    # The L-BFGS reference, run tighter than the default tol (its loss is then the optimum's).
    lbfgs, lbfgs_info = softmax_fit(jax.random.key(1), train, labels, hp._replace(tol=1e-6), solver="lbfgs")
    assert bool(newton_info.converged) and bool(lbfgs_info.converged)
    assert int(newton_info.steps) <= 20
    np.testing.assert_allclose(float(newton_info.loss), float(lbfgs_info.loss), rtol=1e-6)
    # Its own loss: the objective module-level loss() evaluates at the returned parameters.
    np.testing.assert_allclose(float(softmax.loss(newton, train, labels, l2)), float(newton_info.loss), rtol=1e-6)
    agree = np.mean(np.asarray(softmax.predict_labels(newton, test)) == np.asarray(softmax.predict_labels(lbfgs, test)))
    assert agree >= 0.999


def test_newton_convergence_record_is_honest_and_l2_is_traced():
    train, labels = decision_data(8, 300)
    head = fusion.make("softmax")
    chex.clear_trace_counter()
    fit = jax.jit(chex.assert_max_traces(head.fit_with_info, n=1))
    for l2 in (1e-4, 3e-3, 0.0):  # a new l2 does not retrace; l2 = 0 (a singular Hessian) converges too
        hp = softmax.default_hparams()._replace(l2=jnp.float32(l2))
        params, info = fit(jax.random.key(0), train, labels, hp)
        record = head.convergence(info, hp)
        grad = jax.grad(lambda p: softmax.loss(p, train, labels, l2))(params)
        norm = float(jnp.sqrt(sum(jnp.sum(jnp.square(g)) for g in jax.tree.leaves(grad))))
        assert bool(record.converged) and float(record.residual) < 1e-5 and 0 < int(record.steps) <= 20
        np.testing.assert_allclose(float(record.residual), norm, rtol=0.2, atol=1e-7)
        assert abs(float(params.bias.sum())) < 1e-5  # the null direction is not moved
    hp = softmax.default_hparams()._replace(max_steps=jnp.int32(1))
    _, info = fit(jax.random.key(0), train, labels, hp)
    record = head.convergence(info, hp)
    assert int(record.steps) == 1 and not bool(record.converged) and float(record.residual) > 1e-5


def test_solver_choice_by_width():
    assert softmax._solver("auto", 6) == "newton"
    assert softmax._solver("auto", softmax.NEWTON_MAX_WIDTH) == "newton"
    assert softmax._solver("auto", softmax.NEWTON_MAX_WIDTH + 1) == "lbfgs"
    assert softmax._solver("lbfgs", 6) == "lbfgs"
    with pytest.raises(ValueError, match="solver"):
        fusion.make("softmax", solver="sgd")
    with pytest.raises(ValueError, match="solver"):
        softmax.fit(jax.random.key(0), *decision_data(0, 10), solver="sgd")
    assert fusion.make("softmax", solver="lbfgs").name == "softmax"


@pytest.mark.slow
def test_three_views_and_no_recompile():
    views, labels = decision_data(8, 48, views=3)
    other, other_labels = decision_data(9, 48, views=3)
    counted_dnn = jax.jit(chex.assert_max_traces(lambda k, v, y: dnn.fit(k, v, y, config=SMALL), n=1))
    counted_softmax = jax.jit(chex.assert_max_traces(softmax.fit, n=1))
    for v, y in ((views, labels), (other, other_labels)):
        params = counted_dnn(jax.random.key(0), v, y)
        assert len(params.transform_w) == 3 and dnn.predict(params, v).shape == (48, 3)
        weights = counted_softmax(jax.random.key(0), v, y)
        assert softmax.predict(weights, v).shape == (48, 3)


@pytest.mark.parametrize("module", [softmax, dnn])
def test_bad_inputs_raise(module):
    views, labels = decision_data(10, 20)
    nan_view = views[0].copy()
    nan_view[2, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        module.fit(jax.random.key(0), (nan_view, views[1]), labels)
    with pytest.raises(ValueError, match="outside 0..2"):
        module.fit(jax.random.key(0), views, np.where(labels == 0, -1, labels).astype(np.int32))
    with pytest.raises(ValueError, match="different sample counts"):
        module.fit(jax.random.key(0), (views[0], views[1][:-2]), labels)
