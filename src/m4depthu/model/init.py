"""Keras-default initialisation, as used by the reference."""

from __future__ import annotations

import math

from torch import nn

# Keras divides by this constant so that a normal truncated at +-2 sigma keeps the wanted variance.
_TRUNCATED_NORMAL_STD_CORRECTION = 0.87962566103423978


def he_normal_truncated_(conv: nn.Conv2d) -> None:
    """Kernel ~ truncated normal (cut at +-2 std), std = sqrt(2 / fan_in) / 0.8796; bias = 0."""
    fan_in = conv.in_channels * conv.kernel_size[0] * conv.kernel_size[1]
    std = math.sqrt(2.0 / fan_in) / _TRUNCATED_NORMAL_STD_CORRECTION
    nn.init.trunc_normal_(conv.weight, mean=0.0, std=std, a=-2 * std, b=2 * std)
    if conv.bias is not None:
        nn.init.zeros_(conv.bias)
