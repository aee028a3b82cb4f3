"""The depth distribution each M4Depth+U loss implies, per pixel (docs/metrics.md, "Calibration").

Both losses are Laplace negative log-likelihoods ``|e| / sigma + beta * log(sigma)`` (a proper
likelihood only for beta = 1; for beta < 1 the optimum is sigma = |e| / beta, so raw outputs are
over-dispersed by design, which post-hoc calibration corrects):

* **U_z** (``probabilistic``): depth ``z ~ Laplace(z_hat, sigma_z)``, sigma_z in metres
  (``outputs["uncertainty_depth"]``).
* **U_rho** (``relative``): parallax ``rho ~ Laplace(rho_hat, sigma_rho)`` with
  ``sigma_rho = r * rho_hat``, r = ``outputs["rel_uncertainty_para"]``; depth is the monotone
  (decreasing) image ``z = c + a / rho`` of the parallax (m4depthu.geometry.parallax). Writing
  ``d_hat = z_hat - c = a / rho_hat``, the network's relative depth uncertainty is
  ``Delta z = r * d_hat / z_hat``, so ``d_hat = z_hat * Delta z / r`` and c follow from the
  outputs alone (every full-resolution map is a nearest copy of the same level-1 pixel).

The standardised error L (``standardized_error``) is Laplace(0, 1)-distributed when the model is
calibrated; the central interval of coverage p is ``|L| <= -log(1 - p)``, mapped to depth by
``interval``; ``negative_log_likelihood`` is the density of the ground-truth depth (metres) under
the model (for U_rho: the parallax density times the Jacobian |d rho / d z|).

Shapes: every map (B, 1, H, W) or any common shape; depth in metres.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import NamedTuple

import torch

from m4depthu.uncertainty_mode import UncertaintyMode

TINY = 1e-12


def laplace_half_width(coverage: float) -> float:
    """k such that P(|L| <= k) = coverage for L ~ Laplace(0, 1): ``-log(1 - coverage)``."""
    if not 0.0 < coverage < 1.0:
        raise ValueError(f"coverage must be in (0, 1), got {coverage}")
    return -math.log1p(-coverage)


class DepthErrorModel(NamedTuple):
    """Per-pixel parameters of the predicted depth distribution.

    ``scale``: sigma_z in metres (probabilistic) or r = sigma_rho / rho_hat (relative, unitless).
    ``offset``: c in metres (relative; depth = c + d_hat * rho_hat / rho); zeros for probabilistic.
    """

    mode: UncertaintyMode
    depth: torch.Tensor
    scale: torch.Tensor
    offset: torch.Tensor

    @classmethod
    def from_outputs(cls, outputs: Mapping[str, torch.Tensor], mode: str) -> "DepthErrorModel":
        """From the network's full-resolution outputs (``M4DepthU.step``)."""
        mode = UncertaintyMode.parse(mode)
        depth = outputs["depth"].double()
        if mode is UncertaintyMode.PROBABILISTIC:
            return cls(mode, depth, outputs["uncertainty_depth"].double(), torch.zeros_like(depth))
        r = outputs["rel_uncertainty_para"].double()
        delta_z = outputs["rel_uncertainty_depth"].double()
        usable = r > TINY
        d_hat = torch.where(usable, depth * delta_z / torch.where(usable, r, torch.ones_like(r)), depth)
        return cls(mode, depth, r, depth - d_hat)

    def select(self, mask: torch.Tensor) -> "DepthErrorModel":
        """The pixels where ``mask`` is true, as 1-D tensors."""
        return DepthErrorModel(self.mode, self.depth[mask], self.scale[mask], self.offset[mask])

    def scaled(self, factor: torch.Tensor | float) -> "DepthErrorModel":
        """The same model with its uncertainty multiplied by ``factor`` (post-hoc calibration)."""
        return self._replace(scale=self.scale * factor)

    def standardized_error(self, depth_gt: torch.Tensor) -> torch.Tensor:
        """L with ``gt = model(L)``: (g - z_hat) / sigma_z, or the parallax error
        (rho_gt - rho_hat) / sigma_rho (positive when the ground truth is nearer)."""
        g = depth_gt.double()
        scale = self.scale.clamp(min=TINY)
        if self.mode is UncertaintyMode.PROBABILISTIC:
            return (g - self.depth) / scale
        d_hat = self.depth - self.offset
        d_gt = (g - self.offset).clamp(min=TINY)
        return (d_hat / d_gt - 1.0) / scale

    def interval(self, coverage: float) -> tuple[torch.Tensor, torch.Tensor]:
        """Central interval ``(lower, upper)`` in metres holding the depth with probability
        ``coverage``; ``lower >= 0``; for U_rho ``upper = inf`` where the parallax interval reaches 0."""
        k = laplace_half_width(coverage)
        if self.mode is UncertaintyMode.PROBABILISTIC:
            return (self.depth - k * self.scale).clamp(min=0.0), self.depth + k * self.scale
        d_hat = self.depth - self.offset
        lower = self.offset + d_hat / (1.0 + k * self.scale)
        shrink = 1.0 - k * self.scale
        upper = torch.where(shrink > 0, self.offset + d_hat / shrink.clamp(min=TINY), torch.full_like(d_hat, math.inf))
        return lower.clamp(min=0.0), upper

    def negative_log_likelihood(self, depth_gt: torch.Tensor) -> torch.Tensor:
        """-log p(gt) in nats, with the density over depth in metres (comparable across modes)."""
        g = depth_gt.double()
        magnitude = self.standardized_error(depth_gt).abs()
        scale = self.scale.clamp(min=TINY)
        if self.mode is UncertaintyMode.PROBABILISTIC:
            return math.log(2.0) + torch.log(scale) + magnitude
        # p_z(g) = p_rho(rho_g) * |d rho / d z|, rho = a / (z - c): |d rho / d z| = rho_hat d_hat / (g - c)^2
        d_hat = (self.depth - self.offset).clamp(min=TINY)
        d_gt = (g - self.offset).clamp(min=TINY)
        return math.log(2.0) + torch.log(scale) + magnitude - torch.log(d_hat) + 2.0 * torch.log(d_gt)
