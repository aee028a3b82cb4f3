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

``DepthErrorModel`` holds the per-pixel parameters; each mode's formulas are methods of its
representation (``UncertaintyMode.representation``, m4depthu.uncertainty_representation).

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
    """K such that P(|L| <= k) = coverage for L ~ Laplace(0, 1): ``-log(1 - coverage)``."""
    if not 0.0 < coverage < 1.0:
        raise ValueError(f"coverage must be in (0, 1), got {coverage}")
    return -math.log1p(-coverage)


class DepthErrorModel(NamedTuple):
    """Per-pixel parameters of the predicted depth distribution.

    ``scale``: sigma_z in metres (probabilistic) or r = sigma_rho / rho_hat (relative, unitless).
    ``offset``: c in metres (relative; depth = c + d_hat * rho_hat / rho); zeros for probabilistic.
    What the parameters mean is the mode's: every method asks ``mode.representation``
    (m4depthu.uncertainty_representation) for its formulas.
    """

    mode: UncertaintyMode
    depth: torch.Tensor
    scale: torch.Tensor
    offset: torch.Tensor

    @classmethod
    def from_outputs(cls, outputs: Mapping[str, torch.Tensor], mode: str) -> "DepthErrorModel":
        """From the network's full-resolution outputs (``M4DepthU.step``)."""
        mode = UncertaintyMode.parse(mode)
        return cls(mode, *mode.representation.error_model_parameters(outputs))

    def select(self, mask: torch.Tensor) -> "DepthErrorModel":
        """The pixels where ``mask`` is true, as 1-D tensors."""
        return DepthErrorModel(self.mode, self.depth[mask], self.scale[mask], self.offset[mask])

    def scaled(self, factor: torch.Tensor | float) -> "DepthErrorModel":
        """The same model with its uncertainty multiplied by ``factor`` (post-hoc calibration)."""
        return self._replace(scale=self.scale * factor)

    def standardized_error(self, depth_gt: torch.Tensor) -> torch.Tensor:
        """L with ``gt = model(L)``: (g - z_hat) / sigma_z, or the parallax error
        (rho_gt - rho_hat) / sigma_rho (positive when the ground truth is nearer)."""
        return self.mode.representation.standardized_error(self, depth_gt)

    def interval(self, coverage: float) -> tuple[torch.Tensor, torch.Tensor]:
        """Central interval ``(lower, upper)`` in metres holding the depth with probability
        ``coverage``; ``lower >= 0``; for U_rho ``upper = inf`` where the parallax interval reaches 0."""
        return self.mode.representation.interval(self, laplace_half_width(coverage))

    def negative_log_likelihood(self, depth_gt: torch.Tensor) -> torch.Tensor:
        """-log p(gt) in nats, with the density over depth in metres (comparable across modes)."""
        return self.mode.representation.negative_log_likelihood(self, depth_gt)
