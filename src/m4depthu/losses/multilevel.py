"""The common structure of the M4Depth+U losses: frames 1..T-1, every level, log-depth L1 term
plus a strategy-specific uncertainty term."""

from __future__ import annotations

import torch
from torch import nn

from m4depthu.losses.targets import downscale_map, masked_mean
from m4depthu.uncertainty_mode import UncertaintyMode


def level_weight(index: int) -> float:
    """Weight of level index i (0 = finest): 0.64 / 2^(i-1) = 1.28, 0.64, ..., 0.04.

    The paper writes 2^-l; the reference code uses these (2.56x larger, same ratio).
    """
    return 0.64 / 2 ** (index - 1)


class MultiLevelLoss(nn.Module):
    """Base class. Subclasses set ``uncertainty_mode`` and implement ``uncertainty_term``.

    Args:
        beta: weight of the log(sigma) term (reference code 0.05; the paper says 0.02).
        uncertainty_weight: weight of the whole uncertainty term.
        min_depth, max_depth: training depth range in metres (gt clipped to it).
        sparse_depth: ground truth is sparse LiDAR (block-mean downscaling). Either way a pixel
            without ground truth (depth 0) takes no part in any term (:func:`downscale_map`).
        straight_through_clip: False (reference): the predicted depth enters the log-depth term as
            ``log(clip(z, min_depth, max_depth))``, so a prediction outside the range gets no depth
            gradient at all; a network that starts by predicting beyond max_depth almost
            everywhere can stay there (docs/training.md, "The recipes").
            True: the same value, with the gradient of the unclipped log depth (straight-through),
            which pulls such predictions back into the range. Off in the paper presets.
    """

    uncertainty_mode: str = ""

    def __init__(
        self,
        beta: float = 0.05,
        uncertainty_weight: float = 1.0,
        min_depth: float = 0.01,
        max_depth: float = 200.0,
        sparse_depth: bool = False,
        uncertainty_mode: str | None = None,
        straight_through_clip: bool = False,
    ) -> None:
        super().__init__()
        if uncertainty_mode is not None and UncertaintyMode.parse(uncertainty_mode) != self.uncertainty_mode:
            raise ValueError(
                f"{type(self).__name__} trains the {str(self.uncertainty_mode)!r} uncertainty mode, "
                f"got uncertainty_mode={uncertainty_mode!r}"
            )
        if beta < 0 or uncertainty_weight < 0:
            raise ValueError(f"beta ({beta}) and uncertainty_weight ({uncertainty_weight}) must be >= 0")
        if not 0 < min_depth < max_depth:
            raise ValueError(f"need 0 < min_depth < max_depth, got {min_depth}, {max_depth}")
        self.beta = beta
        self.uncertainty_weight = uncertainty_weight
        self.min_depth = min_depth
        self.max_depth = max_depth
        self.sparse_depth = sparse_depth
        self.straight_through_clip = bool(straight_through_clip)

    def predicted_log_depth(self, depth: torch.Tensor) -> torch.Tensor:
        """Log of the predicted depth as the depth term sees it (see ``straight_through_clip``)."""
        clipped = self.log_depth(depth)
        if not self.straight_through_clip:
            return clipped
        raw = torch.log(torch.clamp(depth, min=1e-12))
        return raw + (clipped - raw).detach()

    def log_depth(self, depth: torch.Tensor) -> torch.Tensor:
        return torch.log(torch.clamp(depth, self.min_depth, self.max_depth))

    def uncertainty_term(
        self, pred: dict, frame: dict, size: tuple[int, int], full_size: tuple[int, int]
    ) -> torch.Tensor:
        raise NotImplementedError

    def frame_targets(self, batch: dict, t: int) -> dict:
        """Per-frame ground truth shared by all levels (subclasses may add entries)."""
        depth = batch["depth"][:, t]
        valid = depth > 0
        gt_depth = torch.clamp(depth, 0.0, self.max_depth)
        gt_log = self.log_depth(gt_depth) * valid
        return {"depth": gt_depth, "log_depth": gt_log, "valid": valid}

    def forward(self, outputs: list[list[dict]], batch: dict) -> dict[str, torch.Tensor]:
        """Loss of a training-mode forward.

        Args:
            outputs: the network's ``forward`` result (frames x levels, finest first).
            batch: the batch of sequences (``depth`` (B, T, 1, H, W), motion, intrinsics).

        Returns:
            ``{"loss", "depth_loss", "uncertainty_loss"}`` (scalars); the first frame is excluded.
        """
        frames = len(outputs)
        if frames < 2:
            raise ValueError("the loss needs sequences of at least 2 frames (frame 0 only initialises the recurrence)")
        full_size = tuple(batch["depth"].shape[-2:])
        depth_loss = batch["depth"].new_zeros(())
        uncertainty_loss = batch["depth"].new_zeros(())
        for t in range(1, frames):
            frame = self.frame_targets(batch, t)
            for index, pred in enumerate(outputs[t]):
                size = tuple(pred["depth"].shape[-2:])
                weight = level_weight(index) / (frames - 1)
                gt_log, mask = downscale_map(frame["log_depth"], size, self.sparse_depth, frame["valid"])
                depth_loss = depth_loss + weight * masked_mean(
                    torch.abs(gt_log - self.predicted_log_depth(pred["depth"])), mask
                )
                uncertainty_loss = uncertainty_loss + weight * self.uncertainty_term(pred, frame, size, full_size)
        total = depth_loss + self.uncertainty_weight * uncertainty_loss
        return {"loss": total, "depth_loss": depth_loss, "uncertainty_loss": uncertainty_loss}
