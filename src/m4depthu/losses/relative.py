"""L_rho, the M4Depth+U_rho strategy: Laplace likelihood of the linear parallax error."""

from __future__ import annotations

import torch

from m4depthu.losses.multilevel import MultiLevelLoss
from m4depthu.losses.targets import downscale_map, ground_truth_parallax, masked_mean
from m4depthu.uncertainty_mode import UncertaintyMode


class RelativeParallaxLoss(MultiLevelLoss):
    """``mean(|e| / (sigma + 1e-12) + beta * log(sigma + 1e-12))`` per level, with e the
    (stop-gradient) error of the parallax in level pixels and sigma the predicted parallax
    uncertainty, plus the log-depth L1 term."""

    uncertainty_mode = UncertaintyMode.RELATIVE

    def frame_targets(self, batch: dict, t: int) -> dict:
        frame = super().frame_targets(batch, t)
        para = ground_truth_parallax(
            batch["depth"][:, t],
            batch["rotation"][:, t],
            batch["translation"][:, t],
            batch["focal"],
            batch["principal"],
            self.min_depth,
            self.max_depth,
        )
        frame["parallax"] = para * frame["valid"]
        return frame

    def uncertainty_term(
        self, pred: dict, frame: dict, size: tuple[int, int], full_size: tuple[int, int]
    ) -> torch.Tensor:
        gt_para, mask = downscale_map(frame["parallax"], size, self.sparse_depth, frame.get("valid"))
        gt_para = gt_para * (size[0] / full_size[0])  # full-resolution pixels -> level pixels
        error = (gt_para - pred["para"].detach()).detach()
        sigma = pred["uncertainty_para"]
        return masked_mean(torch.abs(error) / (sigma + 1e-12) + self.beta * torch.log(sigma + 1e-12), mask)
