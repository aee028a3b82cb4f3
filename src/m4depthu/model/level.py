"""One decoder level: priors from the coarser level, temporal prior, cost volumes, refiner."""

from __future__ import annotations

import torch
from torch import nn

from m4depthu.geometry.parallax import (
    parallax_to_depth,
    previous_depth_to_parallax,
    virtual_camera,
)
from m4depthu.geometry.resize import upsample_legacy_bilinear
from m4depthu.geometry.warp import reproject
from m4depthu.model.cost_volumes import parallax_sweeping_cost_volume, spatial_neighbourhood_cost_volume
from m4depthu.model.fast_paths import FAST_PATHS
from m4depthu.model.refiner import PARALLAX_HEAD_OUTPUTS, ParallaxRefiner
from m4depthu.uncertainty_mode import UncertaintyMode
from m4depthu.uncertainty_representation import UncertaintyRepresentation

MEMORY_CHANNELS = PARALLAX_HEAD_OUTPUTS - 1
PSCV_RANGE = 4
SNCV_RANGE = 3
FIRST_FRAME_DEPTH = 1000.0  # metres: the constant estimate of a trajectory's first frame
LOG_CLIP = 7.0
# Run the refiner convolutions in channels-last (NHWC) layout on CPU: oneDNN's float32 convs are
# faster there (docs/performance.md); the values are those of the NCHW path up to float rounding.

# Keys of a level's output dict; every value is (B, 1, h, w) except "other" (B, 4, h, w).
LEVEL_OUTPUT_KEYS = (
    "other",
    "para",
    "uncertainty_para",
    "rel_uncertainty_para",
    "depth",
    "rel_uncertainty_depth",
    "uncertainty_depth",
    "accuracy_depth",
)


def clamp_log_output(raw: torch.Tensor, straight_through: bool = False) -> torch.Tensor:
    """``raw`` (a head's log-parallax or log-uncertainty, any shape) clamped to ±LOG_CLIP.

    With ``straight_through`` the value is the same, but the gradient passes the clamp as if it
    were the identity: a head whose output fell far outside the range (every pixel of a level
    beyond it) still gets the loss's gradient and can come back, where the plain clamp gives it
    none for the rest of the run.
    """
    clamped = torch.clamp(raw, -LOG_CLIP, LOG_CLIP)
    if straight_through and raw.requires_grad:
        return clamped.detach() + (raw - raw.detach())  # the clamp's value (+ exactly 0), the identity's gradient
    return clamped


def recurrent_depth_uncertainty(output: dict[str, torch.Tensor], mode: str) -> torch.Tensor:
    """The depth uncertainty carried to the next frame: Delta z (relative) or sigma_z (probabilistic)."""
    return output[UncertaintyMode.parse(mode).evaluated_key]


