"""Network checkpoints rebuild the exact model; reference-layout weights load or fail clearly."""

import numpy as np
import pytest
import torch

from m4depthu.model import M4DepthU
from m4depthu.model.checkpoint import CheckpointError, load_network, save_network
from m4depthu.model.reference_weights import (
    ReferenceWeightsError,
    load_reference_weights,
    reference_key_map,
    reference_keys,
)
from reference.inputs import golden_weights


def test_key_map_covers_the_reference_checkpoint_exactly():
    model = M4DepthU()
    keys = reference_keys()
    mapping = reference_key_map(model)
    assert set(mapping) == set(keys) and len(keys) == 122
    params = dict(model.named_parameters())
    for key, name in mapping.items():
        assert params[name].numel() == int(np.prod(keys[key])), key


def test_loader_fails_on_missing_unexpected_and_misshaped_keys():
    weights = golden_weights()
    model = M4DepthU()
    missing = dict(weights)
    missing.pop(next(iter(missing)))
    with pytest.raises(ReferenceWeightsError, match="1 missing"):
        load_reference_weights(model, missing)
    with pytest.raises(ReferenceWeightsError, match="unexpected"):
        load_reference_weights(model, {**weights, "encoder/extra/.ATTRIBUTES/VARIABLE_VALUE": np.zeros(1)})
    key = "d_estimator/levels/0/disp_refiner/prep_conv_layers/0/kernel/.ATTRIBUTES/VARIABLE_VALUE"
    with pytest.raises(ReferenceWeightsError, match="prep_conv_layers/0/kernel"):
        load_reference_weights(model, {**weights, key: np.zeros((3, 3, 128, 66), np.float32)})


def test_kernel_layout_is_transposed():
    model = M4DepthU()
    weights = golden_weights()
    load_reference_weights(model, weights)
    tf_kernel = weights["encoder/conv_layers_s1/0/kernel/.ATTRIBUTES/VARIABLE_VALUE"]  # (3, 3, 3, 16)
    torch.testing.assert_close(model.encoder.conv_s1[0].weight[5, 2, 0, 1], torch.tensor(tf_kernel[0, 1, 2, 5]))


def test_save_and_load_rebuilds_the_same_network(tmp_path):
    model = M4DepthU(uncertainty_mode="probabilistic", levels=4, use_sncv=False)
    path = tmp_path / "net.ckpt"
    save_network(model, path)
    raw = torch.load(path, weights_only=True)  # loads without unpickling arbitrary objects
    assert raw["m4depthu"]["network_config"]["uncertainty_mode"] == "probabilistic"
    loaded = load_network(path)
    assert loaded.config == model.config
    for (k, a), (_, b) in zip(model.state_dict().items(), loaded.state_dict().items()):
        torch.testing.assert_close(a, b, msg=k)


def test_load_errors_name_the_file(tmp_path):
    with pytest.raises(CheckpointError, match="not found"):
        load_network(tmp_path / "missing.ckpt")
    torch.save({"state_dict": {}}, tmp_path / "other.ckpt")
    with pytest.raises(CheckpointError, match="other.ckpt is not an m4depthu checkpoint"):
        load_network(tmp_path / "other.ckpt")


def test_tensorflow_conversion_with_a_stand_in_reader(tmp_path, monkeypatch):
    """The converter keeps model parameters only and writes a loadable checkpoint. TensorFlow is
    an optional extra, so its checkpoint reader is replaced by a stand-in with the same API."""
    import sys
    import types

    weights = golden_weights()
    variables = {
        **weights,
        "encoder/conv_layers_s1/0/kernel/.OPTIMIZER_SLOT/optimizer/m/.ATTRIBUTES/VARIABLE_VALUE": np.zeros(
            (3, 3, 3, 16)
        ),
        "save_counter/.ATTRIBUTES/VARIABLE_VALUE": np.zeros(()),
        "d_estimator/levels/0/prev_f/.ATTRIBUTES/VARIABLE_VALUE": np.zeros((1, 192, 192, 16)),
    }

    class Reader:
        def get_variable_to_shape_map(self):
            return {k: list(np.shape(v)) for k, v in variables.items()}

        def get_tensor(self, key):
            return variables[key]

    fake_tf = types.SimpleNamespace(
        train=types.SimpleNamespace(latest_checkpoint=lambda d: d + "/ckpt-1", load_checkpoint=lambda p: Reader())
    )
    monkeypatch.setitem(sys.modules, "tensorflow", fake_tf)
    from m4depthu.model import convert_tf_checkpoint

    (tmp_path / "tf").mkdir()
    out = tmp_path / "converted.ckpt"
    convert_tf_checkpoint.main([str(tmp_path / "tf"), str(out)])
    reference = M4DepthU()
    load_reference_weights(reference, weights)
    converted = load_network(out)
    for (k, a), (_, b) in zip(reference.state_dict().items(), converted.state_dict().items()):
        torch.testing.assert_close(a, b, msg=k)


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite_weights_are_refused_naming_the_file_and_the_tensor(tmp_path, bad):
    # load_network is what eval.py and predict.py (the Predictor) load a checkpoint with.
    from m4depthu.inference import Predictor

    model = M4DepthU(levels=2)
    name = next(iter(model.state_dict()))
    with torch.no_grad():
        model.state_dict()[name].view(-1)[3] = bad
    path = tmp_path / "diverged.ckpt"
    save_network(model, path)
    message = rf"checkpoint {path} holds non-finite values \(NaN or inf\) in state_dict: net.{name}"
    with pytest.raises(CheckpointError, match=message):
        load_network(path)
    with pytest.raises(CheckpointError, match=message):
        Predictor.from_checkpoint(path)


def test_an_empty_checkpoint_says_so(tmp_path):
    path = tmp_path / "last.ckpt"
    path.write_bytes(b"")
    with pytest.raises(CheckpointError, match=rf"cannot read checkpoint {path}: it is empty \(0 bytes"):
        load_network(path)


def test_a_pickled_object_is_refused_without_advice_to_load_it_unsafely(tmp_path):
    import pathlib

    from m4depthu.training.resume import ResumeError, read_training_checkpoint

    path = tmp_path / "foreign.ckpt"
    torch.save({"state_dict": {}, "m4depthu": {}, "where": pathlib.PurePosixPath("/x")}, path)
    for load, error in ((load_network, CheckpointError), (read_training_checkpoint, ResumeError)):
        with pytest.raises(error) as caught:
            load(path)
        message = str(caught.value)
        assert "holds Python objects (e.g. pathlib.PurePosixPath)" in message and str(path) in message
        assert "weights_only" not in message and "trust" not in message and "\n" not in message
