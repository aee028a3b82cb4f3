"""Does the uncertainty mean what it claims? Calibration metrics under each loss's error model.

For every pooled pixel the error model of the network's mode (m4depthu.calibration.error_model:
Laplace on depth for U_z, Laplace on parallax mapped to depth for U_rho) gives a standardised
error L, the central depth interval of each nominal coverage and the likelihood of the ground
truth. Pooled over the same pixels as the AuSE (EvaluationProtocol):

* ``NLL``: mean negative log-likelihood of the gt depth, nats, density over metres;
* ``Coverage50/68/90/95``: observed fraction of pixels whose gt lies in the central interval of
  nominal coverage 50 / 68 / 90 / 95 %;
* ``MiscalibrationArea``: mean |observed - nominal| over the nominal coverages 0.01 ... 0.99
  (0 = calibrated; 0.5 at most);
* ``Width50/68/90/95``: sharpness, the mean width in metres of those intervals clipped to the
  evaluated depth range ``[min_depth, max_depth]`` (an unbounded U_rho interval counts up to
  max_depth); ``Unbounded90``: fraction of pixels whose 90 % interval has no upper bound.

All states are sums (``dist_reduce_fx="sum"``): constant memory, exact under DDP. Beside
``compute()``, :meth:`calibration_curve` and :meth:`coverage_by_depth` give the curves for the
reliability diagram and the coverage-by-depth plot.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from torch import Tensor
from torchmetrics import Metric

from m4depthu.calibration.error_model import DepthErrorModel, laplace_half_width
from m4depthu.calibration.fit import CURVE_LEVELS
from m4depthu.uncertainty_mode import UncertaintyMode

NOMINAL_COVERAGES: tuple[float, ...] = (0.5, 0.68, 0.9, 0.95)
DEPTH_RANGE_EDGES: tuple[float, ...] = (0.0, 5.0, 10.0, 20.0, 40.0, 80.0)
CALIBRATION_METRIC_NAMES: tuple[str, ...] = (
    "NLL",
    *(f"Coverage{round(p * 100)}" for p in NOMINAL_COVERAGES),
    "MiscalibrationArea",
    *(f"Width{round(p * 100)}" for p in NOMINAL_COVERAGES),
    "Unbounded90",
)


class CalibrationMetrics(Metric):
    """NLL, interval coverage, miscalibration area and sharpness of one network's uncertainty.

    ``update(outputs, depth_gt, valid_mask)``: ``outputs`` the network's maps (``depth``,
    ``uncertainty_depth`` for U_z; ``depth``, ``rel_uncertainty_depth``, ``rel_uncertainty_para``
    for U_rho), each (B, 1, H, W); ``depth_gt`` (B, 1, H, W) metres; ``valid_mask`` the pooled pixels.

    Args:
        uncertainty_mode: "relative" (U_rho) or "probabilistic" (U_z).
        min_depth, max_depth: the evaluated depth range (protocol: 1e-3, 80 m), for the widths.
        depth_range_edges: gt-depth bins of :meth:`coverage_by_depth` (metres, increasing).
        keep_pixels: also keep every pooled pixel's evaluated uncertainty and |L| (8 bytes per
            pixel, ``cat`` states) for fitting a post-hoc calibration: :meth:`pixels`.
    """

    is_differentiable = False
    higher_is_better = None
    full_state_update = False

    def __init__(
        self,
        uncertainty_mode: str,
        min_depth: float = 1e-3,
        max_depth: float = 80.0,
        depth_range_edges: Sequence[float] = DEPTH_RANGE_EDGES,
        keep_pixels: bool = False,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        self.mode = UncertaintyMode.parse(uncertainty_mode)
        edges = [float(e) for e in depth_range_edges]
        if len(edges) < 2 or any(b <= a for a, b in zip(edges, edges[1:])):
            raise ValueError(f"depth_range_edges must be increasing with at least 2 values, got {edges}")
        if not 0 <= min_depth < max_depth:
            raise ValueError(f"need 0 <= min_depth < max_depth, got {min_depth}, {max_depth}")
        self.min_depth, self.max_depth = float(min_depth), float(max_depth)
        self.edges = edges
        self.curve_half_widths = [laplace_half_width(p) for p in CURVE_LEVELS]
        self.nominal_half_widths = [laplace_half_width(p) for p in NOMINAL_COVERAGES]
        # Built once, moved with the metric (.to(device)); not part of its state_dict.
        self.register_buffer(
            "curve_half_width_table", torch.tensor(self.curve_half_widths, dtype=torch.float64), persistent=False
        )
        self.register_buffer("depth_inner_edges", torch.tensor(edges[1:-1], dtype=torch.float64), persistent=False)
        zeros = lambda *shape: torch.zeros(*shape, dtype=torch.float64)  # noqa: E731
        self.add_state("count", default=zeros(()), dist_reduce_fx="sum")
        self.add_state("nll_sum", default=zeros(()), dist_reduce_fx="sum")
        self.add_state("nll_count", default=zeros(()), dist_reduce_fx="sum")
        self.add_state("curve_inside", default=zeros(len(CURVE_LEVELS)), dist_reduce_fx="sum")
        self.add_state("nominal_inside", default=zeros(len(NOMINAL_COVERAGES)), dist_reduce_fx="sum")
        self.add_state("width_sum", default=zeros(len(NOMINAL_COVERAGES)), dist_reduce_fx="sum")
        self.add_state("unbounded90", default=zeros(()), dist_reduce_fx="sum")
        self.add_state("range_count", default=zeros(len(edges) - 1), dist_reduce_fx="sum")
        self.add_state("range_inside", default=zeros(len(edges) - 1, len(NOMINAL_COVERAGES)), dist_reduce_fx="sum")
        self.keep_pixels = keep_pixels
        if keep_pixels:
            self.add_state("pixel_uncertainty", default=[], dist_reduce_fx="cat")
            self.add_state("pixel_abs_error", default=[], dist_reduce_fx="cat")

    def update(self, outputs: Mapping[str, Tensor], depth_gt: Tensor, valid_mask: Tensor) -> None:
        shape = depth_gt.shape
        if depth_gt.dim() != 4 or shape[1] != 1:
            raise ValueError(f"depth_gt must have shape (B, 1, H, W), got {tuple(shape)}")
        if valid_mask.shape != shape:
            raise ValueError(f"valid_mask shape {tuple(valid_mask.shape)} does not match depth_gt shape {tuple(shape)}")
        model = DepthErrorModel.from_outputs(outputs, self.mode)
        evaluated = outputs[self.mode.evaluated_key]
        for name, t in (("depth", model.depth), ("uncertainty", model.scale)):
            if t.shape != shape:
                raise ValueError(f"outputs' {name} shape {tuple(t.shape)} does not match depth_gt shape {tuple(shape)}")
        mask = valid_mask.to(torch.bool)
        model = model.select(mask)
        g = depth_gt[mask].double()
        magnitude = model.standardized_error(g).abs()
        if self.keep_pixels:
            self.pixel_uncertainty.append(evaluated[mask].to(torch.float32))
            self.pixel_abs_error.append(magnitude.to(torch.float32))
        self.count += g.numel()
        nll = model.negative_log_likelihood(g)
        finite = torch.isfinite(nll)
        self.nll_sum += nll[finite].sum()
        self.nll_count += finite.sum()
        self.curve_inside += (magnitude[:, None] <= self.curve_half_width_table.to(g.device)[None, :]).sum(0)
        bins = torch.bucketize(g, self.depth_inner_edges.to(g.device))
        self.range_count += torch.bincount(bins, minlength=len(self.edges) - 1).double()
        for k, (p, half) in enumerate(zip(NOMINAL_COVERAGES, self.nominal_half_widths)):
            inside = magnitude <= half
            self.nominal_inside[k] += inside.sum()
            self.range_inside[:, k] += torch.bincount(bins, weights=inside.double(), minlength=len(self.edges) - 1)
            lower, upper = model.interval(p)
            if p == 0.9:
                self.unbounded90 += torch.isinf(upper).sum()
            width = upper.clamp(self.min_depth, self.max_depth) - lower.clamp(self.min_depth, self.max_depth)
            self.width_sum[k] += width.sum()

    def compute(self) -> dict[str, Tensor]:
        """The scalars of ``CALIBRATION_METRIC_NAMES`` (NaN without pixels) and ``CalibrationNumPixels``."""
        n = self.count
        nan = torch.tensor(float("nan"), dtype=torch.float64, device=n.device)
        safe = lambda x, d: x / d if d > 0 else nan  # noqa: E731
        out = {"NLL": safe(self.nll_sum, self.nll_count)}
        for k, p in enumerate(NOMINAL_COVERAGES):
            out[f"Coverage{round(p * 100)}"] = safe(self.nominal_inside[k], n)
        levels = torch.tensor(CURVE_LEVELS, dtype=torch.float64, device=n.device)
        out["MiscalibrationArea"] = ((self.curve_inside / n - levels).abs().mean()) if n > 0 else nan
        for k, p in enumerate(NOMINAL_COVERAGES):
            out[f"Width{round(p * 100)}"] = safe(self.width_sum[k], n)
        out["Unbounded90"] = safe(self.unbounded90, n)
        out["CalibrationNumPixels"] = n.clone()
        return out

    def pixels(self) -> tuple[Tensor, Tensor]:
        """``(uncertainty, abs_error)`` of every pooled pixel, 1-D float32 (needs ``keep_pixels``)."""
        if not self.keep_pixels:
            raise RuntimeError("CalibrationMetrics(keep_pixels=False) keeps no pixels")
        with self._synced():
            values = []
            for state in (self.pixel_uncertainty, self.pixel_abs_error):
                if isinstance(state, list):
                    state = torch.cat(state) if state else torch.zeros(0, device=self.device)
                values.append(state)
            return values[0], values[1]

    def _synced(self):
        return self.sync_context(
            dist_sync_fn=self.dist_sync_fn, should_sync=self._to_sync, should_unsync=self._should_unsync
        )

    def calibration_curve(self) -> dict[str, list[float]]:
        """``{"nominal": [0.01 ... 0.99], "observed": [...]}`` for the reliability diagram
        (synchronised across processes like ``compute()``)."""
        with self._synced():
            return self._curve()

    def _curve(self) -> dict[str, list[float]]:
        n = float(self.count)
        observed = (self.curve_inside / n).tolist() if n > 0 else [float("nan")] * len(CURVE_LEVELS)
        return {"nominal": list(CURVE_LEVELS), "observed": observed}

    def coverage_by_depth(self) -> list[dict[str, float]]:
        """One row per gt-depth range: ``depth_min``, ``depth_max``, ``num_pixels`` and the
        observed ``Coverage50/68/90/95`` (NaN for an empty range); synchronised like ``compute()``."""
        with self._synced():
            return self._by_depth()

    def _by_depth(self) -> list[dict[str, float]]:
        rows = []
        for r in range(len(self.edges) - 1):
            count = float(self.range_count[r])
            row = {"depth_min": self.edges[r], "depth_max": self.edges[r + 1], "num_pixels": count}
            for k, p in enumerate(NOMINAL_COVERAGES):
                row[f"Coverage{round(p * 100)}"] = float(self.range_inside[r, k]) / count if count else float("nan")
            rows.append(row)
        return rows
