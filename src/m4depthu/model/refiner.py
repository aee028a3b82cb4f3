"""The per-level refiner ("DispRefiner"): a convolutional trunk and two heads."""

from __future__ import annotations

import torch
from torch import nn

from m4depthu.model.fused_conv import autocast_enabled, conv_leaky_relu
from m4depthu.model.init import he_normal_truncated_

_BASE_CHANNELS = (128, 128, 96, 64, 32, 16)
PARALLAX_HEAD_OUTPUTS = 5  # log-parallax + 4 channels of level memory


def _convs(in_channels: int, widths: list[int]) -> nn.ModuleList:
    layers = nn.ModuleList()
    for width in widths:
        layers.append(nn.Conv2d(in_channels, width, 3, padding=1))
        in_channels = width
    return layers


class ParallaxRefiner(nn.Module):
    """Trunk and heads as a function of ``uncertainty_head_layers`` (internal value, default 0).

    With n = uncertainty_head_layers + 1, the trunk is the first 7 - n widths of
    (128, 128, 96, 64, 32, 16, ·), the parallax head the last n of (..., 16, 5) and the uncertainty
    head the last n of (..., 16, 1). Every conv is followed by LeakyReLU(0.1) except each head's last.
    Every conv starts as the reference's (Keras He-normal, zero bias); with ``zero_init_heads`` each
    head's last conv starts at zero instead (a training recipe's choice, not the reference's).
    """

    def __init__(self, in_channels: int, uncertainty_head_layers: int = 0, zero_init_heads: bool = False) -> None:
        super().__init__()
        n = uncertainty_head_layers + 1
        if not 1 <= n <= len(_BASE_CHANNELS):
            raise ValueError(
                f"uncertainty_head_layers must be in [0, {len(_BASE_CHANNELS) - 1}], got {uncertainty_head_layers}"
            )
        widths = list(_BASE_CHANNELS)
        self.trunk = _convs(in_channels, widths[: 7 - n])
        trunk_out = widths[6 - n]
        self.parallax_head = _convs(trunk_out, [*widths[7 - n :], PARALLAX_HEAD_OUTPUTS])
        self.uncertainty_head = _convs(trunk_out, [*widths[7 - n :], 1])
        for conv in (*self.trunk, *self.parallax_head, *self.uncertainty_head):
            he_normal_truncated_(conv)
        if zero_init_heads:
            # Every seed's untrained level then outputs raw 0 (a parallax of one level-3 pixel, a
            # unit uncertainty, empty memory) instead of a seed-dependent offset; the last convs
            # still get gradients, and the trunk does once they leave 0.
            for conv in (self.parallax_head[-1], self.uncertainty_head[-1]):
                nn.init.zeros_(conv.weight)
                nn.init.zeros_(conv.bias)

    @staticmethod
    def _run(layers: nn.ModuleList, x: torch.Tensor, last_activation: bool) -> torch.Tensor:
        autocast = autocast_enabled(x.device.type)  # then autocast picks the conv dtype itself
        for index, conv in enumerate(layers):
            if x.dtype != conv.weight.dtype and not autocast:
                x = x.to(conv.weight.dtype)  # each conv runs in its parameters' dtype
            x = conv_leaky_relu(conv, x, 0.1) if last_activation or index < len(layers) - 1 else conv(x)
        return x

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(B, C_in, h, w) -> (raw log-parallax (B,1,h,w), memory (B,4,h,w), raw log-uncertainty (B,1,h,w)).

        Each convolution runs in the dtype of its own parameters (all float32 unless a
        reduced-precision deploy path converted some, ``m4depthu.inference.precision``); the
        outputs come back in the dtype of ``x``.
        """
        out_dtype = x.dtype
        trunk = self._run(self.trunk, x, last_activation=True)
        parallax = self._run(self.parallax_head, trunk, last_activation=False)
        uncertainty = self._run(self.uncertainty_head, trunk, last_activation=False)
        if not autocast_enabled(x.device.type):
            parallax, uncertainty = parallax.to(out_dtype), uncertainty.to(out_dtype)
        return parallax[:, :1], parallax[:, 1:], uncertainty
