"""Access to the reference outputs in reference/golden (channels-last arrays from the TF reference)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import torch

GOLDEN_DIR = Path(__file__).parent / "golden"


@lru_cache(maxsize=None)
def golden(name: str) -> dict[str, np.ndarray]:
    """The arrays of ``golden/<name>.npz`` by name (channels-last, as the TF reference wrote them), cached."""
    with np.load(GOLDEN_DIR / f"{name}.npz") as data:
        return {key: data[key] for key in data.files}


def nchw(array: np.ndarray) -> torch.Tensor:
    """(B, H, W, C) numpy -> (B, C, H, W) torch float32."""
    return torch.from_numpy(np.ascontiguousarray(array)).float().permute(0, 3, 1, 2).contiguous()


def to_nhwc(tensor: torch.Tensor) -> np.ndarray:
    """(B, C, H, W) torch -> (B, H, W, C) numpy, to compare with a golden."""
    return tensor.detach().permute(0, 2, 3, 1).numpy()
