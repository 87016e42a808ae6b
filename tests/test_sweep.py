"""Sweeps: every member equals its separate fit, hparams are traced, non-convergence is named."""

import logging
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import decision_data
from jaxtrail import checks, fusion, surface, sweep
from jaxtrail.fusion import dnn

#: Compile- or render-bound: in the whole suite, not in the fast tier (pytest -m "not slow").
pytestmark = pytest.mark.slow

TRAIN, TEST = decision_data(0, 150), decision_data(1, 90)


def _separate(head, members, i):
    hp = jax.tree.map(lambda a: a[i], members.hparams)
    params = jax.jit(head.fit)(members.keys[i], TRAIN[0], jnp.asarray(TRAIN[1]), hp)
    return np.asarray(head.predict(params, TEST[0]))


def _sweep(head, **kwargs):
    return sweep.sweep(head, jax.random.key(3), TRAIN[0], TRAIN[1], TEST[0], TEST[1], ground_probs=TEST[0][0],
                       **kwargs)


@pytest.mark.parametrize("name, grid, seeds", [
    ("softmax", {"l2": [1e-4, 1e-2]}, 2),
    ("svm", {"C": [1.0, 100.0], "gamma": [0.005, 0.5]}, 1),
    ("dnn", {"learning_rate": [0.7, 0.2]}, 2),
    ("dnn", {"tol": [1e-5, 0.2]}, 2),  # the second stops early: and stays stopped, as alone
])
def test_every_member_equals_its_separate_fit(name, grid, seeds):
    config = dnn.DNNConfig(max_epochs=24, window=4, batch_size=64)
    head = fusion.make(name, **({"config": config} if name == "dnn" else {}))
    result = _sweep(head, grid=grid, seeds=seeds, thresholds=[0.5, 0.8, 1.0])
    k = int(np.prod([len(v) for v in grid.values()])) * seeds
    assert result.members.size == k and result.scores.shape == (k, 90, 3)
    for i in range(k):
        alone = _separate(head, result.members, i)
        np.testing.assert_array_equal(result.pred[i], alone.argmax(1), err_msg=f"member {i}")
        # The SVM's decision values agree to its stopping tolerance (KKT gap 1e-3), the others' closely.
        tol = 2e-3 if name == "svm" else 1e-4
        np.testing.assert_allclose(result.scores[i], alone, rtol=tol, atol=tol, err_msg=f"member {i}")
    # The surface of all members is the surface kernel's on their predictions.
    direct = surface.gated_surface(TEST[0][0].max(1), TEST[0][0].argmax(1).astype(np.int32), result.pred,
                                   TEST[1], np.full(90, -1, np.int32), np.asarray([0.5, 0.8, 1.0]), 0)
    np.testing.assert_allclose(result.surface.accuracy, direct.accuracy, atol=1e-6)
    assert len(result.rows()) == k * 3 * 1
    if "tol" in grid:
        steps = np.asarray(result.convergence.steps)
        assert steps[0] == 24 and steps[-1] < 24 and bool(result.convergence.converged[-1]), steps


def test_the_kernel_runs_inside_the_callers_jit():
    """sweep.fit_and_score traced into a user's own jitted function (here: the best
    threshold's accuracy of every member) gives the checked sweep's numbers."""
    head = fusion.make("softmax")
    thresholds = np.asarray([0.5, 0.8, 1.0], np.float32)
    checked = _sweep(head, grid={"l2": [1e-4, 1e-2]}, seeds=1, thresholds=thresholds)
    group = sweep.members(head, jax.random.key(3), {"l2": [1e-4, 1e-2]}, 1)
    probs = TEST[0][0]

    @jax.jit
    def best_accuracy(keys, hparams):
        _, _, result, _ = sweep.fit_and_score(
            head, keys, hparams, TRAIN[0], jnp.asarray(TRAIN[1]), TEST[0], jnp.max(probs, 1),
            jnp.argmax(probs, 1).astype(jnp.int32), jnp.asarray(TEST[1]), jnp.full(90, -1, jnp.int32),
            jnp.asarray(thresholds), 0)
        return jnp.max(result.accuracy[..., 0], axis=-1)  # [members]

    np.testing.assert_allclose(np.asarray(best_accuracy(group.keys, group.hparams)),
                               np.asarray(checked.surface.accuracy[..., 0]).max(-1), atol=1e-6)


