"""TensorBoard event files (jaxtrail.tracking), read back by TensorBoard's own reader."""

import os
import stat

import numpy as np
import pytest

from jaxtrail import io, tracking

pytest.importorskip("tensorboard")


def test_scalars_round_trip_through_tensorboards_reader(tmp_path):
    folder = tmp_path / "tb"
    tracking.write_scalars(folder, {"train/loss": [1.0, 0.5, float("nan"), 0.25], "train/accuracy": [0.1, 0.2, 0.3, 0.4]},
                           steps=[1, 2, 3, 4])
    read = tracking.read_scalars(folder)
    assert read["train/loss"][0] == [1, 2, 4]  # the NaN is left out
    np.testing.assert_allclose(read["train/loss"][1], [1.0, 0.5, 0.25])
    np.testing.assert_allclose(read["train/accuracy"][1], [0.1, 0.2, 0.3, 0.4], rtol=1e-6)
    # A rewrite replaces the folder whole (a resumed run's longer curve), leaving nothing beside it.
    tracking.write_scalars(folder, {"train/loss": [3.0, 2.0]})
    assert tracking.read_scalars(folder) == {"train/loss": ([0, 1], [3.0, 2.0])}
    assert sorted(os.listdir(tmp_path)) == ["tb"]
    # The modes any new folder and file get under the umask (not the temporary folder's 0700).
    assert stat.S_IMODE(os.stat(folder).st_mode) == io.folder_mode()
    assert {stat.S_IMODE(os.stat(folder / f).st_mode) for f in os.listdir(folder)} == {io.file_mode()}


def test_a_table_is_one_run_per_row_and_bad_input_is_named(tmp_path):
    rows = [{"C": 1.0, "head": "svm", "accuracy": 0.9}, {"C": 10.0, "head": "svm", "accuracy": float("nan")}]
    tracking.write_table(tmp_path / "sweep", rows, params=["C", "head"], metrics=["accuracy"])
    assert sorted(os.listdir(tmp_path / "sweep")) == ["row-0", "row-1"]
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from tensorboard.plugins.hparams import plugin_data_pb2

    first = EventAccumulator(str(tmp_path / "sweep" / "row-0"))
    first.Reload()
    start = plugin_data_pb2.HParamsPluginData.FromString(
        first.PluginTagToContent("hparams")["_hparams_/session_start_info"]).session_start_info
    assert start.hparams["C"].number_value == 1.0 and start.hparams["head"].string_value == "svm"
    assert tracking.read_scalars(tmp_path / "sweep" / "row-0")["accuracy"][1] == pytest.approx([0.9])
    with pytest.raises(ValueError, match="row 1 has no column"):
        tracking.write_table(tmp_path / "bad", [rows[0], {"C": 1.0}], params=["C", "head"], metrics=["accuracy"])
    with pytest.raises(ValueError, match="train/loss"):
        tracking.write_scalars(tmp_path / "bad", {"train/loss": [1.0]}, steps=[1, 2])
    assert not (tmp_path / "bad").exists()
