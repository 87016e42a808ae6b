"""The fusion orchestration (fit_predict_all, convergence per seed; the jaxtrail fuse command: tests/cli)."""

import jax
import pytest

from jaxtrail import fusion
from jaxtrail.fusion import dnn
from helpers import features_split


def test_fit_predict_all_unknown_head():
    with pytest.raises(ValueError, match="unknown head"):
        fusion.fit_predict_all(jax.random.key(0), features_split(1, 10), features_split(2, 10), heads=("knn",))


@pytest.mark.slow
def test_fit_predict_reports_each_seeds_convergence(caplog):
    import logging

    train, test = features_split(21, 60), features_split(22, 30)
    with caplog.at_level(logging.WARNING, logger="jaxtrail.fusion"):
        results = fusion.fit_predict_all(jax.random.key(0), train, test, heads=("softmax", "dnn"),
                                         input_kinds=("decision",), num_seeds=2,
                                         dnn_config=dnn.DNNConfig(max_epochs=3, batch_size=32))
    by_name = {r.name: r.convergence for r in results}
    assert by_name["softmax_decision"]["converged"] == [True, True]
    assert by_name["dnn_decision"] == {"steps": [3, 3], "residual": by_name["dnn_decision"]["residual"],
                                       "converged": [False, False]}
    assert "dnn_decision: seed(s) [0, 1] did not converge" in caplog.text
