"""The deterministic weights and inputs that produced the model goldens (the spec's golden/README.md)."""

from __future__ import annotations

import numpy as np
import torch

from m4depthu.model.reference_weights import reference_keys

_SUFFIX = "/.ATTRIBUTES/VARIABLE_VALUE"


def _uniform(count: int, ident: int) -> np.ndarray:
    n = np.arange(count, dtype=np.uint64)
    h = (n * np.uint64(2654435761) + np.uint64(ident * 97531)) % np.uint64(2**32)
    return h.astype(np.float64) / 2**32


def _conv_id(key: str) -> tuple[int, float]:
    parts = key.split("/")
    if parts[0] == "encoder":
        index = int(parts[2]) + 1
        return (index if parts[1] == "conv_layers_s1" else 10 + index), 1.0
    level = int(parts[2]) + 1
    group, j = parts[4], int(parts[5])
    if group == "prep_conv_layers":
        return 100 * level + j, 1.0
    return 100 * level + (6 if group == "est_d_conv_layers" else 7), 20.0


def golden_weights() -> dict[str, np.ndarray]:
    """The deterministic weights of the model goldens, by TF checkpoint key (:func:`reference_keys`), float32."""
    weights = {}
    for key, shape in reference_keys().items():
        if "/dn_layers/" in key:
            k = np.arange(16, dtype=np.float64)
            value = 1 + 0.1 * np.sin(0.5 * k) if "/scale/" in key else 0.05 * np.cos(0.5 * k)
            weights[key] = value.reshape(shape).astype(np.float32)
            continue
        ident, gain = _conv_id(key)
        if key.endswith(f"kernel{_SUFFIX}"):
            cin = shape[2]
            u = _uniform(int(np.prod(shape)), ident)
            weights[key] = ((2 * u - 1) * np.sqrt(3) * np.sqrt(2 / (9 * cin)) * gain).reshape(shape).astype(np.float32)
        else:
            u = _uniform(shape[0], ident + 5000)
            weights[key] = (0.1 * (2 * u - 1)).astype(np.float32)
    return weights


def golden_inputs() -> dict[str, torch.Tensor]:
    """The 2 x 3-frame 128x128 sequence of the model goldens, in the project's batch layout."""
    b, t, y, x, ch = np.meshgrid(
        np.arange(2), np.arange(3), np.arange(128), np.arange(128), np.arange(3), indexing="ij"
    )
    img = 0.5 + 0.35 * np.sin(0.11 * x * (1 + 0.2 * ch) + 0.07 * y + 0.9 * t + 0.5 * b) * np.cos(0.05 * y - 0.3 * ch)
    b, t, y, x = b[..., 0], t[..., 0], y[..., 0], x[..., 0]
    depth = 4 + 30 * (1 + np.sin(0.043 * x + 0.031 * y + 0.2 * t + b))
    depth[:, :, :10, :] = 500.0
    rot = np.array([[1, 0.01, -0.005, 0.002], [1, -0.004, 0.012, 0.003]], dtype=np.float64)
    rot /= np.linalg.norm(rot, axis=1, keepdims=True)
    trans = np.array([[0.2, -0.1, 1.2], [-0.15, 0.05, 0.9]])
    f32 = lambda a: torch.from_numpy(np.ascontiguousarray(a).astype(np.float32))  # noqa: E731
    return {
        "image": f32(img).permute(0, 1, 4, 2, 3).contiguous(),
        "depth": f32(depth)[:, :, None],
        "rotation": f32(np.repeat(rot[:, None], 3, axis=1)),
        "translation": f32(np.repeat(trans[:, None], 3, axis=1)),
        "focal": f32([[64, 64], [70, 60]]),
        "principal": f32([[64, 64], [63, 66]]),
        "new_traj": torch.tensor([[True, False, False]] * 2),
    }
