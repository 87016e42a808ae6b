"""A classifier run folder is checked where it is read: run.json's fields, finite parameters."""

import json

import jax
import numpy as np
import pytest

from jaxtrail import checkpoint, contracts, models


def _run_folder(root, params=None, run=None):
    model = models.create("tiny", image_size=16)
    params = model.init(jax.random.key(0)) if params is None else params
    root.mkdir(parents=True)
    checkpoint.save_pytree(root / contracts.CLASSIFIER_PARAMS_DIR, params)
    (root / contracts.CLASSIFIER_RUN_FILE).write_text(json.dumps({"model": model.config.to_dict()} if run is None else run))
    return model, params


def test_a_run_folder_loads_and_non_finite_parameters_are_named(tmp_path):
    model, params = _run_folder(tmp_path / "good")
    loaded_model, loaded = contracts.load_classifier(str(tmp_path / "good"))
    assert loaded_model.config == model.config
    for a, b in zip(jax.tree.leaves(loaded), jax.tree.leaves(params)):
        np.testing.assert_array_equal(a, b)
    broken = jax.tree.map(np.array, params)  # writable copies
    leaf = jax.tree.leaves(broken)[0]
    leaf.flat[0] = np.nan
    _run_folder(tmp_path / "nan", broken)
    with pytest.raises(ValueError, match=r"nan.*params.*holds NaN or inf"):
        contracts.load_classifier(str(tmp_path / "nan"))


@pytest.mark.parametrize("run, field", [({"model": 3}, "'model'"), ([1, 2], "a JSON object"),
                                        ({"model": {"name": "resnet"}}, "model")])
def test_a_bad_run_json_is_named(tmp_path, run, field):
    _run_folder(tmp_path / "run", run=run)
    with pytest.raises(ValueError, match=rf"run\.json.*{field}"):
        contracts.load_classifier(str(tmp_path / "run"))
