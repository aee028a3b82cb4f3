"""Depth <-> motion parallax for a camera with known motion (the core geometry of M4Depth).

The "virtual camera" has the orientation of the previous camera and the position of the current
one. For a current pixel with offsets (U, V) from the principal point, its ray direction in the
virtual camera is ``r = R @ (U/fx, V/fy, 1)``; ``z_V = r_z`` and ``(i_V, j_V) = (fx r_x/r_z,
fy r_y/r_z)`` are its pixel offsets in the virtual camera. With ``delta = (fx tx - tz i_V,
fy ty - tz j_V)`` and ``s = |delta|``, a point at depth z appears in the previous image at
``(i_V, j_V) + rho * delta / s`` where the parallax is ``rho = s / (z z_V + tz)`` pixels, hence
``z = a / rho + c`` with ``a = s / z_V`` and ``c = -tz / z_V``.

Shapes: maps (B, 1, H, W); rotation (B, 4) quaternion (w, x, y, z) current -> previous, or its
(B, 3, 3) matrix (``as_rotation_matrix``);
translation (B, 3) metres (current centre in the previous camera frame); focal (B, 2) and
principal (B, 2) in pixels of the map. Depth in metres, parallax in pixels of the map.

The functions here are pure geometry, one per uncertainty representation where the two differ
(``relative_*``: M4Depth+U_rho's relative parallax uncertainty; ``inverse_parallax_*``: U_z's
sigma_zeta). Which one a network uses is its uncertainty mode's choice
(m4depthu.uncertainty_representation); ``parallax_to_depth`` and ``previous_depth_to_parallax``
take the mode and let it choose.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch

from m4depthu.geometry.camera import pixel_offsets
from m4depthu.geometry.rotation import as_rotation_matrix
from m4depthu.uncertainty_mode import UNCERTAINTY_MODES, UncertaintyMode  # noqa: F401 - UNCERTAINTY_MODES re-exported


class VirtualCamera(NamedTuple):
    """Per-pixel quantities of the virtual camera, each (B, 1, H, W)."""

    i_v: torch.Tensor  # column offset in the virtual camera, pixels
    j_v: torch.Tensor  # row offset in the virtual camera, pixels
    z_v: torch.Tensor  # depth of the unit-depth ray in the virtual camera ("alpha")
    delta_x: torch.Tensor  # fx tx - tz i_V
    delta_y: torch.Tensor  # fy ty - tz j_V
    s: torch.Tensor  # |delta|
    tz: torch.Tensor  # (B, 1, 1, 1) forward translation


def virtual_camera(
    height: int,
    width: int,
    rotation: torch.Tensor,
    translation: torch.Tensor,
    focal: torch.Tensor,
    principal: torch.Tensor,
) -> VirtualCamera:
    """Virtual-camera quantities for every pixel of a (height, width) map."""
    u, v = pixel_offsets(height, width, principal, dtype=focal.dtype)
    fx = focal[:, 0].view(-1, 1, 1, 1)
    fy = focal[:, 1].view(-1, 1, 1, 1)
    rmat = as_rotation_matrix(rotation).reshape(-1, 3, 3, 1, 1, 1)
    px, py = u / fx, v / fy
    rx = rmat[:, 0, 0] * px + rmat[:, 0, 1] * py + rmat[:, 0, 2]
    ry = rmat[:, 1, 0] * px + rmat[:, 1, 1] * py + rmat[:, 1, 2]
    rz = rmat[:, 2, 0] * px + rmat[:, 2, 1] * py + rmat[:, 2, 2]
    i_v = fx * rx / rz
    j_v = fy * ry / rz
    tx, ty, tz = (translation[:, k].view(-1, 1, 1, 1) for k in range(3))
    delta_x = fx * tx - tz * i_v
    delta_y = fy * ty - tz * j_v
    s = torch.sqrt(delta_x**2 + delta_y**2)
    return VirtualCamera(i_v, j_v, rz, delta_x, delta_y, s, tz)


def depth_to_parallax(
    depth: torch.Tensor,
    rotation: torch.Tensor,
    translation: torch.Tensor,
    focal: torch.Tensor,
    principal: torch.Tensor,
) -> torch.Tensor:
    """Parallax (pixels) of points at ``depth`` (metres): ``max(s / (z z_V + tz), 1e-6)``.

    Points behind the camera are not masked (negative denominators end at 1e-6), as in the reference.
    """
    cam = virtual_camera(depth.shape[-2], depth.shape[-1], rotation, translation, focal, principal)
    return torch.clamp(cam.s / (depth * cam.z_v + cam.tz), min=1e-6)


class DepthEstimate(NamedTuple):
    """Depth and its uncertainty in both forms, each (B, 1, H, W)."""

    depth: torch.Tensor  # metres
    rel_uncertainty_depth: torch.Tensor  # relative (unitless): Delta z (relative) or sigma_z / z
    uncertainty_depth: torch.Tensor  # metres: Delta z * z (relative) or sigma_z (probabilistic)
    accuracy_depth: torch.Tensor  # 1 / (1 + relative uncertainty)


def parallax_depth(parallax: torch.Tensor, camera: VirtualCamera) -> torch.Tensor:
    """Depth (metres) of a parallax map (pixels): ``z = (s / rho - tz) / z_V``, with rho and z
    clamped to at least 1e-5."""
    rho = torch.clamp(parallax, min=1e-5)
    return torch.clamp((camera.s / rho - camera.tz) / camera.z_v, min=1e-5)


def relative_depth_uncertainty(
    rel_uncertainty_parallax: torch.Tensor, depth: torch.Tensor, camera: VirtualCamera
) -> torch.Tensor:
    """Relative depth uncertainty ``Delta z = Delta rho (1 - c / z)`` (unitless), with
    ``c = -tz / z_V``: the relative parallax uncertainty Delta rho carried through ``z = a / rho + c``.
    ``depth`` (metres) is the map's depth, stop-gradient at the caller's choice."""
    c = -camera.tz / camera.z_v
    return rel_uncertainty_parallax * (1.0 - c / depth)


def inverse_parallax_depth_uncertainty(sigma_zeta: torch.Tensor, camera: VirtualCamera) -> torch.Tensor:
    """Depth standard deviation ``sigma_z = |a| sigma_zeta`` (metres) of a standard deviation
    sigma_zeta of the inverse parallax 1 / rho, with ``a = s / z_V`` clamped to at least 1e-6."""
    a = camera.s / camera.z_v
    return torch.abs(torch.clamp(a, min=1e-6)) * sigma_zeta


def parallax_to_depth(
    parallax: torch.Tensor,
    uncertainty: torch.Tensor,
    rotation: torch.Tensor,
    translation: torch.Tensor,
    focal: torch.Tensor,
    principal: torch.Tensor,
    mode: str = UncertaintyMode.RELATIVE,
    camera: VirtualCamera | None = None,
) -> DepthEstimate:
    """Convert a parallax map and its uncertainty into depth and depth uncertainty.

    Args:
        parallax: (B, 1, H, W) rho in pixels of the map.
        uncertainty: (B, 1, H, W) relative parallax uncertainty Delta rho (``mode="relative"``,
            M4Depth+U_rho) or sigma_zeta, the standard deviation of the inverse parallax
            (``mode="probabilistic"``, the U_z baseline).
        mode: the uncertainty mode; its representation does the conversion
            (``UncertaintyRepresentation.depth_estimate``).
        camera: the map's ``virtual_camera`` if already computed (saves recomputing it).

    The depth used inside the uncertainty conversion is detached (stop-gradient).
    """
    cam = camera or virtual_camera(parallax.shape[-2], parallax.shape[-1], rotation, translation, focal, principal)
    return UncertaintyMode.parse(mode).representation.depth_estimate(parallax, uncertainty, cam)


class ParallaxEstimate(NamedTuple):
    """Parallax and its uncertainty, each (B, 1, H, W), all detached."""

    parallax: torch.Tensor  # pixels
    rel_uncertainty_parallax: torch.Tensor  # Delta rho (relative) or sigma_zeta * rho (probabilistic)
    uncertainty_parallax: torch.Tensor  # Delta rho * rho (relative) or sigma_zeta (probabilistic)
    accuracy_parallax: torch.Tensor  # 1 / (1 + relative uncertainty)

    def recurrent_uncertainty(self, mode: str) -> torch.Tensor:
        """The uncertainty channel fed forward in time: Delta rho (relative) or sigma_zeta."""
        return UncertaintyMode.parse(mode).representation.recurrent_parallax_uncertainty(self)


class PreviousParallax(NamedTuple):
    """The previous frame's depth seen as parallax on its own pixel grid, each (B, 1, H, W) except
    ``tz`` (B, 1, 1, 1); all detached."""

    parallax: torch.Tensor  # rho = s / |z - tz|, clamped to [e^-7, e^7] pixels
    numerator: torch.Tensor  # s = |(fx tx - tz u, fy ty - tz v)|, pixels x metres
    depth: torch.Tensor  # z of frame t-1, metres
    tz: torch.Tensor  # forward translation, metres


def previous_parallax(
    previous_depth: torch.Tensor,
    translation: torch.Tensor,
    focal: torch.Tensor,
    principal: torch.Tensor,
) -> PreviousParallax:
    """Parallax of the previous frame's depth (metres) on the previous frame's pixel grid
    (``previous_depth_to_parallax`` without the uncertainty). The previous camera has the
    orientation of the virtual camera, so no rotation is involved; everything is stop-gradient."""
    previous_depth = previous_depth.detach()
    u, v = pixel_offsets(previous_depth.shape[-2], previous_depth.shape[-1], principal, dtype=focal.dtype)
    fx = focal[:, 0].view(-1, 1, 1, 1)
    fy = focal[:, 1].view(-1, 1, 1, 1)
    tx, ty, tz = (translation[:, k].view(-1, 1, 1, 1).detach() for k in range(3))
    numerator = torch.sqrt((fx * tx - tz * u) ** 2 + (fy * ty - tz * v) ** 2)
    rho = torch.clamp(numerator / torch.abs(previous_depth - tz), math.exp(-7.0), math.exp(7.0))
    return PreviousParallax(rho, numerator, previous_depth, tz)


def relative_previous_parallax_uncertainty(
    previous: PreviousParallax, rel_uncertainty_depth: torch.Tensor
) -> torch.Tensor:
    """Relative parallax uncertainty Delta rho (unitless, at least 1e-6) of the previous depth z
    with relative uncertainty Delta z: ``|rho(z) / rho(z (1 + Delta z)) - 1|``."""
    denominator = torch.abs(previous.depth * (1.0 + rel_uncertainty_depth.detach()) - previous.tz) * previous.parallax
    ratio = torch.where(denominator == 0, torch.zeros_like(previous.numerator), previous.numerator / denominator)
    return torch.clamp(torch.abs(1.0 / torch.clamp(ratio, min=1e-6) - 1.0), min=1e-6)


def inverse_parallax_previous_uncertainty(previous: PreviousParallax, uncertainty_depth: torch.Tensor) -> torch.Tensor:
    """Standard deviation sigma_zeta of the inverse parallax of the previous depth with standard
    deviation sigma_z (metres): ``sigma_z / s`` (s clamped to at least 1e-6)."""
    return uncertainty_depth.detach() / torch.clamp(previous.numerator, min=1e-6)


def previous_depth_to_parallax(
    previous_depth: torch.Tensor,
    previous_uncertainty: torch.Tensor,
    translation: torch.Tensor,
    focal: torch.Tensor,
    principal: torch.Tensor,
    mode: str = UncertaintyMode.RELATIVE,
) -> ParallaxEstimate:
    """Parallax of the previous frame's depth estimate, on the previous frame's pixel grid.

    The previous camera has the orientation of the virtual camera, so no rotation is involved.
    All outputs are stop-gradient (no back-propagation through time via this prior).

    Args:
        previous_depth: (B, 1, H, W) depth of frame t-1 in metres.
        previous_uncertainty: (B, 1, H, W) Delta z (``mode="relative"``) or sigma_z in metres
            (``mode="probabilistic"``).
        translation: (B, 3) motion from t-1 to t (current centre in the previous frame).
        mode: the uncertainty mode; its representation converts the uncertainty
            (``UncertaintyRepresentation.previous_parallax``).
    """
    previous = previous_parallax(previous_depth, translation, focal, principal)
    return UncertaintyMode.parse(mode).representation.previous_parallax(previous, previous_uncertainty)
