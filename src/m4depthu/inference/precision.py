"""Numeric precision of a deployed network: the exact float32 path, or reduced-precision refiners.

``"float32"`` is the exact path (the one the golden tests check). ``"bf16"`` / ``"fp16"`` convert
the convolutions of every decoder level's refiner (96 % of the network's FLOPs) to bfloat16 /
float16, except the last convolution of each head: those write the log-parallax, the level
memory and the log-uncertainty, and rounding a log-parallax to 8 mantissa bits is an error of up
to 0.8 % in parallax (half an ulp for |log| in [2, 4)), which moves a trained network's AbsRel
far more than the rest of the rounding does; those convolutions cost negligible FLOPs, so they stay
float32. Each conv casts its input to its
own dtype and the refiner returns float32, so the encoder, the feature normalisation, both cost
volumes, the geometry and the recurrent state stay in float32 too: the parts to which the
estimate is most sensitive (the cost volumes, see docs/fidelity.md) are exact while the bulk of
the convolutions runs on the bf16 units (AMX / AVX512-BF16 on recent x86 CPUs) or half-precision
tensor cores. Measured speed and accuracy cost: docs/performance.md ("Deploy path").

* ``bf16``: CPU with AMX or AVX512-BF16 (on other AVX-512 CPUs it is emulated and slower than
  float32: a warning says so; on AVX2-only CPUs oneDNN has no bfloat16 convolution at all and it
  is refused with an error), or a GPU with bfloat16 support.
* ``fp16``: CUDA only (float16 convolutions on CPU are not accelerated).
* ``int8``: CPU only (oneDNN's u8 x s8 convolutions: VNNI / AMX-INT8 where the CPU has them; 7-bit
  activations on CPUs without VNNI, whose kernels saturate int16 pair sums:
  :func:`~m4depthu.inference.int8.native_int8_scheme`). The
  refiners' trunk convolutions but the last become :class:`~m4depthu.inference.int8.Int8Conv2d`
  (99 % of the trunk's FLOPs): the first ``DEFAULT_CALIBRATION_CALLS`` frames of the stream run
  exactly in float32 and calibrate the input ranges, later frames run in int8 (per-channel
  weights, per-tensor uint8 activations). The first trunk convolution's input concatenates
  quantities of unlike ranges (cost volumes, features, priors), which one per-tensor scale serves
  badly, so its input channels are first evened out against its
  weights (channel equalisation, :data:`INT8_FIRST_CONV_EQUALIZATION`, chosen on validation
  flights). The last (32 -> 16 channels) costs ~1 % of the FLOPs and feeds the heads directly.
  Everything else stays float32.
* ``auto`` (opt-in, never the default: it changes the outputs): ``bf16`` on a CPU with AMX or
  AVX512-BF16 (where it was measured to pay), else ``int8`` on an x86 CPU with AVX2 whose oneDNN
  int8 convolution is exact in one of its schemes (faster than float32 on every CPU measured, an
  AVX2-only Zen 3 with 7-bit activations included),
  ``float32`` elsewhere, GPUs included until the GPU deploy path is measured.
  :func:`resolve_precision` says which; eval.py and predict.py record it.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import torch

from m4depthu.cpu_flags import cpu_flags, cpu_has_flag  # noqa: F401 - cpu_has_flag: public here too
from m4depthu.inference.int8 import (
    FIRST_CONV_EQUALIZATION,
    INT8_SETTINGS,
    NO_EXACT_INT8,
    Int8Conv2d,
    Int8Scheme,
    native_int8_scheme,
    onednn_int8_available,
)
from m4depthu.model.network import M4DepthU

PRECISIONS = ("float32", "bf16", "fp16", "int8", "auto")
_DTYPES = {"float32": torch.float32, "bf16": torch.bfloat16, "fp16": torch.float16}


def precision_dtype(precision: str) -> torch.dtype:
    """``"float32" | "bf16" | "fp16"`` -> the refiners' dtype (``"int8"``: the float32 the int8
    convolutions take and return); anything else raises ValueError (resolve ``"auto"`` first with
    :func:`resolve_precision`)."""
    if precision == "int8":
        return torch.float32
    if precision not in _DTYPES:
        raise ValueError(f"precision={precision!r}; expected one of {list(PRECISIONS)}")
    return _DTYPES[precision]


def onednn_has_bf16_convolution() -> bool:
    """Whether this CPU (as oneDNN sees it: ``ONEDNN_MAX_CPU_ISA`` caps it) has bfloat16
    convolutions at all (AVX-512 BW/VL/DQ or AVX-NE-CONVERT); AVX2-only CPUs do not."""
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return torch.backends.mkldnn.is_available()


def resolve_precision(precision: str, device: torch.device | str = "cpu") -> str:
    """``"auto"`` -> ``"bf16"`` on a CPU with AMX or AVX512-BF16 whose oneDNN has bfloat16
    convolutions, else ``"int8"`` on an x86 CPU with AVX2 whose oneDNN int8 convolution is exact in
    one of its schemes (:func:`~m4depthu.inference.int8.native_int8_scheme`), else ``"float32"``; any
    other precision is returned checked."""
    if precision != "auto":
        precision_dtype(precision)
        return precision
    if torch.device(device).type != "cpu":
        return "float32"
    if cpu_has_native_bf16() and onednn_has_bf16_convolution():
        return "bf16"
    if cpu_has_flag("avx2") and onednn_int8_available() and native_int8_scheme() is not None:
        return "int8"  # exact int8 arithmetic here: full range, or 7-bit activations without VNNI
    return "float32"


def cpu_has_native_bf16(cpuinfo: str | Path = "/proc/cpuinfo") -> bool | None:
    """True if the CPU reports AMX-BF16 or AVX512-BF16 (Linux ``/proc/cpuinfo`` flags), False if
    it does not, None if unknown (no such file)."""
    flags = cpu_flags(cpuinfo)
    return None if flags is None else ("amx_bf16" in flags or "avx512_bf16" in flags)


#: Channel equalisation strength of the first trunk convolution in int8 (``Int8Conv2d``), by default:
#: its input concatenates cost volumes, features and priors of unlike ranges, which one per-tensor
#: scale cannot serve; chosen on the synthetic *validation*
#: flights (``int8.FIRST_CONV_EQUALIZATION``; docs/performance.md, "precision=int8"). ``set_refiner_precision`` reads
#: ``int8.INT8_SETTINGS.first_conv_equalization``, which ``int8.int8_settings(first_conv_equalization=...)``
#: changes for a block (None keeps that convolution in float32: the benches' ``--int8-first-conv-float32``).
INT8_FIRST_CONV_EQUALIZATION: float | None = FIRST_CONV_EQUALIZATION


def set_refiner_precision(net: M4DepthU, precision: str, int8_scheme: Int8Scheme | None = None) -> M4DepthU:
    """Convert the refiners of ``net`` (in place) to ``precision``; returns ``net``.

    Raises ValueError for an unknown precision or ``fp16`` on a CPU network. ``"float32"``
    converts back (a round trip through bf16/fp16 loses the low bits of the weights: reload the
    checkpoint for the exact network). ``int8_scheme``: the int8 convolutions' integer ranges
    (default: the one this CPU computes exactly, ``int8.native_int8_scheme``; benches force others).
    """
    device = next(net.parameters()).device
    precision = resolve_precision(precision, device)
    dtype = precision_dtype(precision)
    if precision == "fp16" and device.type == "cpu":
        raise ValueError("precision='fp16' is for CUDA devices; on a CPU use 'bf16' (AMX / AVX512-BF16) or 'float32'")
    if precision == "bf16" and device.type == "cpu" and not onednn_has_bf16_convolution():
        raise ValueError(
            "precision='bf16' needs a CPU with bfloat16 convolutions (AVX-512 or AVX-NE-CONVERT); "
            "this one has neither (AVX2 only?): use precision=float32"
        )
    if precision == "bf16" and device.type == "cpu" and cpu_has_native_bf16() is False:
        warnings.warn(
            "precision='bf16' on a CPU without AMX or AVX512-BF16: bfloat16 convolutions are emulated "
            "there and usually slower than float32",
            RuntimeWarning,
            stacklevel=2,
        )
    if precision == "int8":
        if device.type != "cpu":
            raise ValueError("precision='int8' is for CPUs (oneDNN int8 convolutions); on a GPU use 'fp16' or 'bf16'")
        if not onednn_int8_available():
            raise ValueError(
                "precision='int8' needs a torch built with oneDNN int8 convolutions "
                "(torch.ops.onednn.qconv2d_pointwise); use precision=float32"
            )
        if int8_scheme is None and native_int8_scheme() is None:
            raise ValueError(NO_EXACT_INT8)
    first_conv_equalization = INT8_SETTINGS.first_conv_equalization
    for level in net.levels:
        refiner = level.refiner
        for layers in (refiner.trunk, refiner.parallax_head, refiner.uncertainty_head):
            for index, conv in enumerate(layers):
                if isinstance(conv, Int8Conv2d):
                    conv = layers[index] = conv.to_float()
                if index == len(layers) - 1 and layers is not refiner.trunk:
                    continue  # the heads' output convolutions stay float32 (module docstring)
                conv.to(dtype)
                if precision == "int8" and layers is refiner.trunk and index < len(layers) - 1:
                    if index > 0:
                        layers[index] = Int8Conv2d(conv, scheme=int8_scheme)
                    elif first_conv_equalization is not None:
                        layers[index] = Int8Conv2d(
                            conv, channel_equalization=first_conv_equalization, scheme=int8_scheme
                        )
    return net


def int8_scheme_name(net: M4DepthU) -> str | None:
    """The integer ranges the int8 refiner convolutions of ``net`` use (e.g. "7-bit activations" on a
    CPU without VNNI), None when they are not int8: what eval.py and predict.py record beside the precision."""
    convs = [conv for level in net.levels for conv in level.refiner.trunk if isinstance(conv, Int8Conv2d)]
    return convs[0].scheme.name if convs else None


def refiner_precision(net: M4DepthU) -> str:
    """The precision the refiners of ``net`` currently run in."""
    trunk = net.levels[0].refiner.trunk
    if any(isinstance(conv, Int8Conv2d) for conv in trunk):
        return "int8"
    dtype = trunk[0].weight.dtype
    return next((name for name, d in _DTYPES.items() if d == dtype), str(dtype))
