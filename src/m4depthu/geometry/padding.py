"""TensorFlow "same" padding, which is asymmetric for strided convolutions."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def tf_same_padding_amounts(size: int, kernel: int, stride: int) -> tuple[int, int]:
    """(before, after) padding TF's "same" mode adds along one axis of length ``size``.

    For stride 2, kernel 3 and an even size this is (0, 1): the extra row/column goes at the
    bottom/right, unlike PyTorch's symmetric ``padding=1``.
    """
    out = -(-size // stride)
    total = max((out - 1) * stride + kernel - size, 0)
    return total // 2, total - total // 2


def pad_tf_same(x: torch.Tensor, kernel: int, stride: int) -> torch.Tensor:
    """Zero-pad a (B, C, H, W) map so that a ``padding=0`` conv reproduces TF "same"."""
    top, bottom = tf_same_padding_amounts(x.shape[-2], kernel, stride)
    left, right = tf_same_padding_amounts(x.shape[-1], kernel, stride)
    return F.pad(x, (left, right, top, bottom))
