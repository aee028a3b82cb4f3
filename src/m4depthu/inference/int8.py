"""int8 refiner convolutions for CPU deployment (oneDNN, VNNI / AMX), calibrated on the stream itself.

:class:`Int8Conv2d` replaces one ``nn.Conv2d`` of a refiner. For its first ``calibration_calls``
calls it runs the exact float32 convolution and records the range of its input; then it freezes
an asymmetric per-tensor uint8 scale for the input (the observed min / max), quantises its
weights per output channel (symmetric int8) and from then on runs oneDNN's int8 convolution
(``torch.ops.onednn.qconv2d_pointwise``: u8 x s8 products accumulated in int32, the float32 bias
and the dequantisation applied on the way out, float32 output). The LeakyReLU that follows stays
a float32 operation (oneDNN's int8 convolution has no LeakyReLU post-op in torch).

Each refiner conv is called once per frame, so a network converted by
``set_refiner_precision(net, "int8")`` streams its first ``calibration_calls`` frames exactly in
float32 and calibrates on them: no calibration data set, and the scales fit the user's own scenes.
Inference only: with gradients enabled it raises.

Why per-tensor activations and per-channel weights: oneDNN's int8 convolution takes one input
scale and zero point (per tensor) and one weight scale per output channel; the weights of the
refiners differ by orders of magnitude between output channels. Where the input channels differ
by orders of magnitude too (the first trunk convolution: cost volumes, features and priors side by
side), ``channel_equalization`` divides each input channel by a factor that the weights take over
(:func:`equalization_divisor`), in the same pass that quantises the input.

Which integer ranges (:class:`Int8Scheme`): on CPUs with an int8 dot-product instruction (VNNI:
``avx512_vnni``, ``avx_vnni``; AMX-INT8) oneDNN accumulates every u8 x s8 product in int32, and the
full ranges are exact (uint8 codes 0..255, int8 weights -127..127). Without it (seen on an
AVX2-only AMD Zen 3) oneDNN adds each *pair* of products in int16
with saturation (``vpmaddubsw``): two full-range products (2 x 255 x 127 = 64770) overflow it, and
the convolution is silently wrong. There the activations keep 7 bits (codes 0..127: a pair sum is
at most 2 x 127 x 127 = 32258, exact). Which one applies is decided at run time by
:func:`native_int8_scheme`, a probe of oneDNN's kernel on pair sums that overflow int16 (the CPU's
flags predict its answer; the probe also sees an ISA capped by ``ONEDNN_MAX_CPU_ISA``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from m4depthu.cpu_flags import cpu_flags
from m4depthu.model.fused_conv import can_fuse, float_conv_leaky_relu

#: Frames streamed in float32 before the refiners switch to int8 (ranges recorded on them).
DEFAULT_CALIBRATION_CALLS = 8

NO_EXACT_INT8 = (
    "precision='int8': this CPU's oneDNN int8 convolution is not exact even with 7-bit activations "
    "(or this torch has none); use precision=float32"
)


def onednn_int8_available() -> bool:
    """Whether this torch has oneDNN's int8 convolution (``torch.ops.onednn.qconv2d_pointwise``)."""
    try:
        return torch.backends.mkldnn.is_available() and hasattr(torch.ops.onednn, "qconv2d_pointwise")
    except (AttributeError, RuntimeError):
        return False


@dataclass(frozen=True)
class Int8Scheme:
    """The integer ranges of an int8 convolution: activations are uint8 codes 0..``activation_max``,
    weights int8 codes -``weight_max``..``weight_max``."""

    name: str
    activation_max: int
    weight_max: int

    @property
    def largest_pair_sum(self) -> int:
        """The largest |q_x w + q_x' w'|: what a kernel that adds product pairs in int16 must hold."""
        return 2 * self.activation_max * self.weight_max


