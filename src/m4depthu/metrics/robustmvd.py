"""AuSE as the Robust MVD benchmark computes it (lmb-freiburg/robustmvd, ``rmvd/eval/metrics.py``
``sparsification`` and ``multi_view_depth_evaluation.py`` ``_compute_uncertainty_metrics``).

Re-implemented from reading that code (nothing copied); what it does, per image:

* mask = [gt > 0] (& an optional prediction mask); rel_ae = |pred − gt| / gt on the mask
  (no epsilon), 0 elsewhere; n = number of mask pixels.
* ranking: pixels sorted by ``(u − min(u) + 1) · mask`` descending (min over the whole image,
  computed in the uncertainty's dtype — in float32 uncertainties closer than ~1e-7·(u − min + 1)
  become ties); the oracle ranking uses u = rel_ae.
* steps k_i = int((n / 100) · i), i = 0..99 (duplicates evaluated once); at each step the mean
  rel_ae of the pixels not yet removed, divided by the mean over all n pixels (points whose
  ratio is not finite, i.e. base error 0, are dropped); the points (k/n, ratio) are linearly
  interpolated (``np.interp``) at the 100 fractions 0, 0.01, …, 0.99.
* AuSE = Σ (curve_pred − curve_oracle) / 100 — **signed**, per image; NaN if a curve has
  ≤ 1 point.
* dataset value: mean over images of the per-image AuSE, NaN images skipped (pandas ``mean``);
  the mean curves likewise.

Differences from the paper's pooled AuSE (:class:`~m4depthu.metrics.sparsification.SparsificationAuSE`):
per image instead of pooled; normalised by the image's base error (curves start at 1);
100 steps up to 99 % instead of 999 bins up to 98 %; signed difference, sum/100 instead of
|·| mean × 980/999; AbsRel only, with gt in the denominator (no 1e-6).

Tie rule here: numpy's default (unstable) argsort followed by a flip has no defined tie order;
we use a stable ascending sort followed by a flip, i.e. among equal keys the pixel with the larger
flat (row-major) index is removed first. Sums are accumulated in float64 (the benchmark uses the
arrays' dtype, usually float32), so values can differ from the benchmark's by float32 rounding.
The benchmark's evaluation also clips predictions to [0.1, 100] m before all metrics
(``clip_pred_depth=True``): available here as ``clip_pred``.

:class:`RobustMVDMetrics` adds the benchmark's depth metrics of the same images (``m_rel_ae`` and
``thresh_inliers`` at 1.03 in ``rmvd/eval/metrics.py``, no alignment for a model given poses) and
this AuSE, with the benchmark's clip and masks (paper Table II, ``data=kitti_rmvd``).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor
from torchmetrics import Metric

RMVD_FRACTIONS: np.ndarray = np.linspace(0, 0.99, 100)


def _ranking(uncertainty: Tensor, mask: Tensor) -> Tensor:
    """Flat indices of the mask pixels, most uncertain first (benchmark key, our tie rule)."""
    u = uncertainty.flatten()
    m = mask.flatten()
    key = (u - u.min() + 1) * m.to(u.dtype)
    order = torch.flip(torch.sort(key, stable=True).indices, (0,))
    return order[: int(m.sum())]


def _curve(rel: Tensor, order: Tensor, n: int) -> np.ndarray:
    """Normalised sparsification curve at :data:`RMVD_FRACTIONS` for one ranking."""
    removed = rel.flatten()[order].to(torch.float64)
    csum = torch.cat([torch.zeros(1, dtype=torch.float64), torch.cumsum(removed.cpu(), 0)])
    total = csum[-1]
    # Python-float semantics of int((n / 100) * i), as in the benchmark.
    steps = sorted({int((n / 100) * i) for i in range(100)})
    k = torch.tensor(steps, dtype=torch.long)
    base = total / n
    with np.errstate(divide="ignore", invalid="ignore"):
        cur = ((total - csum[k]) / (n - k).to(torch.float64)).numpy()
        ratio = cur / base.item()
    x = k.numpy() / n
    keep = np.isfinite(ratio)
    if keep.sum() <= 1:
        return np.full(100, np.nan)
    return np.interp(RMVD_FRACTIONS, x[keep], ratio[keep])


def rmvd_sparsification(
    depth_est: Tensor,
    depth_gt: Tensor,
    uncertainty: Tensor,
    mask: Tensor | None = None,
) -> tuple[float, np.ndarray, np.ndarray]:
    """Robust MVD sparsification of one image.

    Args:
        depth_est: (H, W) predicted depth [m].
        depth_gt: (H, W) ground-truth depth [m], <= 0 = invalid.
        uncertainty: (H, W) predicted uncertainty (larger = less certain).
        mask: optional (H, W) bool, False = ignore the pixel.

    Returns:
        ``(ause, curve_pred, curve_oracle)``: signed AuSE (NaN when undefined) and the two
        (100,) curves (error ratio vs. :data:`RMVD_FRACTIONS`).
    """
    if depth_est.dim() != 2:
        raise ValueError(f"depth_est must have shape (H, W), got {tuple(depth_est.shape)}")
    for name, t in (("depth_gt", depth_gt), ("uncertainty", uncertainty)):
        if t.shape != depth_est.shape:
            raise ValueError(f"{name} shape {tuple(t.shape)} does not match depth_est shape {tuple(depth_est.shape)}")
    m = depth_gt > 0
    if mask is not None:
        if mask.shape != depth_est.shape:
            raise ValueError(f"mask shape {tuple(mask.shape)} does not match {tuple(depth_est.shape)}")
        m = m & mask.to(torch.bool)
    n = int(m.sum())
    if n == 0:
        nan = np.full(100, np.nan)
        return float("nan"), nan, nan.copy()
    rel = torch.where(m, (depth_est - depth_gt).abs() / torch.where(m, depth_gt, 1), 0)
    curve_pred = _curve(rel, _ranking(uncertainty, m), n)
    curve_oracle = _curve(rel, _ranking(rel, m), n)
    ause = float(np.sum(curve_pred - curve_oracle) / 100)
    return ause, curve_pred, curve_oracle


class RobustMVDAuSE(Metric):
    """Per-image, error-normalised AuSE of the Robust MVD benchmark (AbsRel), averaged over images.

    Not the paper's Table I AuSE (that is :class:`SparsificationAuSE`); this one is for
    comparing with the benchmark (paper Table II). ``update(depth_est, depth_gt, uncertainty,
    valid_mask=None)`` with (B, 1, H, W) tensors (gt <= 0 invalid). ``compute()`` returns
    ``{"RMVD_AuSE": mean over images with a finite value (NaN if none), "RMVD_AuSE_images":
    number of such images}``; :meth:`sparsification_curves` the mean curves.

    Args:
        clip_pred: ``(lo, hi)`` to clip predictions before the metric (the benchmark's default
            evaluation uses (0.1, 100)); None (default) = use predictions as given.

    States (sum-reduced): ``ause_sum``, ``n_finite``, ``curve_pred_sum`` (100,),
    ``curve_oracle_sum`` (100,), float64. The per-image work runs on CPU (one sort + cumsum
    per ranking; 100 interpolated points).
    """

    is_differentiable = False
    higher_is_better = False
    full_state_update = False

    ause_sum: Tensor
    n_finite: Tensor
    curve_pred_sum: Tensor
    curve_oracle_sum: Tensor

    def __init__(self, clip_pred: tuple[float, float] | None = None, **kwargs) -> None:
        super().__init__(**kwargs)
        self.clip_pred = clip_pred
        f64 = torch.float64
        self.add_state("ause_sum", default=torch.zeros((), dtype=f64), dist_reduce_fx="sum")
        self.add_state("n_finite", default=torch.zeros((), dtype=f64), dist_reduce_fx="sum")
        self.add_state("curve_pred_sum", default=torch.zeros(100, dtype=f64), dist_reduce_fx="sum")
        self.add_state("curve_oracle_sum", default=torch.zeros(100, dtype=f64), dist_reduce_fx="sum")

    def update(
        self,
        depth_est: Tensor,
        depth_gt: Tensor,
        uncertainty: Tensor,
        valid_mask: Tensor | None = None,
    ) -> None:
        """Add B images, all tensors (B, 1, H, W); depths in metres."""
        if depth_est.dim() != 4 or depth_est.shape[1] != 1:
            raise ValueError(f"depth_est must have shape (B, 1, H, W), got {tuple(depth_est.shape)}")
        est = depth_est.detach().cpu()
        if self.clip_pred is not None:
            est = est.clamp(self.clip_pred[0], self.clip_pred[1])
        gt, unc = depth_gt.detach().cpu(), uncertainty.detach().cpu()
        vm = None if valid_mask is None else valid_mask.detach().cpu()
        for b in range(est.shape[0]):
            ause, cp, co = rmvd_sparsification(est[b, 0], gt[b, 0], unc[b, 0], None if vm is None else vm[b, 0])
            if np.isfinite(ause):
                self.ause_sum += ause
                self.n_finite += 1
                self.curve_pred_sum += torch.from_numpy(cp).to(self.curve_pred_sum.device)
                self.curve_oracle_sum += torch.from_numpy(co).to(self.curve_oracle_sum.device)

    def compute(self) -> dict[str, Tensor]:
        return {"RMVD_AuSE": self.ause_sum / self.n_finite, "RMVD_AuSE_images": self.n_finite}

    def sparsification_curves(self) -> dict[str, Tensor]:
        """``{"fraction", "uncertainty", "oracle", "error"}``: (100,) float64 mean curves over
        the images with a finite AuSE (``error`` = uncertainty − oracle)."""
        with self.sync_context(
            dist_sync_fn=self.dist_sync_fn,
            should_sync=self._to_sync,
            should_unsync=self._should_unsync,
        ):
            cp = self.curve_pred_sum / self.n_finite
            co = self.curve_oracle_sum / self.n_finite
        return {
            "fraction": torch.from_numpy(RMVD_FRACTIONS.copy()),
            "uncertainty": cp,
            "oracle": co,
            "error": cp - co,
        }


#: The benchmark's prediction clip (``clip_pred_depth=True``) [m].
RMVD_CLIP: tuple[float, float] = (0.1, 100.0)
#: The benchmark's inlier threshold (``inliers103``).
RMVD_INLIER_THRESHOLD: float = 1.03


def rmvd_depth_metrics(depth_est: Tensor, depth_gt: Tensor) -> tuple[float, float]:
    """``(absrel, inliers103)`` of one image as the benchmark computes them (fractions, not %).

    mask = [gt > 0] (no upper depth limit, no crop); absrel = mean |e − g| / g over the mask;
    inliers = fraction of mask pixels with max(g/e, e/g) < 1.03 (e = 0 counts as an outlier).
    ``depth_est`` is used as given (clip it first, :data:`RMVD_CLIP`). NaN, NaN for an image
    without valid pixel. (The benchmark reports both ×100; Table II gives AbsRel as a fraction.)
    """
    m = depth_gt > 0
    n = int(m.sum())
    if n == 0:
        return float("nan"), float("nan")
    g = depth_gt[m].to(torch.float64)
    e = depth_est[m].to(torch.float64)
    absrel = float(((e - g).abs() / g).mean())
    ratio = torch.maximum(torch.where(e > 0, g / e, torch.full_like(g, float("inf"))), e / g)
    inliers = float(((ratio > 0) & (ratio < RMVD_INLIER_THRESHOLD)).to(torch.float64).mean())
    return absrel, inliers


class RobustMVDMetrics(Metric):
    """The Robust MVD benchmark's per-image metrics (AbsRel, inliers < 1.03, AuSE), averaged over images.

    As ``rmvd`` evaluates a model given poses and intrinsics: no alignment (no median scaling),
    predictions clipped to ``clip_pred`` (benchmark default (0.1, 100) m), ground truth valid where
    ``gt > 0`` (no 80 m limit, no Garg crop), each metric per image then the mean over the images
    where it is finite. The AuSE is :func:`rmvd_sparsification` of the clipped prediction.
    ``update(depth_est, depth_gt, uncertainty)`` with (B, 1, H, W) tensors at the ground truth's
    resolution; ``compute()`` returns ``RMVD_AbsRel``, ``RMVD_Inliers103``, ``RMVD_AuSE`` and
    ``RMVD_num_images`` (images with a valid pixel).
    """

    is_differentiable = False
    higher_is_better = False
    full_state_update = False

    def __init__(self, clip_pred: tuple[float, float] | None = RMVD_CLIP, **kwargs) -> None:
        super().__init__(**kwargs)
        self.clip_pred = clip_pred
        f64 = torch.float64
        for name in ("absrel_sum", "absrel_n", "inliers_sum", "inliers_n", "ause_sum", "ause_n"):
            self.add_state(name, default=torch.zeros((), dtype=f64), dist_reduce_fx="sum")

    def update(self, depth_est: Tensor, depth_gt: Tensor, uncertainty: Tensor) -> None:
        """Add B images, all (B, 1, H, W); depths in metres, gt <= 0 invalid."""
        if depth_est.dim() != 4 or depth_est.shape[1] != 1:
            raise ValueError(f"depth_est must have shape (B, 1, H, W), got {tuple(depth_est.shape)}")
        for name, t in (("depth_gt", depth_gt), ("uncertainty", uncertainty)):
            if t.shape != depth_est.shape:
                raise ValueError(
                    f"{name} shape {tuple(t.shape)} does not match depth_est shape {tuple(depth_est.shape)}"
                )
        est = depth_est.detach().cpu().float()
        if self.clip_pred is not None:
            est = est.clamp(self.clip_pred[0], self.clip_pred[1])
        gt, unc = depth_gt.detach().cpu().float(), uncertainty.detach().cpu().float()
        for b in range(est.shape[0]):
            absrel, inliers = rmvd_depth_metrics(est[b, 0], gt[b, 0])
            ause, _, _ = rmvd_sparsification(est[b, 0], gt[b, 0], unc[b, 0])
            for value, total, count in (
                (absrel, "absrel_sum", "absrel_n"),
                (inliers, "inliers_sum", "inliers_n"),
                (ause, "ause_sum", "ause_n"),
            ):
                if np.isfinite(value):
                    setattr(self, total, getattr(self, total) + value)
                    setattr(self, count, getattr(self, count) + 1)

    def compute(self) -> dict[str, Tensor]:
        return {
            "RMVD_AbsRel": self.absrel_sum / self.absrel_n,
            "RMVD_Inliers103": self.inliers_sum / self.inliers_n,
            "RMVD_AuSE": self.ause_sum / self.ause_n,
            "RMVD_num_images": self.absrel_n,
        }
