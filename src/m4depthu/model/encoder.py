"""Feature-pyramid encoder shared by all frames."""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from m4depthu.geometry.padding import pad_tf_same
from m4depthu.model.dinl import DomainInvariantNorm
from m4depthu.model.fast_paths import FAST_PATHS
from m4depthu.model.fused_conv import conv_leaky_relu
from m4depthu.model.init import he_normal_truncated_

DEFAULT_ENCODER_CHANNELS = (16, 32, 64, 96, 128, 192)
# When training on CPU, run the encoder in channels-last (NHWC) layout: oneDNN's backward of its
# few-channel convolutions is faster there (docs/performance.md, "Fast paths in the code");
# inference is as fast in either layout. The features are handed on in NCHW; the values are equal
# up to float rounding.


class FeaturePyramidEncoder(nn.Module):
    """Per level: 3x3 conv (stride 1) -> [DINL at level 1] -> LeakyReLU -> 3x3 conv (stride 2,
    TF "same" padding) -> LeakyReLU. Level l output is (B, C_l, H/2^l, W/2^l)."""

    def __init__(self, channels: Sequence[int] = DEFAULT_ENCODER_CHANNELS, use_dinl: bool = True) -> None:
        super().__init__()
        self.channels = tuple(channels)
        inputs = (3, *self.channels[:-1])
        self.conv_s1 = nn.ModuleList(nn.Conv2d(i, o, 3, padding=1) for i, o in zip(inputs, self.channels))
        self.conv_s2 = nn.ModuleList(nn.Conv2d(o, o, 3, stride=2) for o in self.channels)
        self.dinl = DomainInvariantNorm(self.channels[0]) if use_dinl else None
        for conv in (*self.conv_s1, *self.conv_s2):
            he_normal_truncated_(conv)

    def forward(self, image: torch.Tensor) -> list[torch.Tensor]:
        """(B, 3, H, W) RGB -> list of features, finest (level 1) first."""
        features = []
        channels_last = FAST_PATHS.train_channels_last_on_cpu and image.device.type == "cpu" and torch.is_grad_enabled()
        x = image.contiguous(memory_format=torch.channels_last) if channels_last else image
        for index, (conv_a, conv_b) in enumerate(zip(self.conv_s1, self.conv_s2)):
            if index == 0 and self.dinl is not None:
                x = F.leaky_relu(self.dinl(conv_a(x)), 0.1)
            else:
                x = conv_leaky_relu(conv_a, x, 0.1)
            x = conv_leaky_relu(conv_b, pad_tf_same(x, 3, 2), 0.1)
            features.append(x.contiguous() if channels_last else x)
        return features
