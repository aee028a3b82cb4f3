"""Fitting a post-hoc calibration on pooled validation pixels.

Input: for every pooled pixel, its evaluated uncertainty u and the magnitude |L| of its
standardised error under the error model (m4depthu.calibration.error_model). Multiplying the
uncertainty by m divides |L| by m, so the observed coverage of the central interval of nominal
coverage p after calibration is ``mean(|L| <= m * k_p)`` with ``k_p = -log(1 - p)``.

* ``scale``: one m for all pixels, the one minimising the miscalibration area (mean |observed -
  nominal| over p = 0.01 ... 0.99), found by a grid search in log m then a finer one.
* ``monotone``: the pixels split into ``bins`` quantile bins of u, one m per bin fitted as above
  and placed at the bin's median log u; the calibrated log u' = log u + log m is then made
  increasing across bins (pool-adjacent-violators, weighted by pixel counts) and strictly so
  (slope at least ``MIN_SLOPE`` in log-log, so that float32 outputs keep distinct values), so that
  the map keeps the ranking (docs/metrics.md).
"""

from __future__ import annotations

import math

import torch

from m4depthu.calibration.uncertainty_map import UncertaintyCalibration

MIN_SLOPE = 0.05  # least d log u' / d log u of a monotone map
#: The calibration curve's nominal coverages: 0.01, 0.02, ..., 0.99.
CURVE_LEVELS: tuple[float, ...] = tuple(round(j / 100, 2) for j in range(1, 100))


def half_widths(levels: tuple[float, ...] = CURVE_LEVELS, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """``k_p = -log(1 - p)`` of each nominal coverage p (the bound on |L| of its central interval), (len(levels),)."""
    return -torch.log1p(-torch.tensor(levels, dtype=dtype))


def observed_coverage(
    sorted_abs_error: torch.Tensor, log_factor: float, levels: tuple[float, ...] = CURVE_LEVELS
) -> torch.Tensor:
    """Observed coverage at each nominal level after scaling the uncertainty by exp(log_factor).

    ``sorted_abs_error``: |L| of the pixels, 1-D ascending (float64).
    """
    bounds = half_widths(levels, sorted_abs_error.dtype) * math.exp(log_factor)
    inside = torch.searchsorted(sorted_abs_error, bounds, right=True)
    return inside.to(torch.float64) / max(sorted_abs_error.numel(), 1)


def miscalibration_area(observed: torch.Tensor, levels: tuple[float, ...] = CURVE_LEVELS) -> float:
    """Mean |observed - nominal| over the levels (the area between the curve and the diagonal)."""
    return float((observed - torch.tensor(levels, dtype=observed.dtype)).abs().mean())


def fit_log_scale(abs_error: torch.Tensor, span: float = 12.0) -> float:
    """Log m minimising the miscalibration area of ``|L| / m`` (see the module docstring)."""
    sorted_error = torch.sort(abs_error.double().reshape(-1)).values
    if sorted_error.numel() == 0:
        raise ValueError("cannot fit a calibration on zero pixels")
    best = 0.0
    for step, half in ((0.05, span), (0.001, 0.05)):
        grid = torch.arange(best - half, best + half + step / 2, step, dtype=torch.float64).tolist()
        best = min(grid, key=lambda lm: (miscalibration_area(observed_coverage(sorted_error, lm)), abs(lm)))
    return float(best)


def _pool_adjacent_violators(values: list[float], weights: list[float]) -> list[float]:
    """Weighted least-squares non-decreasing fit of ``values`` (isotonic regression)."""
    blocks: list[list[float]] = []  # [mean, weight, count]
    for v, w in zip(values, weights):
        blocks.append([v, w, 1])
        while len(blocks) > 1 and blocks[-2][0] > blocks[-1][0]:
            m2, w2, n2 = blocks.pop()
            m1, w1, n1 = blocks.pop()
            blocks.append([(m1 * w1 + m2 * w2) / (w1 + w2), w1 + w2, n1 + n2])
    out: list[float] = []
    for mean, _, count in blocks:
        out += [mean] * int(count)
    return out


def fit_calibration(
    uncertainty: torch.Tensor,
    abs_error: torch.Tensor,
    uncertainty_mode: str,
    method: str = "monotone",
    bins: int = 10,
    info: dict | None = None,
) -> UncertaintyCalibration:
    """Fit the calibration of one network on pooled pixels.

    Args:
        uncertainty: (N,) evaluated uncertainty u of the pooled pixels.
        abs_error: (N,) |L| of the same pixels under the uncalibrated model.
        method: "scale" or "monotone".
        bins: quantile bins of u for "monotone".
    """
    u = uncertainty.double().reshape(-1)
    e = abs_error.double().reshape(-1)
    if u.shape != e.shape:
        raise ValueError(f"uncertainty {tuple(u.shape)} and abs_error {tuple(e.shape)} differ in length")
    keep = torch.isfinite(u) & torch.isfinite(e) & (u > 0)
    u, e = u[keep], e[keep]
    if u.numel() < 100:
        raise ValueError(f"cannot fit a calibration on {u.numel()} usable pixels (need at least 100)")
    details = {"num_pixels": int(u.numel()), **(info or {})}
    if method == "scale":
        return UncertaintyCalibration(uncertainty_mode, [0.0], [fit_log_scale(e)], "scale", details)
    if method != "monotone":
        raise ValueError(f"calibration method={method!r}; expected 'scale' or 'monotone'")
    if bins < 1:
        raise ValueError(f"bins must be >= 1, got {bins}")
    log_u = torch.log(u)
    order = torch.argsort(log_u)
    knots, mapped, weights = [], [], []
    for chunk in torch.tensor_split(order, bins):
        if chunk.numel() == 0:
            continue
        x = float(torch.median(log_u[chunk]))
        if knots and x <= knots[-1]:  # many equal uncertainties: merge into the previous bin
            continue
        knots.append(x)
        mapped.append(x + fit_log_scale(e[chunk]))
        weights.append(float(chunk.numel()))
    mapped = _pool_adjacent_violators(mapped, weights)
    for k in range(1, len(mapped)):  # strictly increasing: ties would change the AuSE's ordering
        mapped[k] = max(mapped[k], mapped[k - 1] + MIN_SLOPE * (knots[k] - knots[k - 1]))
    return UncertaintyCalibration(uncertainty_mode, knots, [y - x for x, y in zip(knots, mapped)], "monotone", details)