#: uint8 x int8 at full range: exact where oneDNN accumulates every product in int32 (VNNI, AMX).
FULL_RANGE = Int8Scheme("full range (8-bit activations)", 255, 127)
#: 7-bit activations: exact on kernels that add product pairs in saturating int16 (AVX2 / AVX-512 without VNNI).
SEVEN_BIT_ACTIVATIONS = Int8Scheme("7-bit activations", 127, 127)
#: 8-bit activations with weights in -64..64: also exact there (2 x 255 x 64 = 32640 <= 32767); a
#: candidate measured against 7-bit activations (docs/performance.md), not the one chosen.
SEVEN_BIT_WEIGHTS = Int8Scheme("weights in -64..64", 255, 64)
INT16_MAX = 32767
#: The scheme of CPUs whose kernel saturates int16 pair sums (chosen on the validation flights:
#: docs/performance.md, "CPUs without VNNI: 7-bit activations").
REDUCED_RANGE: Int8Scheme = SEVEN_BIT_ACTIVATIONS

#: Channel equalisation strength that ``precision.set_refiner_precision`` gives the first refiner
#: trunk convolution in int8: its input concatenates cost volumes, features and priors of unlike
#: ranges, which one per-tensor scale cannot serve. 0.25 was chosen on the synthetic *validation*
#: flights among 0.25 / 0.5 / 0.75 / 1 (docs/performance.md, "precision=int8").
FIRST_CONV_EQUALIZATION: float | None = 0.25


@dataclass
class Int8Settings:
    """Switches of the int8 path (the defaults are the product's). Code reads ``INT8_SETTINGS.<name>``
    at call time; benches and tests change them for a block with :func:`int8_settings` instead of
    assigning module globals."""

    #: Quantise inputs in one vectorised pass where torch has it (False: the elementwise fallback,
    #: which gives the same codes).
    one_pass_quantization: bool = True
    #: The scheme :func:`native_int8_scheme` takes on CPUs whose kernel saturates int16 pair sums.
    reduced_range: Int8Scheme = REDUCED_RANGE
    #: Equalisation strength of the first trunk convolution, read by ``set_refiner_precision``
    #: (None: that convolution stays float32).
    first_conv_equalization: float | None = FIRST_CONV_EQUALIZATION
    #: Called as ``observer(module, x)`` with the input of every int8 call of a calibrated
    #: :class:`Int8Conv2d` (None: nothing is called); benches record the inputs with it.
    input_observer: Callable[[nn.Module, torch.Tensor], None] | None = None


INT8_SETTINGS = Int8Settings()


@contextlib.contextmanager
def int8_settings(**changes: object) -> Iterator[Int8Settings]:
    """Set the named :class:`Int8Settings` for the block, then restore the previous ones::

        with int8_settings(one_pass_quantization=False, reduced_range=SEVEN_BIT_WEIGHTS):
            ...

    Raises:
        TypeError: an unknown name (the known ones are listed).
        ValueError: a ``first_conv_equalization`` outside [0, 1] (or None).
    """
    known = {f.name for f in dataclasses.fields(Int8Settings)}
    unknown = sorted(set(changes) - known)
    if unknown:
        raise TypeError(f"unknown int8 settings {unknown}; known: {sorted(known)}")
    strength = changes.get("first_conv_equalization")
    if strength is not None and not 0.0 <= float(strength) <= 1.0:
        raise ValueError(f"first_conv_equalization={strength} must be in [0, 1] or None")
    saved = {name: getattr(INT8_SETTINGS, name) for name in known}
    try:
        for name, value in changes.items():
            setattr(INT8_SETTINGS, name, value)
        yield INT8_SETTINGS
    finally:
        for name, value in saved.items():
            setattr(INT8_SETTINGS, name, value)


def one_pass_quantization() -> bool:
    """Whether :func:`quantize_input` takes its one-pass kernel now (torch has it and
    ``INT8_SETTINGS.one_pass_quantization`` is on)."""
    return INT8_SETTINGS.one_pass_quantization and _one_pass_quantization()


#: CPU flags of an int8 dot product accumulating in int32 (Linux /proc/cpuinfo names).
INT8_DOT_PRODUCT_FLAGS = ("avx512_vnni", "avx_vnni", "amx_int8")


def cpu_has_int8_dot_product(cpuinfo: str | Path = "/proc/cpuinfo") -> bool | None:
    """Whether the CPU reports VNNI or AMX-INT8 (:data:`INT8_DOT_PRODUCT_FLAGS`); None if unknown."""
    flags = cpu_flags(cpuinfo)
    return None if flags is None else any(flag in flags for flag in INT8_DOT_PRODUCT_FLAGS)