class DecoderLevel(nn.Module):
    """Decoder level ``level`` (1 = finest). All parallaxes are in pixels of this level.

    Args:
        level: 1-based level index.
        groups: number of feature groups k_l.
        uncertainty_mode: "relative" (M4Depth+U_rho) or "probabilistic" (U_z baseline).
        use_sncv, use_time_recurrence, use_level_memory: ablation switches of the reference.
        straight_through_log_clip: training only: the gradient passes the heads' ±LOG_CLIP clamp
            (:func:`clamp_log_output`); outputs are unchanged.
        zero_init_heads: the refiner's two heads start with a zero last conv
            (:class:`~m4depthu.model.refiner.ParallaxRefiner`).
    """

    def __init__(
        self,
        level: int,
        groups: int,
        uncertainty_mode: str = "relative",
        uncertainty_head_layers: int = 0,
        use_sncv: bool = True,
        use_time_recurrence: bool = True,
        use_level_memory: bool = True,
        straight_through_log_clip: bool = False,
        zero_init_heads: bool = False,
    ) -> None:
        super().__init__()
        self.straight_through_log_clip = straight_through_log_clip
        self.level = level
        self.groups = groups
        self.mode = UncertaintyMode.parse(uncertainty_mode)
        self.use_sncv = use_sncv
        self.use_time_recurrence = use_time_recurrence
        self.use_level_memory = use_level_memory
        # Re-expresses level-l parallaxes in pixels of level 3 so the network sees scale-free logs.
        self.log_scale = 2.0 ** (level - 3)
        self.refiner = ParallaxRefiner(self.input_channels, uncertainty_head_layers, zero_init_heads)

    @property
    def representation(self) -> UncertaintyRepresentation:
        """What differs between the uncertainty modes (the decoder's uncertainty outputs, the
        temporal prior's scaling): m4depthu.uncertainty_representation."""
        return self.mode.representation

    @property
    def input_channels(self) -> int:
        k = self.groups
        channels = (2 * PSCV_RANGE + 1) * k + 2
        channels += MEMORY_CHANNELS if self.use_level_memory else 0
        channels += (2 * SNCV_RANGE + 1) ** 2 * k if self.use_sncv else 0
        channels += 2 if self.use_time_recurrence else 0
        return channels

    def _upsampled_priors(self, coarser: dict[str, torch.Tensor] | None, like: torch.Tensor) -> dict[str, torch.Tensor]:
        batch, _, height, width = like.shape
        if coarser is None:
            ones = like.new_ones(batch, 1, height, width)
            return {
                "para": ones,
                "uncertainty_para": ones,
                "depth": ones * FIRST_FRAME_DEPTH,
                "other": like.new_zeros(batch, MEMORY_CHANNELS, height, width),
            }
        # One resize for the four maps (the resize is per channel, so the values are those of four).
        stacked = torch.cat([coarser["para"], coarser["uncertainty_para"], coarser["depth"], coarser["other"]], dim=1)
        para, uncertainty_para, depth, other = upsample_legacy_bilinear(stacked, (height, width)).split(
            [1, 1, 1, MEMORY_CHANNELS], dim=1
        )
        return {"para": para * 2.0, "uncertainty_para": uncertainty_para * 2.0, "depth": depth, "other": other}

    def _outputs(self, para, uncertainty_para, other, camera, motion) -> dict[str, torch.Tensor]:
        rel_uncertainty_para, conversion_input = self.representation.decoder_uncertainties(para, uncertainty_para)
        estimate = parallax_to_depth(para, conversion_input, *motion, mode=self.mode, camera=camera)
        return {
            "other": other,
            "para": para,
            "uncertainty_para": uncertainty_para,
            "rel_uncertainty_para": rel_uncertainty_para,
            "depth": estimate.depth,
            "rel_uncertainty_depth": estimate.rel_uncertainty_depth,
            "uncertainty_depth": estimate.uncertainty_depth,
            "accuracy_depth": estimate.accuracy_depth,
        }

    def forward(
        self,
        features: torch.Tensor,
        previous_features: torch.Tensor | None,
        coarser: dict[str, torch.Tensor] | None,
        previous_depth: torch.Tensor | None,
        previous_uncertainty: torch.Tensor | None,
        rotation: torch.Tensor,
        translation: torch.Tensor,
        focal: torch.Tensor,
        principal: torch.Tensor,
    ) -> dict[str, torch.Tensor]:
        """Estimate this level's parallax, depth and uncertainties for one frame.

        Args:
            features: (B, C, h, w) group-normalised features of the current frame.
            previous_features: (B, C, h, w) group-normalised features of frame t-1, or None on the
                first frame of a trajectory (then the refiner is skipped and the priors are returned).
            coarser: output dict of the coarser level (None at the coarsest level).
            previous_depth, previous_uncertainty: (B, 1, h, w) this level's depth (metres) and
                recurrent uncertainty (``recurrent_depth_uncertainty``) at t-1, or None.
            rotation (B, 4) quaternion or (B, 3, 3) matrix, translation (B, 3): motion t-1 -> t;
                focal, principal (B, 2): this level's intrinsics (f / 2^l, c / 2^l).
        """
        motion = (rotation, translation, focal, principal)
        priors = self._upsampled_priors(coarser, features)
        camera = virtual_camera(features.shape[-2], features.shape[-1], *motion)
        if previous_features is None:
            out = self._outputs(priors["para"], priors["uncertainty_para"], priors["other"], camera, motion)
            out["depth"] = priors["depth"]
            out["rel_uncertainty_depth"] = torch.ones_like(priors["depth"])
            out["uncertainty_depth"] = priors["depth"].detach()
            return out

        scale = self.log_scale
        inputs = [
            parallax_sweeping_cost_volume(
                features, previous_features, priors["para"], camera, principal, self.groups, PSCV_RANGE
            ),
            torch.log(priors["para"] * scale),
            torch.log(priors["uncertainty_para"] * scale),
        ]
        if self.use_level_memory:
            inputs.append(priors["other"])
        if self.use_sncv:
            inputs.append(spatial_neighbourhood_cost_volume(features, self.groups, SNCV_RANGE))
        if self.use_time_recurrence:
            prior = previous_depth_to_parallax(
                previous_depth, previous_uncertainty, translation, focal, principal, mode=self.mode
            )
            temporal = torch.cat([prior.parallax, prior.recurrent_uncertainty(self.mode)], dim=1)
            temporal = reproject(temporal, priors["depth"], *motion)
            inputs.append(torch.log(temporal[:, :1] * scale))
            inputs.append(torch.log(temporal[:, 1:] * self.representation.temporal_uncertainty_scale(scale)))
        refiner_input = torch.cat(inputs, dim=1)
        if FAST_PATHS.refiner_channels_last_on_cpu and refiner_input.device.type == "cpu":
            refiner_input = refiner_input.contiguous(memory_format=torch.channels_last)
        raw_para, memory, raw_uncertainty = self.refiner(refiner_input)
        para = torch.exp(clamp_log_output(raw_para, self.straight_through_log_clip)) / scale
        uncertainty_para = torch.exp(clamp_log_output(raw_uncertainty, self.straight_through_log_clip)) / scale
        return self._outputs(para, uncertainty_para, memory, camera, motion)
