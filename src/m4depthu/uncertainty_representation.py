"""What each uncertainty mode does with its uncertainty: one class per mode, the one extension point.

``UncertaintyMode`` (m4depthu.uncertainty_mode) names a mode; its ``representation`` is the
instance of this module's class for it, which holds everything that differs between the modes:

* the decoder's two forms of its head's parallax uncertainty (``decoder_uncertainties``) and the
  log-input scaling of the temporal prior's uncertainty (``temporal_uncertainty_scale``);
* the conversion of a parallax and its uncertainty into depth and depth uncertainty
  (``depth_estimate``) and of the previous frame's depth uncertainty into a parallax uncertainty
  (``previous_parallax``, ``recurrent_parallax_uncertainty``);
* the per-pixel depth distribution the mode's loss implies (``error_model_parameters``,
  ``standardized_error``, ``interval``, ``negative_log_likelihood``; docs/metrics.md, "Calibration");
* its names: the evaluated output key, its unit, the Table I label.

The formulas themselves are geometry and stay in m4depthu.geometry.parallax; a class only picks
and combines them. The training strategy of a mode is its loss class (m4depthu.losses), which
names its mode in ``uncertainty_mode``.

Adding a mode: a member of ``UncertaintyMode``, a subclass of ``UncertaintyRepresentation``
here, its entry in ``REPRESENTATIONS`` and a loss class with ``uncertainty_mode`` set to it.

Shapes: maps (B, 1, H, W) (the error model: any common shape); depth in metres, parallax in
pixels of the map.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import TYPE_CHECKING

import torch

from m4depthu.calibration.error_model import TINY
from m4depthu.geometry.parallax import (
    DepthEstimate,
    ParallaxEstimate,
    PreviousParallax,
    VirtualCamera,
    inverse_parallax_depth_uncertainty,
    inverse_parallax_previous_uncertainty,
    parallax_depth,
    relative_depth_uncertainty,
    relative_previous_parallax_uncertainty,
)
from m4depthu.uncertainty_mode import UncertaintyMode

if TYPE_CHECKING:
    from m4depthu.calibration.error_model import DepthErrorModel


class UncertaintyRepresentation(ABC):
    """The behaviour of one uncertainty mode (module docstring). Stateless: one instance per mode."""

    mode: UncertaintyMode
    evaluated_key: str  # the network output the paper evaluates (and the temporal recurrence carries)
    unit: str  # axis label of the evaluated uncertainty
    method_label: str  # Table I name of a network trained in this mode

    # ------------------------------------------------------------------------------ decoder
    @abstractmethod
    def decoder_uncertainties(
        self, para: torch.Tensor, uncertainty_para: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(rel_uncertainty_para, conversion_input)`` of a decoder level's parallax ``para``
        (pixels) and its head's uncertainty ``uncertainty_para``: the relative parallax
        uncertainty it outputs and the uncertainty ``depth_estimate`` takes."""

    @abstractmethod
    def temporal_uncertainty_scale(self, scale: float) -> float:
        """Factor on the temporal prior's uncertainty before its log enters the refiner, for a
        level whose parallaxes are multiplied by ``scale`` (pixels of level 3)."""

    # ------------------------------------------------------------------------------ parallax <-> depth
    @abstractmethod
    def depth_estimate(self, parallax: torch.Tensor, uncertainty: torch.Tensor, camera: VirtualCamera) -> DepthEstimate:
        """Depth and depth uncertainty of a parallax map (pixels) and its uncertainty in this
        mode's form (``conversion_input``); the depth inside the uncertainty conversion is detached."""

    @abstractmethod
    def previous_parallax(self, previous: PreviousParallax, previous_uncertainty: torch.Tensor) -> ParallaxEstimate:
        """The previous frame's depth as parallax with its uncertainty, from its recurrent depth
        uncertainty ``previous_uncertainty`` (``evaluated_key``'s map of frame t-1); detached."""

    @abstractmethod
    def recurrent_parallax_uncertainty(self, prior: ParallaxEstimate) -> torch.Tensor:
        """The parallax uncertainty channel the temporal prior feeds forward."""

    # ------------------------------------------------------------------------------ error model
    @abstractmethod
    def error_model_parameters(
        self, outputs: Mapping[str, torch.Tensor]
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(depth, scale, offset)`` in float64 of ``DepthErrorModel`` from the network's
        full-resolution outputs (``M4DepthU.step``)."""

    @abstractmethod
    def standardized_error(self, model: DepthErrorModel, depth_gt: torch.Tensor) -> torch.Tensor:
        """L with ``gt = model(L)``, Laplace(0, 1)-distributed when the model is calibrated."""

    @abstractmethod
    def interval(self, model: DepthErrorModel, half_width: float) -> tuple[torch.Tensor, torch.Tensor]:
        """``(lower, upper)`` depths (metres, ``lower >= 0``) where ``|L| <= half_width``."""

    @abstractmethod
    def negative_log_likelihood(self, model: DepthErrorModel, depth_gt: torch.Tensor) -> torch.Tensor:
        """-log p(gt) in nats, with the density over depth in metres (comparable across modes)."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class RelativeUncertainty(UncertaintyRepresentation):
    """M4Depth+U_rho: the head outputs a parallax uncertainty sigma_rho (pixels), used as the relative
    parallax uncertainty ``Delta rho = sigma_rho / rho``; depth uncertainty ``Delta z`` is relative
    (unitless); the loss is a Laplace likelihood on the parallax."""

    mode = UncertaintyMode.RELATIVE
    evaluated_key = "rel_uncertainty_depth"
    unit = "Δz, relative [–]"
    method_label = "M4Depth+U_rho"

    def decoder_uncertainties(
        self, para: torch.Tensor, uncertainty_para: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        rel_uncertainty_para = uncertainty_para / para.detach()
        return rel_uncertainty_para, rel_uncertainty_para

    def temporal_uncertainty_scale(self, scale: float) -> float:
        return 1.0  # Delta rho is unitless: the same at every level

    def depth_estimate(self, parallax: torch.Tensor, uncertainty: torch.Tensor, camera: VirtualCamera) -> DepthEstimate:
        depth = parallax_depth(parallax, camera)
        rel = relative_depth_uncertainty(uncertainty, depth.detach(), camera)
        return DepthEstimate(depth, rel, rel * depth, 1.0 / (1.0 + rel))

    def previous_parallax(self, previous: PreviousParallax, previous_uncertainty: torch.Tensor) -> ParallaxEstimate:
        rho = previous.parallax
        rel = relative_previous_parallax_uncertainty(previous, previous_uncertainty)
        return ParallaxEstimate(rho, rel, rel * rho, 1.0 / (1.0 + rel))

    def recurrent_parallax_uncertainty(self, prior: ParallaxEstimate) -> torch.Tensor:
        return prior.rel_uncertainty_parallax

    # Parallax rho ~ Laplace(rho_hat, r rho_hat) with r = rel_uncertainty_para; depth z = c + a / rho.
    # With d_hat = z_hat - c = a / rho_hat and Delta z = r d_hat / z_hat, d_hat = z_hat Delta z / r:
    # the offset c follows from the outputs alone.
    def error_model_parameters(
        self, outputs: Mapping[str, torch.Tensor]
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        depth = outputs["depth"].double()
        r = outputs["rel_uncertainty_para"].double()
        delta_z = outputs["rel_uncertainty_depth"].double()
        usable = r > TINY
        d_hat = torch.where(usable, depth * delta_z / torch.where(usable, r, torch.ones_like(r)), depth)
        return depth, r, depth - d_hat

    def standardized_error(self, model: DepthErrorModel, depth_gt: torch.Tensor) -> torch.Tensor:
        # the parallax error (rho_gt - rho_hat) / sigma_rho: positive when the ground truth is nearer
        g = depth_gt.double()
        scale = model.scale.clamp(min=TINY)
        d_hat = model.depth - model.offset
        d_gt = (g - model.offset).clamp(min=TINY)
        return (d_hat / d_gt - 1.0) / scale

    def interval(self, model: DepthErrorModel, half_width: float) -> tuple[torch.Tensor, torch.Tensor]:
        # upper = inf where the parallax interval reaches 0
        k = half_width
        d_hat = model.depth - model.offset
        lower = model.offset + d_hat / (1.0 + k * model.scale)
        shrink = 1.0 - k * model.scale
        upper = torch.where(shrink > 0, model.offset + d_hat / shrink.clamp(min=TINY), torch.full_like(d_hat, math.inf))
        return lower.clamp(min=0.0), upper

    def negative_log_likelihood(self, model: DepthErrorModel, depth_gt: torch.Tensor) -> torch.Tensor:
        # p_z(g) = p_rho(rho_g) |d rho / d z|, rho = a / (z - c): |d rho / d z| = rho_hat d_hat / (g - c)^2
        g = depth_gt.double()
        magnitude = self.standardized_error(model, depth_gt).abs()
        scale = model.scale.clamp(min=TINY)
        d_hat = (model.depth - model.offset).clamp(min=TINY)
        d_gt = (g - model.offset).clamp(min=TINY)
        return math.log(2.0) + torch.log(scale) + magnitude - torch.log(d_hat) + 2.0 * torch.log(d_gt)


class ProbabilisticUncertainty(UncertaintyRepresentation):
    """M4Depth+U_z: the head outputs sigma_zeta, the standard deviation of the inverse parallax;
    depth uncertainty sigma_z is in metres; the loss is a Laplace likelihood on the linear depth."""

    mode = UncertaintyMode.PROBABILISTIC
    evaluated_key = "uncertainty_depth"
    unit = "σ_z [m]"
    method_label = "M4Depth+U_z"

    def decoder_uncertainties(
        self, para: torch.Tensor, uncertainty_para: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        return uncertainty_para * para.detach(), uncertainty_para

    def temporal_uncertainty_scale(self, scale: float) -> float:
        return scale  # sigma_zeta scales with the level's pixels, as the parallax does

    def depth_estimate(self, parallax: torch.Tensor, uncertainty: torch.Tensor, camera: VirtualCamera) -> DepthEstimate:
        depth = parallax_depth(parallax, camera)
        sigma_z = inverse_parallax_depth_uncertainty(uncertainty, camera)
        return DepthEstimate(depth, sigma_z / depth.detach(), sigma_z, 1.0 / (1.0 + sigma_z / depth))

    def previous_parallax(self, previous: PreviousParallax, previous_uncertainty: torch.Tensor) -> ParallaxEstimate:
        sigma_zeta = inverse_parallax_previous_uncertainty(previous, previous_uncertainty)
        rel = sigma_zeta * previous.parallax
        return ParallaxEstimate(previous.parallax, rel, sigma_zeta, 1.0 / (1.0 + rel))

    def recurrent_parallax_uncertainty(self, prior: ParallaxEstimate) -> torch.Tensor:
        return prior.uncertainty_parallax

    # Depth z ~ Laplace(z_hat, sigma_z), sigma_z = uncertainty_depth; no offset.
    def error_model_parameters(
        self, outputs: Mapping[str, torch.Tensor]
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        depth = outputs["depth"].double()
        return depth, outputs["uncertainty_depth"].double(), torch.zeros_like(depth)

    def standardized_error(self, model: DepthErrorModel, depth_gt: torch.Tensor) -> torch.Tensor:
        return (depth_gt.double() - model.depth) / model.scale.clamp(min=TINY)

    def interval(self, model: DepthErrorModel, half_width: float) -> tuple[torch.Tensor, torch.Tensor]:
        return (model.depth - half_width * model.scale).clamp(min=0.0), model.depth + half_width * model.scale

    def negative_log_likelihood(self, model: DepthErrorModel, depth_gt: torch.Tensor) -> torch.Tensor:
        magnitude = self.standardized_error(model, depth_gt).abs()
        return math.log(2.0) + torch.log(model.scale.clamp(min=TINY)) + magnitude


#: The representation of every mode (``UncertaintyMode.representation`` reads it).
REPRESENTATIONS: dict[UncertaintyMode, UncertaintyRepresentation] = {
    r.mode: r for r in (RelativeUncertainty(), ProbabilisticUncertainty())
}
if set(REPRESENTATIONS) != set(UncertaintyMode):  # a new mode needs its class here
    raise ImportError(
        f"uncertainty modes without a representation: {sorted(set(UncertaintyMode) - set(REPRESENTATIONS))}"
    )