def onednn_int8_convolution(
    codes: torch.Tensor, zero_point: int, weight_codes: torch.Tensor, padding: int = 1
) -> torch.Tensor:
    """OneDNN's int8 convolution of uint8 ``codes`` (B, C_in, H, W) and int8 ``weight_codes``
    (C_out, C_in, k, k), input scale 1 and weight scales 1, no bias: float32 (B, C_out, H, W), equal
    to the integer convolution of (codes - zero_point) and the weights where the kernel is exact."""
    weight_scale = torch.ones(weight_codes.shape[0])
    packed = torch.ops.onednn.qconv_prepack(
        weight_codes, weight_scale, 1.0, zero_point, [1, 1], [padding] * 2, [1, 1], 1, tuple(codes.shape)
    )
    return torch.ops.onednn.qconv2d_pointwise(
        codes.contiguous(memory_format=torch.channels_last),
        1.0,
        zero_point,
        packed,
        weight_scale,
        torch.zeros(weight_codes.shape[0], dtype=torch.int64),
        None,
        [1, 1],
        [padding] * 2,
        [1, 1],
        1,
        1.0,
        0,
        torch.float32,
        "none",
        [],
        "",
    )


def integer_convolution(
    codes: torch.Tensor, zero_point: int, weight_codes: torch.Tensor, padding: int = 1
) -> torch.Tensor:
    """The exact integer convolution :func:`onednn_int8_convolution` should give (float64: exact
    for these magnitudes)."""
    return F.conv2d(codes.double() - zero_point, weight_codes.double(), padding=padding)


def overflowing_probe(scheme: Int8Scheme, channels: int = 32) -> tuple[torch.Tensor, torch.Tensor]:
    """(codes, weight codes) of a 3x3 convolution at the edges of ``scheme``'s ranges: every pair of
    products as large as the scheme allows, of both signs (input (1, C, 6, 6), weights (4, C, 3, 3)).
    Under :data:`FULL_RANGE` each pair sum overflows int16."""
    codes = torch.full((1, channels, 6, 6), scheme.activation_max, dtype=torch.uint8)
    codes[:, ::3] = 0  # some pairs of unlike products too
    weight = torch.full((4, channels, 3, 3), scheme.weight_max, dtype=torch.int8)
    weight[1] = -scheme.weight_max
    weight[2, ::2] = -scheme.weight_max
    weight[3, :, 1] = -scheme.weight_max
    return codes, weight


def kernel_is_exact(scheme: Int8Scheme) -> bool:
    """Whether oneDNN's int8 convolution on this CPU (and ISA cap) is exact at the edges of ``scheme``."""
    codes, weight = overflowing_probe(scheme)
    with torch.inference_mode():
        got = onednn_int8_convolution(codes, 0, weight).double()
    return bool(torch.equal(got, integer_convolution(codes, 0, weight)))


def native_int8_scheme() -> Int8Scheme | None:
    """The int8 arithmetic this CPU computes exactly: :data:`FULL_RANGE` where oneDNN accumulates
    every product in int32 (VNNI / AMX), :data:`SEVEN_BIT_ACTIVATIONS` where it saturates int16 pair
    sums (:data:`REDUCED_RANGE`, or ``INT8_SETTINGS.reduced_range`` where :func:`int8_settings`
    changes it), None where neither is exact or oneDNN has no int8 convolution. The CPU's flags predict it;
    the probe of the kernel decides (an ISA capped by ``ONEDNN_MAX_CPU_ISA`` hides the flags)."""
    return _native_int8_scheme(INT8_SETTINGS.reduced_range)


@functools.cache
def _native_int8_scheme(reduced_range: Int8Scheme) -> Int8Scheme | None:
    """:func:`native_int8_scheme` for one reduced scheme, probed once per process."""
    if not onednn_int8_available():
        return None
    for scheme in (FULL_RANGE, reduced_range):
        try:
            if kernel_is_exact(scheme):
                return scheme
        except RuntimeError:  # a oneDNN without this kernel on this CPU
            return None
    return None


def _codes(quantized: torch.Tensor) -> torch.Tensor:
    """The uint8 codes of a quint8 tensor as a plain uint8 tensor on the same memory (no copy:
    ``int_repr`` would copy; ``view(torch.uint8)`` keeps the quantised dispatch key)."""
    return torch.empty(0, dtype=torch.uint8).set_(
        quantized.untyped_storage(), quantized.storage_offset(), quantized.shape, quantized.stride()
    )


