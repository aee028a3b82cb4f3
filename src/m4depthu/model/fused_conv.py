"""Convolution followed by LeakyReLU, fused into one oneDNN call on CPU at inference.

A separate LeakyReLU reads and writes every activation once more: at level 1 (128 x 192 x 192
floats per layer) that pass is a sizeable share of the convolution's own cost (docs/performance.md,
"Fast paths in the code"). oneDNN applies the activation as a post-op while the output is still in
registers, with the same float32 arithmetic, so the fused and the unfused results are equal.

The fused kernel (``torch.ops.mkldnn._convolution_pointwise``, the one Inductor's CPU backend
uses) has no autograd formula, no ONNX symbolic, no autocast rule and no FLOP formula: it is used
only when no gradient is recorded, outside ONNX export, ``torch.compile`` tracing, CPU autocast and
dispatch modes (``FlopCounterMode``), on CPU tensors of float32 or bfloat16, and when PyTorch is
built with oneDNN. Everything else takes ``leaky_relu(conv(x))``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from m4depthu.model.fast_paths import FAST_PATHS

#: Global switch (benchmarks A/B it; tests compare both paths).

_FUSABLE_DTYPES = (torch.float32, torch.bfloat16)


def autocast_enabled(device_type: str) -> bool:
    """``torch.is_autocast_enabled(device_type)`` (torch >= 2.4), with the torch 2.3 spellings."""
    try:
        return torch.is_autocast_enabled(device_type)
    except TypeError:  # torch 2.3: no device argument
        return torch.is_autocast_cpu_enabled() if device_type == "cpu" else torch.is_autocast_enabled()


try:
    from torch.utils._python_dispatch import _get_current_dispatch_mode
except ImportError:  # pragma: no cover - private API moved
    _get_current_dispatch_mode = None


def _dispatch_mode_active() -> bool:
    """A TorchDispatchMode (FlopCounterMode, fake tensors, ...) is active: it may not know the
    fused kernel (FlopCounterMode would count no FLOPs for it), so the plain ops are used."""
    return _get_current_dispatch_mode is not None and _get_current_dispatch_mode() is not None


def _fused_kernel_available() -> bool:
    return torch.backends.mkldnn.is_available() and hasattr(torch.ops.mkldnn, "_convolution_pointwise")


_AVAILABLE = _fused_kernel_available()


def can_fuse(conv: nn.Conv2d, x: torch.Tensor) -> bool:
    """Whether :func:`conv_leaky_relu` takes the fused oneDNN kernel for this call."""
    return (
        FAST_PATHS.fuse_on_cpu
        and _AVAILABLE
        and x.device.type == "cpu"
        and x.dtype in _FUSABLE_DTYPES
        and conv.weight.dtype == x.dtype
        and not torch.is_grad_enabled()
        and conv.padding_mode == "zeros"
        and not isinstance(conv.padding, str)
        and not torch.onnx.is_in_onnx_export()
        and not torch.jit.is_tracing()
        and not torch.compiler.is_compiling()
        and not autocast_enabled("cpu")  # autocast does not cast the fused kernel's inputs
        and not _dispatch_mode_active()
    )


def conv_leaky_relu(conv: nn.Conv2d, x: torch.Tensor, negative_slope: float = 0.1) -> torch.Tensor:
    """``leaky_relu(conv(x), negative_slope)``; x: (B, C_in, H, W) -> (B, C_out, H', W'), the
    memory format of ``x`` is kept (channels-last in, channels-last out). A convolution with its own
    ``conv_leaky_relu(x, negative_slope)`` method (a deploy path's, ``m4depthu.inference.int8``)
    runs that instead."""
    custom = getattr(conv, "conv_leaky_relu", None)
    if custom is not None:
        return custom(x, negative_slope)
    return float_conv_leaky_relu(conv, x, negative_slope)


def float_conv_leaky_relu(conv: nn.Conv2d, x: torch.Tensor, negative_slope: float = 0.1) -> torch.Tensor:
    """:func:`conv_leaky_relu` of a float convolution: fused on CPU at inference (:func:`can_fuse`)."""
    if can_fuse(conv, x):
        return torch.ops.mkldnn._convolution_pointwise(
            x,
            conv.weight,
            conv.bias,
            list(conv.padding),
            list(conv.stride),
            list(conv.dilation),
            conv.groups,
            "leaky_relu",
            [negative_slope],
            "",
        )
    return F.leaky_relu(conv(x), negative_slope)
