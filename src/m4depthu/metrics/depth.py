"""Eigen depth-error metrics averaged per image (evaluation.md §2).

Depth maps are ``(B, 1, H, W)`` tensors in metres; a ground-truth value of 0 marks an invalid
pixel. The reference averages every metric over the pixels of one image first and then over
images (not pixel-pooled); this module reproduces that, including its two quirks, each behind an
option whose default is the reference behaviour.
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import Tensor
from torchmetrics import Metric

EIGEN_METRIC_NAMES: tuple[str, ...] = (
    "AbsRel",
    "SqRel",
    "RMSE",
    "RMSE_log",
    "Delta1",
    "Delta2",
    "Delta3",
)

RmseLogMask = Literal["reference", "valid"]
EmptyImageRule = Literal["zero", "skip"]


def _check_depth_pair(depth_est: Tensor, depth_gt: Tensor) -> None:
    if depth_est.dim() != 4 or depth_est.shape[1] != 1:
        raise ValueError(f"depth_est must have shape (B, 1, H, W), got {tuple(depth_est.shape)}")
    if depth_gt.shape != depth_est.shape:
        raise ValueError(
            f"depth_gt shape {tuple(depth_gt.shape)} does not match depth_est shape {tuple(depth_est.shape)}"
        )


def eigen_per_image(
    depth_est: Tensor,
    depth_gt: Tensor,
    rmse_log_mask: RmseLogMask = "reference",
    eps: float = 1e-6,
) -> tuple[Tensor, Tensor]:
    """Per-image Eigen metrics.

    Args:
        depth_est: (B, 1, H, W) estimated depth [m] (already clipped by the caller, e.g. to
            [0.001, 80] in the test protocol).
        depth_gt: (B, 1, H, W) ground-truth depth [m], already multiplied by the validity mask
            (0 = invalid).
        rmse_log_mask: ``"reference"``: RMSE_log uses M_log = [log(y + eps) > eps], i.e. only
            pixels with gt > ~1.000001 m (the reference quirk); ``"valid"``: the same mask
            [y > eps] as the other metrics.
        eps: the 1e-6 of the reference (mask threshold, denominator and log offset).

    Returns:
        ``(values, n_pixels)``, both (B, 7) float64 in the order of :data:`EIGEN_METRIC_NAMES`:
        the per-image metric value (0 for an image without valid pixel for that metric) and the
        number of pixels the value was averaged over.
    """
    _check_depth_pair(depth_est, depth_gt)
    y = depth_gt.to(torch.float64).flatten(1)
    e = depth_est.to(torch.float64).flatten(1)
    mask = y > eps
    if rmse_log_mask == "reference":
        mask_log = torch.log(y + eps) > eps
    elif rmse_log_mask == "valid":
        mask_log = mask
    else:
        raise ValueError(f"rmse_log_mask must be 'reference' or 'valid', got {rmse_log_mask!r}")

    def mmean(x: Tensor, m: Tensor) -> Tensor:
        # where() rather than x*m: masked-out pixels may hold inf/NaN (e.g. y/e with e = 0).
        return torch.where(m, x, torch.zeros_like(x)).sum(1) / m.sum(1).clamp_min(1)

    diff = y - e
    abs_rel = mmean(diff.abs() / (y + eps), mask)
    sq_rel = mmean(diff**2 / (y + eps), mask)
    rmse = torch.sqrt(mmean(diff**2, mask))
    rmse_log = torch.sqrt(mmean((torch.log(y + eps) - torch.log(e + eps)) ** 2, mask_log))
    ratio = torch.maximum(y / e, e / y)
    deltas = [mmean((ratio < 1.25**k).to(torch.float64), mask) for k in (1, 2, 3)]
    values = torch.stack([abs_rel, sq_rel, rmse, rmse_log, *deltas], dim=1)
    n = mask.sum(1).to(torch.float64)
    n_pixels = torch.stack([n, n, n, mask_log.sum(1).to(torch.float64), n, n, n], dim=1)
    return values, n_pixels


class EigenDepthMetrics(Metric):
    """AbsRel, SqRel, RMSE, RMSE_log, δ<1.25, δ<1.25², δ<1.25³, averaged per image.

    ``update(depth_est, depth_gt)`` with (B, 1, H, W) tensors in metres, gt 0 = invalid (the
    caller applies the protocol's cut-off/clipping, see :mod:`m4depthu.evaluation.protocol`).
    ``compute()`` returns ``{name: scalar tensor}`` with the names of :data:`EIGEN_METRIC_NAMES`
    (the arithmetic mean over images of the per-image values) and ``num_images``.

    Args:
        rmse_log_mask: see :func:`eigen_per_image` (default ``"reference"``: RMSE_log ignores
            pixels with gt <= 1 m).
        empty_image: ``"zero"`` (reference, Keras ``Mean``): an image without valid pixel
            contributes 0 and still counts in the mean; ``"skip"``: such an image is left out of
            that metric's mean (decided per metric, e.g. an image whose gt is all <= 1 m is
            skipped for RMSE_log only).
        eps: the reference's 1e-6.

    States (all sum-reduced across processes): ``sums`` (7,) and ``counts`` (7,), float64.
    """

    is_differentiable = False
    higher_is_better = None
    full_state_update = False

    sums: Tensor
    counts: Tensor

    def __init__(
        self,
        rmse_log_mask: RmseLogMask = "reference",
        empty_image: EmptyImageRule = "zero",
        eps: float = 1e-6,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        if rmse_log_mask not in ("reference", "valid"):
            raise ValueError(f"rmse_log_mask must be 'reference' or 'valid', got {rmse_log_mask!r}")
        if empty_image not in ("zero", "skip"):
            raise ValueError(f"empty_image must be 'zero' or 'skip', got {empty_image!r}")
        self.rmse_log_mask = rmse_log_mask
        self.empty_image = empty_image
        self.eps = eps
        n = len(EIGEN_METRIC_NAMES)
        self.add_state("sums", default=torch.zeros(n, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("counts", default=torch.zeros(n, dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, depth_est: Tensor, depth_gt: Tensor) -> None:
        """Add B images: depth_est, depth_gt (B, 1, H, W) [m], gt 0 = invalid."""
        values, n_pixels = eigen_per_image(depth_est, depth_gt, self.rmse_log_mask, self.eps)
        if self.empty_image == "zero":
            counted = torch.ones_like(values)
        else:
            counted = (n_pixels > 0).to(values.dtype)
        self.sums += (values * counted).sum(0).to(self.sums.device)
        self.counts += counted.sum(0).to(self.counts.device)

    def compute(self) -> dict[str, Tensor]:
        """Mean over images of each metric (NaN for a metric that received no image), plus
        ``num_images``: the number of images in the AbsRel mean (all images with the default
        ``empty_image="zero"``)."""
        means = self.sums / self.counts  # 0/0 -> NaN when nothing was counted
        out = {name: means[k] for k, name in enumerate(EIGEN_METRIC_NAMES)}
        out["num_images"] = self.counts[0]
        return out
