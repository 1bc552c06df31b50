"""The obstacle model file: a versioned msgpack data file (thesis 4.2.3, figs. 4.5, 4.6)."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from agora.robot_core.vision import model_file
from agora.robot_core.vision.classifier import classify, from_trained
from agora.robot_core.vision.features import CellGrid
from agora.robot_core.vision.model_file import ModelFileError
from agora.robot_core.vision.training import TrainingParams, train
from tests.robot_core.vision import synth
from tests.robot_core.vision.test_training import training_images


@pytest.fixture(scope="module")
def model():
    _, images = training_images(21, 3)
    return from_trained(train(images, TrainingParams(n_image_groups=2, n_cell_groups=6, max_cells=100)),
                        grid=CellGrid(), info={"source": "synthetic"})


def test_a_saved_model_classifies_exactly_as_the_one_in_memory(model):
    loaded = model_file.loads(model_file.dumps(model))
    assert loaded.info["source"] == "synthetic" and loaded.info["images"] == 6
    assert loaded.params == model.params and loaded.grid == model.grid
    rgb = synth.dataset(5, 1)[1][1]
    np.testing.assert_array_equal(classify(loaded, rgb).classes, classify(model, rgb).classes)
    np.testing.assert_array_equal(classify(loaded, rgb).margin, classify(model, rgb).margin)


def _doc(model) -> dict:
    return msgpack.unpackb(model_file.dumps(model), raw=False)


def test_an_unknown_version_is_refused_with_a_clear_error(model):
    doc = _doc(model)
    doc["version"] = 99
    with pytest.raises(ModelFileError, match="version 99 is not supported.*retrain"):
        model_file.loads(msgpack.packb(doc, use_bin_type=True))


def test_other_files_and_broken_models_are_refused(model):
    with pytest.raises(ModelFileError, match="not an obstacle model"):
        model_file.loads(b"\x00\x01garbage")
    with pytest.raises(ModelFileError, match="not an obstacle model"):
        model_file.loads(msgpack.packb({"format": "something-else", "version": 1}))
    doc = _doc(model)
    dtype, shape, raw = doc["arrays"]["prototypes"]
    doc["arrays"]["prototypes"] = [dtype, [shape[0] - 1, 6], raw[: (shape[0] - 1) * 6 * np.dtype(dtype).itemsize]]
    with pytest.raises(ModelFileError, match="inconsistent obstacle model"):
        model_file.loads(msgpack.packb(doc, use_bin_type=True))
    del doc["arrays"]["cell_sigma"]
    with pytest.raises(ModelFileError, match="cell_sigma"):
        model_file.loads(msgpack.packb(doc, use_bin_type=True))