@functools.cache
def _one_pass_quantization() -> bool:
    """Whether ``torch.quantize_per_tensor`` to quint8 and a uint8 view of it work in this torch.
    The first call also consumes torch's one-time deprecation warning of that function (the
    quantised tensor type is deprecated; this module only borrows its fused rounding kernel and
    falls back to plain tensor operations where it is gone)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            probe = torch.quantize_per_tensor(torch.tensor([-1.0, 0.26, 300.0]), 0.5, 3, torch.quint8)
            return _codes(probe).tolist() == [1, 4, 255]  # round(0.52) = 1: + 3
    except (AttributeError, RuntimeError, TypeError):
        return False


def quantize_input(
    x: torch.Tensor, multiplier: float | torch.Tensor, zero_point: int, max_code: int = 255
) -> torch.Tensor:
    """uint8 codes clamp(round(x * multiplier) + zero_point, 0, max_code) of a float tensor, layout
    kept; ``multiplier`` is 1 / scale, or a (1, C, 1, 1) tensor of per-channel ones; ``max_code``
    127 for 7-bit activations. One vectorised pass (quantize_per_tensor's kernel; plus a clamp of
    the uint8 codes below 255) where torch has it, else elementwise operations giving the same
    codes (docs/performance.md, "precision=int8")."""
    if one_pass_quantization():
        if isinstance(multiplier, torch.Tensor):
            x, multiplier = x * multiplier, 1.0
        codes = _codes(torch.quantize_per_tensor(x, 1.0 / multiplier, zero_point, torch.quint8))
        return codes if max_code >= 255 else codes.clamp_max_(max_code)
    return x.mul(multiplier).add_(zero_point).round_().clamp_(0, max_code).to(torch.uint8)


def input_quantization(low: float, high: float, max_code: int = 255) -> tuple[float, int]:
    """Asymmetric quantisation of the range [low, high] to codes 0..max_code (0 always inside it,
    exactly representable): ``(scale, zero_point)`` with q = round(x / scale) + zero_point."""
    low, high = min(float(low), 0.0), max(float(high), 0.0)
    scale = (high - low) / float(max_code)
    if not scale > 0.0:  # a constant-zero input: any scale works
        return 1.0, 0
    return scale, int(min(max(round(-low / scale), 0), max_code))


def quantize_weight_per_channel(weight: torch.Tensor, max_code: int = 127) -> tuple[torch.Tensor, torch.Tensor]:
    """(C_out, C_in, k, k) float -> (int8 weight, float32 scale per output channel), symmetric:
    w ~= q * scale[c], q in [-max_code, max_code]."""
    scale = weight.detach().abs().amax(dim=(1, 2, 3)).to(torch.float32) / float(max_code)
    scale = torch.where(scale > 0, scale, torch.ones_like(scale))
    q = torch.clamp(torch.round(weight.detach() / scale[:, None, None, None]), -max_code, max_code).to(torch.int8)
    return q, scale


def equalization_divisor(low: torch.Tensor, high: torch.Tensor, weight: torch.Tensor, strength: float) -> torch.Tensor:
    """Per input channel divisors d (C_in,) that even out unlike input ranges before one per-tensor
    quantisation: the convolution of x[:, c] / d[c] with w[:, c] * d[c] is the same convolution.
    d[c] = r[c]^strength / m[c]^(1 - strength), r[c] the channel's largest input magnitude, m[c]
    its largest weight magnitude ("SmoothQuant", Xiao et al. 2023): strength 1 gives every input
    channel the same range, lower values leave part of the spread in the inputs so that the
    weights' per-output-channel scales are not dominated by a few columns. Dead channels (r or m
    zero) keep d = 1."""
    reach = torch.maximum(low.abs(), high.abs()).double()
    weight_reach = weight.detach().abs().amax(dim=(0, 2, 3)).double()
    divisor = reach.pow(strength) / weight_reach.pow(1.0 - strength)
    alive = (reach > 0) & (weight_reach > 0) & torch.isfinite(divisor)
    return torch.where(alive, divisor, torch.ones_like(divisor)).float()


class Int8Conv2d(nn.Conv2d):
    """An ``nn.Conv2d`` that calibrates, then runs in int8; x (B, C_in, H, W) float32 ->
    (B, C_out, H, W) float32, channels-last kept.

    It shares the float32 ``weight`` and ``bias`` of the convolution it replaces (unchanged: the
    state dict has the same keys and values, :meth:`to_float` gives the exact convolution back);
    the int8 weights are derived from them when calibration ends, and loading a state dict
    restarts the calibration. ``scheme`` (default: :func:`native_int8_scheme`, the one this CPU
    computes exactly) sets the integer ranges; a CPU without an exact one raises ValueError.
    """

    def __init__(
        self,
        conv: nn.Conv2d,
        calibration_calls: int = DEFAULT_CALIBRATION_CALLS,
        channel_equalization: float = 0.0,
        scheme: Int8Scheme | None = None,
    ) -> None:
        if conv.groups != 1 or conv.padding_mode != "zeros" or isinstance(conv.padding, str):
            raise ValueError("Int8Conv2d supports groups=1 and numeric zero padding only")
        if calibration_calls < 1:
            raise ValueError(f"calibration_calls={calibration_calls} must be >= 1")
        if not 0.0 <= channel_equalization <= 1.0:
            raise ValueError(f"channel_equalization={channel_equalization} must be in [0, 1]")
        scheme = scheme or native_int8_scheme()
        if scheme is None:
            raise ValueError(NO_EXACT_INT8)
        if scheme.largest_pair_sum > INT16_MAX and native_int8_scheme() is not FULL_RANGE:
            warnings.warn(
                f"Int8Conv2d: scheme {scheme.name!r} overflows the int16 pair sums of this CPU's "
                "int8 kernel (no VNNI): its results are wrong",
                RuntimeWarning,
                stacklevel=2,
            )
        super().__init__(
            conv.in_channels,
            conv.out_channels,
            conv.kernel_size,
            conv.stride,
            conv.padding,
            conv.dilation,
            conv.groups,
            conv.bias is not None,
            device="meta",
        )
        self.weight, self.bias = conv.weight, conv.bias
        self.calibration_calls = int(calibration_calls)
        self.channel_equalization = float(channel_equalization)
        self.scheme = scheme
        self._restart_calibration()

    def _restart_calibration(self) -> None:
        self.calls = 0
        self.low = float("inf")  # of the input, over the calibration calls
        self.high = float("-inf")
        self.channel_low: torch.Tensor | None = None  # per input channel (channel equalisation only)
        self.channel_high: torch.Tensor | None = None
        self.channel_divisor: torch.Tensor | None = None  # (C_in,): x[:, c] / d[c] is quantised, w[:, c] * d[c]
        self._input_multiplier: torch.Tensor | None = None
        self.input_scale: float | None = None
        self.input_zero_point: int | None = None
        self._packed: torch.Tensor | None = None
        self._weight_scale: torch.Tensor | None = None
        self._weight_zero_point: torch.Tensor | None = None
        self._pack_shape: tuple[int, ...] | None = None

    def _load_from_state_dict(self, *args, **kwargs) -> None:
        super()._load_from_state_dict(*args, **kwargs)
        self._restart_calibration()  # new weights: the int8 ones and the ranges are stale

    def to_float(self) -> nn.Conv2d:
        """The float32 convolution, sharing this one's parameters."""
        conv = nn.Conv2d(
            self.in_channels,
            self.out_channels,
            self.kernel_size,
            self.stride,
            self.padding,
            self.dilation,
            self.groups,
            self.bias is not None,
            device="meta",
        )
        conv.weight, conv.bias = self.weight, self.bias
        return conv

    @property
    def calibrated(self) -> bool:
        return self.input_scale is not None

    def __getstate__(self) -> dict:
        # oneDNN's packed weight is an opaque tensor that copy and pickle cannot read: it is dropped
        # and packed again from the weights and the frozen scales on first use.
        state = self.__dict__.copy()
        state["_packed"] = None
        return state

    def extra_repr(self) -> str:
        state = (
            f"input scale {self.input_scale:.3g}, zero point {self.input_zero_point}"
            if self.calibrated
            else (f"calibrating ({self.calls}/{self.calibration_calls} calls)")
        )
        return f"{super().extra_repr()}, int8 ({self.scheme.name}): {state}"

    def _freeze(self, input_shape: torch.Size) -> None:
        if self.channel_equalization > 0.0:
            self.channel_divisor = equalization_divisor(
                self.channel_low, self.channel_high, self.weight, self.channel_equalization
            )
            low = float((self.channel_low / self.channel_divisor).min())
            high = float((self.channel_high / self.channel_divisor).max())
            self.input_scale, self.input_zero_point = input_quantization(low, high, self.scheme.activation_max)
            self._input_multiplier = (1.0 / (self.channel_divisor * self.input_scale)).view(1, -1, 1, 1)
        else:
            self.input_scale, self.input_zero_point = input_quantization(
                self.low, self.high, self.scheme.activation_max
            )
        self._weight_zero_point = torch.zeros(self.out_channels, dtype=torch.int64)
        self._pack_shape = tuple(input_shape)
        self._pack()

    def _pack(self) -> None:
        weight = self.weight.detach()
        if self.channel_divisor is not None:
            weight = weight * self.channel_divisor.to(weight.dtype).view(1, -1, 1, 1)
        weight, self._weight_scale = quantize_weight_per_channel(weight, self.scheme.weight_max)
        self._packed = torch.ops.onednn.qconv_prepack(
            weight,
            self._weight_scale,
            self.input_scale,
            self.input_zero_point,
            list(self.stride),
            list(self.padding),
            list(self.dilation),
            self.groups,
            self._pack_shape,
        )

    def conv_leaky_relu(self, x: torch.Tensor, negative_slope: float) -> torch.Tensor:
        """``leaky_relu(self(x))``; while calibrating, the float32 path's own kernel (fused or not,
        as the float32 network takes it), so that the calibration frames equal its exactly."""
        if not self.calibrated:
            self._observe(x)
            if can_fuse(self, x):
                return float_conv_leaky_relu(self, x, negative_slope)
            return F.leaky_relu(super().forward(x), negative_slope)  # not self(x): it would observe x twice
        return F.leaky_relu(self._int8_forward(x), negative_slope, inplace=True)

    def _check_inference(self, x: torch.Tensor) -> None:
        if torch.is_grad_enabled() and (x.requires_grad or self.weight.requires_grad):
            raise RuntimeError("Int8Conv2d is inference-only: run it under torch.no_grad() / inference_mode()")

    def _observe(self, x: torch.Tensor) -> None:
        self._check_inference(x)
        if self.channel_equalization > 0.0:
            low, high = x.detach().amin(dim=(0, 2, 3)).float(), x.detach().amax(dim=(0, 2, 3)).float()
            self.channel_low = low if self.channel_low is None else torch.minimum(self.channel_low, low)
            self.channel_high = high if self.channel_high is None else torch.maximum(self.channel_high, high)
        else:
            self.low = min(self.low, float(x.min()))
            self.high = max(self.high, float(x.max()))
        self.calls += 1
        if self.calls >= self.calibration_calls:
            self._freeze(x.shape)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.calibrated:
            self._observe(x)
            return super().forward(x)
        return self._int8_forward(x)

    def _int8_forward(self, x: torch.Tensor) -> torch.Tensor:
        self._check_inference(x)
        if INT8_SETTINGS.input_observer is not None:
            INT8_SETTINGS.input_observer(self, x)
        return self.convolve_codes(self.quantize(x))

    def quantize(self, x: torch.Tensor) -> torch.Tensor:
        """The uint8 codes of a calibrated layer's input x (equalised: x[:, c] / (d[c] s) is rounded)."""
        multiplier = 1.0 / self.input_scale if self._input_multiplier is None else self._input_multiplier
        return quantize_input(x, multiplier, self.input_zero_point, self.scheme.activation_max)

    def convolve_codes(self, q: torch.Tensor) -> torch.Tensor:
        """OneDNN's int8 convolution of the codes :meth:`quantize` gives; float32 output."""
        if self._packed is None:
            self._pack()
        return torch.ops.onednn.qconv2d_pointwise(
            q,
            self.input_scale,
            self.input_zero_point,
            self._packed,
            self._weight_scale,
            self._weight_zero_point,
            None if self.bias is None else self.bias.detach(),
            list(self.stride),
            list(self.padding),
            list(self.dilation),
            self.groups,
            1.0,
            0,
            torch.float32,
            "none",
            [],
            "",
        )
