"""``device=auto|cpu|cuda|cuda:N`` as eval.py, predict.py and the Predictor take it."""

from __future__ import annotations

import torch


class DeviceError(ValueError):
    """A device option that names no usable device."""


def resolve_device(name: str | torch.device | None) -> torch.device:
    """``"auto"`` (or None) -> cuda if available else cpu; otherwise a torch device, checked.

    Raises:
        DeviceError: not a device string, or CUDA asked for where there is none.
    """
    if isinstance(name, torch.device):
        name = str(name)
    if name in (None, "", "auto"):
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except RuntimeError as error:
        raise DeviceError(f"device={name!r} is not a device (use auto, cpu, cuda or cuda:N)") from error
    if device.type == "cuda" and not torch.cuda.is_available():
        raise DeviceError(f"device={name!r} but CUDA is not available on this machine (use device=cpu or auto)")
    return device
