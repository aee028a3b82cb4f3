"""Load weights laid out as the TensorFlow reference's checkpoints (tf.train.Checkpoint keys).

The key list and shapes are in ``reference_checkpoint_keys.json`` (shipped beside this file).
Conv kernels are stored (kh, kw, C_in, C_out); PyTorch wants (C_out, C_in, kh, kw).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import torch

from m4depthu.errors import UserError
from m4depthu.model.network import M4DepthU

KEYS_FILE = Path(__file__).with_name("reference_checkpoint_keys.json")
_SUFFIX = "/.ATTRIBUTES/VARIABLE_VALUE"


class ReferenceWeightsError(UserError, ValueError):
    """The given mapping does not fit the network (missing, unexpected or mis-shaped keys)."""


def reference_key_map(model: M4DepthU) -> dict[str, str]:
    """{reference checkpoint key: parameter name of ``model``} for every trainable parameter."""
    mapping: dict[str, str] = {}
    for i in range(len(model.encoder.conv_s1)):
        for kind, name in (("s1", "conv_s1"), ("s2", "conv_s2")):
            for var, attr in (("kernel", "weight"), ("bias", "bias")):
                mapping[f"encoder/conv_layers_{kind}/{i}/{var}{_SUFFIX}"] = f"encoder.{name}.{i}.{attr}"
    if model.encoder.dinl is not None:
        mapping[f"encoder/dn_layers/0/scale{_SUFFIX}"] = "encoder.dinl.scale"
        mapping[f"encoder/dn_layers/0/bias{_SUFFIX}"] = "encoder.dinl.bias"
    for i, level in enumerate(model.levels):
        refiner = level.refiner
        for group, attr in (
            ("prep_conv_layers", "trunk"),
            ("est_d_conv_layers", "parallax_head"),
            ("est_a_conv_layers", "uncertainty_head"),
        ):
            for j in range(len(getattr(refiner, attr))):
                for var, param in (("kernel", "weight"), ("bias", "bias")):
                    mapping[f"d_estimator/levels/{i}/disp_refiner/{group}/{j}/{var}{_SUFFIX}"] = (
                        f"levels.{i}.refiner.{attr}.{j}.{param}"
                    )
    return mapping


def _to_torch_layout(key: str, value: np.ndarray, target_shape: torch.Size) -> torch.Tensor:
    array = np.asarray(value, dtype=np.float32)
    if key.endswith(f"kernel{_SUFFIX}") and array.ndim == 4:
        array = array.transpose(3, 2, 0, 1)
    elif "/dn_layers/" in key:
        array = array.reshape(-1)
    tensor = torch.from_numpy(np.ascontiguousarray(array))
    if tensor.shape != target_shape:
        raise ReferenceWeightsError(
            f"key {key!r}: shape {tuple(np.shape(value))} does not fit parameter of shape {tuple(target_shape)} "
            "(expected TF layout (kh, kw, C_in, C_out) for kernels)"
        )
    return tensor


def load_reference_weights(model: M4DepthU, weights: Mapping[str, np.ndarray]) -> None:
    """Fill ``model`` in place from {reference checkpoint key: array}.

    Raises:
        ReferenceWeightsError: naming every missing, unexpected or mis-shaped key.
    """
    mapping = reference_key_map(model)
    missing = sorted(set(mapping) - set(weights))
    unexpected = sorted(set(weights) - set(mapping))
    if missing or unexpected:
        lines = []
        if missing:
            lines.append(f"{len(missing)} missing key(s), e.g. {missing[:3]}")
        if unexpected:
            lines.append(f"{len(unexpected)} unexpected key(s), e.g. {unexpected[:3]}")
        raise ReferenceWeightsError("reference weights do not match the network configuration: " + "; ".join(lines))
    params = dict(model.named_parameters())
    converted = {name: _to_torch_layout(key, weights[key], params[name].shape) for key, name in mapping.items()}
    with torch.no_grad():
        for name, tensor in converted.items():
            params[name].copy_(tensor)


def reference_keys() -> dict[str, list[int]]:
    """The reference's checkpoint keys and shapes (default configuration)."""
    return json.loads(KEYS_FILE.read_text())["variables"]