def test_members_are_grid_points_times_seeds_and_values_are_traced():
    head = fusion.make("softmax")
    traced = head._replace(fit_with_info=chex.assert_max_traces(head.fit_with_info, n=1))
    chex.clear_trace_counter()
    first = _sweep(traced, grid={"l2": [1e-4, 1e-3]}, seeds=2)
    np.testing.assert_array_equal(first.members.seed, [0, 1, 0, 1])
    np.testing.assert_allclose(first.members.values["l2"], [1e-4, 1e-4, 1e-3, 1e-3])
    # Seed s of every grid point shares one key: the grid points differ only by their values.
    np.testing.assert_array_equal(jax.random.key_data(first.members.keys[0]),
                                  jax.random.key_data(first.members.keys[2]))
    second = _sweep(traced, grid={"l2": [0.05, 0.5]}, seeds=2)  # new values, same shapes: no new trace
    assert not np.array_equal(first.scores, second.scores)
    # The tidy table as a DataFrame: rows() column for column.
    pandas = pytest.importorskip("pandas")
    frame = second.to_dataframe()
    assert isinstance(frame, pandas.DataFrame) and list(frame.columns) == list(second.rows()[0])
    assert len(frame) == len(second.rows()) and frame["accuracy"].tolist() == [r["accuracy"] for r in second.rows()]


def test_non_convergence_is_named(caplog):
    head = fusion.make("svm")
    capped = {"C": [1.0, 5e3]}
    with caplog.at_level(logging.WARNING, logger="jaxtrail.sweep"):
        result = sweep.sweep(head, jax.random.key(0), TRAIN[0], TRAIN[1], TEST[0], TEST[1],
                             ground_probs=TEST[0][0], grid=capped, seeds=1,
                             thresholds=1.0)  # a scalar threshold is one threshold
    assert result.thresholds.shape == (1,)
    assert result.not_converged() == []  # the papers' settings converge on this data
    tiny = head._replace(default_hparams=lambda: fusion.svm.default_hparams()._replace(
        max_iter=jnp.asarray(3, jnp.int32), refreshes=jnp.asarray(0, jnp.int32)))
    with caplog.at_level(logging.WARNING, logger="jaxtrail.sweep"):
        stuck = _sweep(tiny, grid=capped, seeds=3)  # the SVM ignores the seed: one fit per grid point
    assert stuck.deterministic and stuck.members.seeds_requested == 3 and stuck.members.size == 2
    np.testing.assert_array_equal(stuck.members.seed, [0, 0])
    assert stuck.not_converged() == [0, 1]
    assert "2 of 2 svm member(s) did not converge" in caplog.text and "#1 (C=5000, one fit: " in caplog.text
    assert all(r["deterministic"] for r in stuck.rows())
    from jaxtrail.stages import sweep as sweep_stage

    summary = sweep_stage.summarize(stuck, "decision", "fusion")
    assert (summary["seeds"], summary["seeds_requested"], summary["deterministic"]) == (1, 3, True)
    assert summary["points"][0]["best_accuracy_std"] is None and summary["points"][0]["converged"] == [False]
    text = sweep_stage.render(summary)
    assert "2 grid point(s) x one fit each: the svm fit is deterministic" in text and "+-" not in text
    # A head that reads its key keeps its seeds.
    assert not sweep.members(fusion.make("softmax"), jax.random.key(0), {"l2": [1e-4]}, seeds=3).deterministic
    assert sweep.members(fusion.make("softmax"), jax.random.key(0), {"l2": [1e-4]}, seeds=3).size == 3


