"""L_z, the M4Depth+U_z baseline: Laplace likelihood of the linear depth error."""

from __future__ import annotations

import torch

from m4depthu.losses.multilevel import MultiLevelLoss
from m4depthu.losses.targets import downscale_map, masked_mean
from m4depthu.uncertainty_mode import UncertaintyMode


class ProbabilisticDepthLoss(MultiLevelLoss):
    """``mean(sg(e_z) / sigma_z + beta * log(sigma_z))`` over pixels whose gt is below
    ``max_depth``, with e_z the linear depth error scaled by h/H as in the reference code (the
    paper's formula has no such factor) and sigma_z the predicted depth uncertainty (metres).

    ``linear_clip`` is the clip of the linear depths (the reference uses 2 x 200 = 400 m).
    """

    uncertainty_mode = UncertaintyMode.PROBABILISTIC

    def __init__(self, *args, linear_clip: float = 400.0, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.linear_clip = linear_clip

    def uncertainty_term(
        self, pred: dict, frame: dict, size: tuple[int, int], full_size: tuple[int, int]
    ) -> torch.Tensor:
        linear = lambda d: torch.clamp(d, self.min_depth, self.linear_clip)  # noqa: E731
        valid = frame.get("valid")
        gt = linear(frame["depth"]) if valid is None else linear(frame["depth"]) * valid
        gt_linear, mask = downscale_map(gt, size, self.sparse_depth, valid)
        error = (torch.abs(gt_linear - linear(pred["depth"])) * (size[0] / full_size[0])).detach()
        sigma = pred["uncertainty_depth"]
        near = (gt_linear < self.max_depth).to(sigma.dtype)
        return masked_mean(error / sigma + self.beta * torch.log(sigma), mask * near)
