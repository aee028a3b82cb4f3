"""AuSE as computed for the M4Depth+U paper (evaluation.md §3): pixel-pooled over the whole set.

All pixels of all evaluated frames are pooled, sorted once per ordering, split into 999 equal
bins after dropping the first ``N mod 999`` sorted elements, and the curve stops after 980 bin
points (≈ 98 % removed). AuSE = mean over the 981 points of |S_unc − S_oracle| × 980 / 999.

This is *not* the Robust MVD benchmark's AuSE (per image, error-normalised, 100 steps): see
:class:`m4depthu.metrics.robustmvd.RobustMVDAuSE`.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch
from torch import Tensor
from torchmetrics import Metric
from torchmetrics.utilities.data import dim_zero_cat

AUSE_METRIC_NAMES: tuple[str, ...] = ("AbsRel", "RMSE_log", "Delta")

# Oracle sort direction per metric: larger AbsRel / squared-log errors are removed first;
# δ "errors" are accuracies (1 = good), so failures (0) are removed first.
_ORACLE_DESCENDING = {"AbsRel": True, "RMSE_log": True, "Delta": False}


def descending_stable_order(u: Tensor) -> Tensor:
    """Indices sorting ``u`` (1-D) in descending order, ties in index order (stable).

    Same result as ``torch.sort(u, descending=True, stable=True).indices`` (the tie rule:
    among equal values the earlier element comes first; -0.0 equals +0.0). On CPU this uses a
    single numpy sort of unique int64 keys (value bits << 32 | index), several times faster than
    torch's stable CPU sort; other devices use ``torch.sort``. ``u`` must not contain NaN.
    """
    if u.dim() != 1:
        raise ValueError(f"u must be 1-D, got shape {tuple(u.shape)}")
    n = u.numel()
    if u.device.type != "cpu" or u.dtype != torch.float32 or n >= 2**32:
        return torch.sort(u, descending=True, stable=True).indices
    a = (u.detach() + 0.0).numpy()  # + 0.0 maps -0.0 to +0.0
    bits = a.view(np.int32)
    # IEEE-754 float32 -> int32 with the same order: flip the 31 low bits of negative floats
    ordered = bits ^ ((bits >> 31) & np.int32(0x7FFFFFFF))
    key = ordered.astype(np.int64)
    np.negative(key, out=key)  # descending
    key <<= 32
    key += np.arange(n, dtype=np.int64)  # unique keys: ties resolved by index
    key.sort()
    key &= 0xFFFFFFFF
    return torch.from_numpy(key)


def _sorted_values(x: Tensor, descending: bool) -> Tensor:
    """Values of ``x`` (1-D) sorted; the order of equal values is irrelevant here."""
    if x.device.type != "cpu":
        return torch.sort(x, descending=descending).values
    v = np.sort(x.detach().numpy())
    return torch.from_numpy(v[::-1].copy() if descending else v)


def pixel_errors(g: Tensor, e: Tensor, eps: float = 1e-6) -> dict[str, Tensor]:
    """Per-pixel errors used by the AuSE, same shape as the inputs.

    Args:
        g: ground-truth depth [m] (clipped to [0.001, 80] by the protocol), any shape.
        e: estimated depth [m], same shape.

    Returns:
        ``{"AbsRel": |g−e|/(g+eps), "RMSE_log": (log(g+eps) − log(e+eps))², "Delta":
        [max(g/e, e/g) < 1.25] as float}`` in the dtype of ``g``.
    """
    if g.shape != e.shape:
        raise ValueError(f"gt shape {tuple(g.shape)} does not match estimate shape {tuple(e.shape)}")
    return {
        "AbsRel": (g - e).abs() / (g + eps),
        "RMSE_log": (torch.log(g + eps) - torch.log(e + eps)) ** 2,
        "Delta": (torch.maximum(g / e, e / g) < 1.25).to(g.dtype),
    }


def binned_sparsification_curve(
    sorted_err: Tensor,
    post: Callable[[Tensor], Tensor] | None = None,
    n_bins: int = 999,
    stop_fraction: float = 0.02,
    post_on_first_point: bool = False,
) -> tuple[Tensor, Tensor]:
    """Sparsification curve of errors already sorted "removed first" (reference §3.3).

    Args:
        sorted_err: (N,) per-pixel errors in removal order.
        post: applied to points 1.. (``torch.sqrt`` for RMSE_log); None = identity.
        n_bins: 999 in the reference.
        stop_fraction: 0.02 in the reference: the last ``int(stop_fraction * n_bins)`` bin
            points are not part of the curve.
        post_on_first_point: the reference does **not** apply ``post`` to point 0 (for RMSE_log
            point 0 is the mean squared log error). It cancels in the AuSE (identical in both
            curves) but matters for plots; True applies ``post`` there too.

    Returns:
        ``(removed_fraction, curve)``, both (1 + n_bins − int(stop_fraction·n_bins),) float64
        (981 points by default); NaN-filled when N < n_bins.
    """
    if sorted_err.dim() != 1:
        raise ValueError(f"sorted_err must be 1-D, got shape {tuple(sorted_err.shape)}")
    n_points = n_bins - int(stop_fraction * n_bins)
    n = sorted_err.numel()
    device = sorted_err.device
    if n < n_bins:
        nan = torch.full((n_points + 1,), float("nan"), dtype=torch.float64, device=device)
        return nan, nan.clone()
    rem = n % n_bins
    size = (n - rem) // n_bins
    first = sorted_err.sum(dtype=torch.float64) / n
    bin_sums = sorted_err[rem:].reshape(n_bins, size).sum(dim=1, dtype=torch.float64)
    # suffix[j] = sum of bins j..n_bins-1; the mean of equal-size bin means equals this / count.
    suffix = torch.flip(torch.cumsum(torch.flip(bin_sums, (0,)), 0), (0,))
    j = torch.arange(n_points, dtype=torch.float64, device=device)
    means = suffix[:n_points] / ((n_bins - j) * size)
    if post is not None:
        means = post(means)
        if post_on_first_point:
            first = post(first)
    curve = torch.cat([first.reshape(1), means])
    fraction = torch.cat([torch.zeros(1, dtype=torch.float64, device=device), (rem + j * size) / n])
    return fraction, curve


def pooled_ause(
    err: Tensor,
    uncertainty: Tensor,
    oracle_descending: bool,
    post: Callable[[Tensor], Tensor] | None = None,
    n_bins: int = 999,
    stop_fraction: float = 0.02,
    unc_order: Tensor | None = None,
    post_on_first_point: bool = False,
) -> tuple[Tensor, dict[str, Tensor]]:
    """Pooled AuSE of one error type.

    Args:
        err: (N,) per-pixel errors of all pooled pixels.
        uncertainty: (N,) uncertainties (larger = less certain, removed first).
        oracle_descending: oracle sort direction (True for errors, False for δ accuracies).
        unc_order: optional precomputed :func:`descending_stable_order` of ``uncertainty``, to
            share one sort between the three error types.

    Ties are broken by a stable sort: among equal uncertainties the pixel accumulated first is
    removed first, so the value is identical on every run and device.

    Returns:
        ``(ause, curves)``: ``ause`` a float64 scalar (NaN if N < n_bins) and ``curves`` a dict
        with ``fraction``, ``uncertainty`` and ``oracle`` (981,) float64 tensors.
    """
    if err.shape != uncertainty.shape or err.dim() != 1:
        raise ValueError(
            f"err and uncertainty must be 1-D of equal length, got {tuple(err.shape)} and {tuple(uncertainty.shape)}"
        )
    if unc_order is None:
        unc_order = descending_stable_order(uncertainty)
    oracle_sorted = _sorted_values(err, oracle_descending)
    frac, s_oracle = binned_sparsification_curve(oracle_sorted, post, n_bins, stop_fraction, post_on_first_point)
    _, s_unc = binned_sparsification_curve(err[unc_order], post, n_bins, stop_fraction, post_on_first_point)
    n_points = s_unc.numel() - 1
    ause = (s_unc - s_oracle).abs().mean() * (n_points / n_bins)
    return ause, {"fraction": frac, "uncertainty": s_unc, "oracle": s_oracle}


class SparsificationAuSE(Metric):
    """Pixel-pooled AuSE of the M4Depth+U paper for AbsRel, RMSE_log and δ<1.25.

    ``update(depth_est, depth_gt, uncertainty, valid_mask)`` with (B, 1, H, W) tensors: the
    protocol's clipped estimate e and gt g [m], the uncertainty u (any unit, larger = less
    certain) and a boolean mask of the pixels to pool. ``compute()`` returns
    ``{"AuSE_AbsRel", "AuSE_RMSE_log", "AuSE_Delta", "AuSE_num_pixels"}`` (float64 scalars; the
    AuSE are NaN when fewer than ``n_bins`` pixels were pooled, as in the reference).
    :meth:`sparsification_curves` returns the curves for plotting.

    Args:
        n_bins: 999 (reference).
        stop_fraction: 0.02 (reference): 980 bin points + point 0.
        eps: 1e-6 (reference) in the per-pixel errors.
        post_on_first_point: see :func:`binned_sparsification_curve` (reference: False).

    States: ``gt``, ``est``, ``unc`` — lists of 1-D float32 tensors of the pooled pixels,
    concatenated across processes (``dist_reduce_fx="cat"``, rank order). Memory: 12 bytes per
    pooled pixel (plus temporaries of ~3× that in compute()).
    """

    is_differentiable = False
    higher_is_better = False
    full_state_update = False

    gt: list[Tensor]
    est: list[Tensor]
    unc: list[Tensor]

    def __init__(
        self,
        n_bins: int = 999,
        stop_fraction: float = 0.02,
        eps: float = 1e-6,
        post_on_first_point: bool = False,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        if n_bins < 1:
            raise ValueError(f"n_bins must be >= 1, got {n_bins}")
        if not 0.0 <= stop_fraction < 1.0:
            raise ValueError(f"stop_fraction must be in [0, 1), got {stop_fraction}")
        self.n_bins = n_bins
        self.stop_fraction = stop_fraction
        self.eps = eps
        self.post_on_first_point = post_on_first_point
        self.add_state("gt", default=[], dist_reduce_fx="cat")
        self.add_state("est", default=[], dist_reduce_fx="cat")
        self.add_state("unc", default=[], dist_reduce_fx="cat")

    def update(self, depth_est: Tensor, depth_gt: Tensor, uncertainty: Tensor, valid_mask: Tensor) -> None:
        """Pool the pixels where ``valid_mask`` is true (all tensors (B, 1, H, W))."""
        shape = depth_est.shape
        if depth_est.dim() != 4 or shape[1] != 1:
            raise ValueError(f"depth_est must have shape (B, 1, H, W), got {tuple(shape)}")
        for name, t in (("depth_gt", depth_gt), ("uncertainty", uncertainty), ("valid_mask", valid_mask)):
            if t.shape != shape:
                raise ValueError(f"{name} shape {tuple(t.shape)} does not match depth_est shape {tuple(shape)}")
        m = valid_mask.to(torch.bool)
        self.gt.append(depth_gt[m].to(torch.float32))
        self.est.append(depth_est[m].to(torch.float32))
        self.unc.append(uncertainty[m].to(torch.float32))

    def _pooled(self) -> tuple[Tensor, Tensor, Tensor]:
        def cat(x: list[Tensor] | Tensor) -> Tensor:
            if isinstance(x, list) and len(x) == 0:
                return torch.zeros(0, dtype=torch.float32, device=self.device)
            return dim_zero_cat(x)

        return cat(self.gt), cat(self.est), cat(self.unc)

    def _all(self) -> dict[str, tuple[Tensor, dict[str, Tensor]]]:
        g, e, u = self._pooled()
        errs = pixel_errors(g, e, self.eps)
        order = descending_stable_order(u)
        out = {}
        for name in AUSE_METRIC_NAMES:
            out[name] = pooled_ause(
                errs[name],
                u,
                oracle_descending=_ORACLE_DESCENDING[name],
                post=torch.sqrt if name == "RMSE_log" else None,
                n_bins=self.n_bins,
                stop_fraction=self.stop_fraction,
                unc_order=order,
                post_on_first_point=self.post_on_first_point,
            )
        return out

    @property
    def num_pixels(self) -> int:
        """Number of pixels pooled so far on this process."""
        if isinstance(self.gt, Tensor):
            return int(self.gt.numel())
        return int(sum(t.numel() for t in self.gt))

    def compute(self) -> dict[str, Tensor]:
        """``{"AuSE_AbsRel", "AuSE_RMSE_log", "AuSE_Delta"}`` (float64 scalars) and
        ``AuSE_num_pixels`` (pooled pixel count, over all processes)."""
        out: dict[str, Tensor] = {f"AuSE_{k}": v[0] for k, v in self._all().items()}
        out["AuSE_num_pixels"] = torch.tensor(float(self.num_pixels), dtype=torch.float64)
        return out

    def sparsification_curves(self) -> dict[str, dict[str, Tensor]]:
        """Per metric (``AbsRel``, ``RMSE_log``, ``Delta``): ``{"fraction", "uncertainty",
        "oracle"}``, each (981,) float64: removed fraction of the pooled pixels, curve of the
        uncertainty ordering, curve of the oracle ordering (RMSE_log points ≥ 1 are sqrt'd; δ
        curves are accuracies). Paper Fig. 3 plots ``uncertainty − oracle``. Synchronised
        across processes like ``compute()``.
        """
        with self.sync_context(
            dist_sync_fn=self.dist_sync_fn,
            should_sync=self._to_sync,
            should_unsync=self._should_unsync,
        ):
            out = self._all()
        return {k: v[1] for k, v in out.items()}
