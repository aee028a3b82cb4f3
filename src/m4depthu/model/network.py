"""M4Depth+U: joint depth and depth-uncertainty estimation from a moving camera with known motion.

Two ways to run it, which agree:

* ``forward`` (training): a whole sequence (B, T, ...) -> every frame's every-level outputs.
* ``step`` (streaming inference): one frame at a time with an explicit ``StreamingState`` that the
  caller keeps and resets on a new trajectory -> full-resolution depth and uncertainty.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import NamedTuple

import torch
from torch import nn

from m4depthu.calibration.uncertainty_map import UncertaintyCalibration
from m4depthu.geometry.camera import level_intrinsics
from m4depthu.geometry.resize import resize_nearest
from m4depthu.geometry.rotation import as_rotation_matrix
from m4depthu.model.encoder import DEFAULT_ENCODER_CHANNELS, FeaturePyramidEncoder
from m4depthu.model.feature_groups import feature_groups_for_level, normalize_feature_groups
from m4depthu.model.level import DecoderLevel, recurrent_depth_uncertainty
from m4depthu.uncertainty_mode import UncertaintyMode

LevelOutputs = list[dict[str, torch.Tensor]]  # one dict per level, finest (level 1) first


@dataclass(frozen=True)
class M4DepthUConfig:
    """Everything needed to rebuild the network (stored in checkpoints)."""

    levels: int = 6
    uncertainty_mode: str = "relative"  # "relative" = M4Depth+U_rho, "probabilistic" = M4Depth+U_z
    uncertainty_head_layers: int = 0  # internal value (the reference CLI's default 1 means 0 here)
    encoder_channels: tuple[int, ...] = field(default=DEFAULT_ENCODER_CHANNELS)
    use_dinl: bool = True
    use_sncv: bool = True
    use_time_recurrence: bool = True
    normalize_features: bool = True
    subdivide_features: bool = True
    use_level_memory: bool = True
    # Training only: the gradient passes the decoder heads' log clamp (model/level.py,
    # clamp_log_output); the network's outputs are the same either way.
    straight_through_log_clip: bool = False
    # Initialisation only: each decoder head's last conv starts at zero instead of the reference's
    # He-normal (model/refiner.py), so that the untrained network's output does not depend on the seed.
    zero_init_heads: bool = False

    def __post_init__(self) -> None:
        # A plain str (not the enum member): checkpoints must load with weights_only=True.
        object.__setattr__(self, "uncertainty_mode", UncertaintyMode.parse(self.uncertainty_mode).value)
        if not 1 <= self.levels <= len(self.encoder_channels):
            raise ValueError(f"levels={self.levels} needs 1..{len(self.encoder_channels)} encoder channel entries")
        object.__setattr__(self, "encoder_channels", tuple(int(c) for c in self.encoder_channels))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["encoder_channels"] = list(self.encoder_channels)
        return d


class LevelState(NamedTuple):
    """Temporal memory of one level: prepared features (B, C_l, h, w), depth and recurrent
    uncertainty (B, 1, h, w) of the previous frame."""

    features: torch.Tensor
    depth: torch.Tensor
    uncertainty: torch.Tensor


StreamingState = tuple[LevelState, ...]  # one entry per level, finest first


class M4DepthU(nn.Module):
    """The M4Depth+U network. Keyword arguments are those of ``M4DepthUConfig``."""

    def __init__(self, **config) -> None:
        super().__init__()
        self.config = M4DepthUConfig(**config)
        cfg = self.config
        channels = cfg.encoder_channels[: cfg.levels]
        self.encoder = FeaturePyramidEncoder(channels, use_dinl=cfg.use_dinl)
        self.groups = [feature_groups_for_level(level, cfg.subdivide_features) for level in range(1, cfg.levels + 1)]
        for level, (c, k) in enumerate(zip(channels, self.groups), start=1):
            if c % k:
                raise ValueError(f"level {level}: {c} channels cannot be split into {k} groups")
        self.levels = nn.ModuleList(
            DecoderLevel(
                level,
                groups,
                cfg.uncertainty_mode,
                cfg.uncertainty_head_layers,
                cfg.use_sncv,
                cfg.use_time_recurrence,
                cfg.use_level_memory,
                cfg.straight_through_log_clip,
                cfg.zero_init_heads,
            )
            for level, groups in enumerate(self.groups, start=1)
        )
        self.uncertainty_calibration: UncertaintyCalibration | None = None

    @property
    def uncertainty_mode(self) -> str:
        return self.config.uncertainty_mode

    def set_uncertainty_calibration(self, calibration: UncertaintyCalibration | None) -> None:
        """Apply ``calibration`` to the uncertainty outputs of ``step`` (None removes it).

        The temporal state keeps the raw uncertainty, which is what the network was trained with;
        training-mode ``forward`` is never calibrated.
        """
        if calibration is not None and calibration.mode != self.config.uncertainty_mode:
            raise ValueError(
                f"a calibration fitted for {calibration.mode.value!r} uncertainty cannot be applied to a "
                f"{self.config.uncertainty_mode!r} network"
            )
        self.uncertainty_calibration = calibration

    def _check_size(self, height: int, width: int) -> None:
        multiple = 2**self.config.levels
        if height % multiple or width % multiple:
            raise ValueError(
                f"input size {height}x{width} must be a multiple of 2^levels = {multiple} in both dimensions; "
                "resize the image (and scale the intrinsics) first, e.g. with m4depthu.inference.Predictor"
            )

    def encode(self, image: torch.Tensor) -> list[torch.Tensor]:
        """(N, 3, H, W) -> prepared (group-normalised) features per level, finest first."""
        self._check_size(image.shape[-2], image.shape[-1])
        features = self.encoder(image)
        if not self.config.normalize_features:
            return features
        return [normalize_feature_groups(f, k) for f, k in zip(features, self.groups)]

    def _decode(
        self,
        features: Sequence[torch.Tensor],
        previous: StreamingState | None,
        rotation: torch.Tensor,
        translation: torch.Tensor,
        focal: torch.Tensor,
        principal: torch.Tensor,
    ) -> LevelOutputs:
        outputs: list[dict[str, torch.Tensor] | None] = [None] * self.config.levels
        coarser = None
        rotation = as_rotation_matrix(rotation)  # once per frame, not at every level
        for index in reversed(range(self.config.levels)):
            level_focal, level_principal = level_intrinsics(focal, principal, index + 1)
            state = previous[index] if previous is not None else None
            coarser = self.levels[index](
                features[index],
                state.features if state is not None else None,
                coarser,
                state.depth if state is not None else None,
                state.uncertainty if state is not None else None,
                rotation,
                translation,
                level_focal,
                level_principal,
            )
            outputs[index] = coarser
        return outputs  # type: ignore[return-value]

    def _state_after(self, features: Sequence[torch.Tensor], outputs: LevelOutputs) -> StreamingState:
        mode = self.config.uncertainty_mode
        return tuple(LevelState(f, o["depth"], recurrent_depth_uncertainty(o, mode)) for f, o in zip(features, outputs))

    def forward(
        self,
        image: torch.Tensor,
        rotation: torch.Tensor,
        translation: torch.Tensor,
        focal: torch.Tensor,
        principal: torch.Tensor,
        new_traj: torch.Tensor | None = None,
    ) -> list[LevelOutputs]:
        """Training mode over whole sequences.

        Args:
            image: (B, T, 3, H, W) RGB; rotation (B, T, 4) quaternion (w, x, y, z) t-1 -> t;
                translation (B, T, 3) metres; focal, principal (B, 2) pixels at (H, W), shared by
                the T frames; new_traj (B, T) bool (only sample 0 is looked at, sequences are assumed
                synchronised; frame 0 always starts a trajectory).

        Returns:
            For each frame t, a list over levels (finest first) of dicts with the keys of
            ``LEVEL_OUTPUT_KEYS``: maps (B, 1, H/2^l, W/2^l) (``other``: 4 channels).
        """
        batch, frames = image.shape[:2]
        encoded = self.encode(image.flatten(0, 1))
        encoded = [f.view(batch, frames, *f.shape[1:]) for f in encoded]
        state: StreamingState | None = None
        sequence_outputs = []
        for t in range(frames):
            features = [f[:, t] for f in encoded]
            starts = t == 0 or (new_traj is not None and bool(new_traj[0, t]))
            outputs = self._decode(
                features, None if starts else state, rotation[:, t], translation[:, t], focal, principal
            )
            state = self._state_after(features, outputs)
            sequence_outputs.append(outputs)
        return sequence_outputs

    def step(
        self,
        image: torch.Tensor,
        rotation: torch.Tensor,
        translation: torch.Tensor,
        focal: torch.Tensor,
        principal: torch.Tensor,
        new_traj: bool,
        state: StreamingState | None,
    ) -> tuple[dict[str, torch.Tensor], StreamingState]:
        """Streaming inference on one frame.

        Args:
            image: (B, 3, H, W); rotation (B, 4); translation (B, 3); focal, principal (B, 2).
            new_traj: True on the first frame of a trajectory (the motion is then ignored and the
                estimate is the constant 1000 m prior).
            state: what the previous call returned (None allowed only with ``new_traj``).

        Returns:
            ``(outputs, state)``: full-resolution maps (B, 1, H, W) — see ``full_resolution_outputs`` —
            and the state to pass with the next frame.
        """
        if state is None and not new_traj:
            raise ValueError("step() without a state must start a trajectory (new_traj=True)")
        features = self.encode(image)
        outputs = self._decode(features, None if new_traj else state, rotation, translation, focal, principal)
        full = self.full_resolution_outputs(outputs[0], image.shape[-2:])
        if self.uncertainty_calibration is not None:
            full = self.uncertainty_calibration(full)
        return full, self._state_after(features, outputs)

    @staticmethod
    def full_resolution_outputs(finest: dict[str, torch.Tensor], size: Sequence[int]) -> dict[str, torch.Tensor]:
        """Level-1 outputs nearest-upsampled to the input size (B, 1, H, W), as the reference returns
        them: ``para`` x2 (full-resolution pixels), ``uncertainty_para`` not rescaled (a reference
        quirk), ``accuracy_depth`` minus 1 where ``rel_uncertainty_para == 0``."""
        size = (int(size[0]), int(size[1]))
        up = lambda x: resize_nearest(x, size)  # noqa: E731
        accuracy = finest["accuracy_depth"] - (finest["rel_uncertainty_para"] == 0).to(finest["accuracy_depth"].dtype)
        return {
            "depth": up(finest["depth"]),
            "para": up(finest["para"] * 2.0),
            "rel_uncertainty_depth": up(finest["rel_uncertainty_depth"]),
            "rel_uncertainty_para": up(finest["rel_uncertainty_para"]),
            "uncertainty_depth": up(finest["uncertainty_depth"]),
            "uncertainty_para": up(finest["uncertainty_para"]),
            "accuracy_depth": up(accuracy),
        }

    def prediction_uncertainty(self, outputs: dict[str, torch.Tensor]) -> torch.Tensor:
        """The uncertainty evaluated with depth: Delta z (relative, unitless) or sigma_z (metres)."""
        return recurrent_depth_uncertainty(outputs, self.config.uncertainty_mode)