def test_members_that_cannot_fit_are_refused_with_the_estimate(monkeypatch):
    """10,000 members ended in "INTERNAL: YNNPACK operation failed"; a request larger than the
    memory available is refused before it runs, with XLA's estimate and how many would fit."""
    head = fusion.make("softmax")
    monkeypatch.setattr(checks, "available_memory", lambda device=None: 4096)  # 4 KiB free
    with pytest.raises(ValueError, match=r"members \(grid points x seeds\): 4 member\(s\) in one compiled call "
                                         r"need about .* per member, XLA's memory analysis\), more than the "
                                         r"0.0 MiB available here; at most about 0 fit"):
        _sweep(head, grid={"l2": [1e-4, 1e-3]}, seeds=2)


def test_bad_arguments_are_named():
    head = fusion.make("softmax")
    with pytest.raises(ValueError, match=r"grid: softmax has no hyperparameter \['C'\]"):
        _sweep(head, grid={"C": [1.0]})
    with pytest.raises(ValueError, match="seeds"):
        _sweep(head, seeds=0)
    with pytest.raises(ValueError, match="grid: 'l2' needs a non-empty list"):
        _sweep(head, grid={"l2": []})
    with pytest.raises(ValueError, match=r"ground_probs: expected shape \(90, 3\)"):
        sweep.sweep(head, jax.random.key(0), TRAIN[0], TRAIN[1], TEST[0], TEST[1], ground_probs=TRAIN[0][0])
    with pytest.raises(ValueError, match="n_locations"):
        _sweep(head, n_locations=-1)
    for name, grid, message in (("svm", {"C": [1.0, -1.0]}, r"grid: svm C: must be a number > 0, got -1.0"),
                                ("svm", {"C": [0.0]}, "grid: svm C: must be a number > 0"),
                                ("svm", {"gamma": [-0.5]}, "grid: svm gamma: must be a number > 0"),
                                ("svm", {"max_iter": [1e12]}, r"grid: svm max_iter: must be an integer >= 1 and <= 2147483647"),
                                ("svm", {"max_iter": [2.5]}, "grid: svm max_iter: must be an integer"),
                                ("dnn", {"learning_rate": [0.0]}, "grid: dnn learning_rate: must be a number > 0"),
                                ("softmax", {"l2": [-1e-3]}, "grid: softmax l2: must be a number >= 0")):
        with pytest.raises(ValueError, match=message):  # before anything is fitted (rc 0 or a JSON error before)
            sweep.members(fusion.make(name), jax.random.key(0), grid)
    assert sweep.parse_grid(["C=1,10", "gamma=0.5"]) == {"C": [1.0, 10.0], "gamma": [0.5]}
    for bad in (["C"], ["C=a,b"], ["C=1", "C=2"], ["=1"]):
        with pytest.raises(ValueError, match="--grid"):
            sweep.parse_grid(bad)


SHARDED_SWEEP = textwrap.dedent(
    """
    import jax, numpy as np
    from helpers import decision_data
    from jaxtrail import fusion, sweep
    assert jax.device_count() == 4, jax.devices()
    (train, test) = decision_data(0, 120), decision_data(1, 60)
    head = fusion.make("softmax")
    run = lambda shard: sweep.sweep(head, jax.random.key(0), train[0], train[1], test[0], test[1],
                                    ground_probs=test[0][0], grid={"l2": [1e-4, 1e-2, 1e-1]}, seeds=2,
                                    thresholds=[0.5, 1.0], shard=shard)
    sharded, plain = run(True), run(False)  # 6 members over 4 devices: padded to 8, cut back to 6
    assert sharded.scores.shape == plain.scores.shape == (6, 60, 3)
    np.testing.assert_array_equal(sharded.pred, plain.pred)
    np.testing.assert_allclose(sharded.scores, plain.scores, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(sharded.surface.accuracy), np.asarray(plain.surface.accuracy))
    print("SHARDED_SWEEP_OK")
    """
)


def test_members_sharded_over_devices_equal_unsharded():
    root = Path(__file__).resolve().parent
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu")
    env["PYTHONPATH"] = os.pathsep.join([str(root.parent), str(root), env.get("PYTHONPATH", "")])
    done = subprocess.run([sys.executable, "-c", SHARDED_SWEEP], env=env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "SHARDED_SWEEP_OK" in done.stdout
