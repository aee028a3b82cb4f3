"""The int8 deploy path: quantisation arithmetic, calibration on the stream, what is converted."""

import copy
import io
import subprocess
import sys

import numpy as np
import pytest
import torch
import torch.nn.functional as F

import m4depthu.inference.int8 as int8
import m4depthu.inference.precision as precision
from m4depthu.inference import Predictor
from m4depthu.inference.int8 import (
    DEFAULT_CALIBRATION_CALLS,
    FULL_RANGE,
    INT16_MAX,
    SEVEN_BIT_ACTIVATIONS,
    SEVEN_BIT_WEIGHTS,
    Int8Conv2d,
    equalization_divisor,
    input_quantization,
    integer_convolution,
    native_int8_scheme,
    onednn_int8_available,
    onednn_int8_convolution,
    overflowing_probe,
    quantize_weight_per_channel,
)
from m4depthu.inference.precision import refiner_precision, set_refiner_precision
from tests import helpers
from tests.test_fast_paths import _stream

needs_int8 = pytest.mark.skipif(not onednn_int8_available(), reason="PyTorch built without oneDNN int8 convolutions")


def _exact_schemes() -> list:
    """The schemes this CPU computes exactly: the one it takes, and the two int16-safe ones (exact on
    every CPU, so their arithmetic is tested everywhere); full range only where it is native."""
    schemes = [native_int8_scheme()] if native_int8_scheme() is not None else []
    return schemes + [s for s in (SEVEN_BIT_ACTIVATIONS, SEVEN_BIT_WEIGHTS) if s not in schemes]


EXACT_SCHEMES = _exact_schemes() if onednn_int8_available() else []


def test_input_quantization_by_hand():
    scale, zero_point = input_quantization(-1.0, 3.0)
    assert scale == pytest.approx(4.0 / 255) and zero_point == 64  # round(1 / (4 / 255)) = round(63.75)
    assert input_quantization(2.0, 5.0) == (pytest.approx(5.0 / 255), 0)  # 0 is always representable
    assert input_quantization(-6.0, -1.0) == (pytest.approx(6.0 / 255), 255)
    assert input_quantization(0.0, 0.0) == (1.0, 0)  # constant zero: any scale
    scale, zero_point = input_quantization(-1.0, 3.0, max_code=127)  # 7-bit activations
    assert scale == pytest.approx(4.0 / 127) and zero_point == 32  # round(31.75)
    assert input_quantization(-6.0, -1.0, max_code=127) == (pytest.approx(6.0 / 127), 127)


def test_seven_bit_input_codes_stay_below_128(monkeypatch):
    x = torch.tensor([-1e6, -1.0, 0.0, 0.5, 1.0, 2.0, 1e6]).view(1, 7, 1, 1)
    for one_pass in sorted({int8._one_pass_quantization(), False}):
        monkeypatch.setattr(int8, "_one_pass_quantization", lambda: one_pass)
        q = int8.quantize_input(x, 127 / 2.0, 10, max_code=127)  # beyond the calibrated range: clamped at 127
        assert q.flatten().tolist() == [0, 0, 10, 42, 74, 127, 127]  # round(0.5 * 63.5) = 32 (+10)


def test_schemes_are_named_by_their_integer_ranges():
    assert FULL_RANGE.largest_pair_sum == 2 * 255 * 127 > INT16_MAX
    assert SEVEN_BIT_ACTIVATIONS.largest_pair_sum == 32258 <= INT16_MAX
    assert SEVEN_BIT_WEIGHTS.largest_pair_sum == 32640 <= INT16_MAX
    q, scale = quantize_weight_per_channel(torch.tensor([-0.5, 0.25, 0.1]).view(1, 3, 1, 1), max_code=64)
    assert q.flatten().tolist() == [-64, 32, 13] and scale.tolist() == pytest.approx([0.5 / 64])


@needs_int8
def test_int16_pair_saturation_is_detected_and_the_chosen_scheme_avoids_it():
    # Full-range codes and weights: every pair of products (2 x 255 x 127 = 64770) overflows int16.
    codes, weight = overflowing_probe(FULL_RANGE)
    exact = integer_convolution(codes, 0, weight)
    assert exact.abs().max() > 2 * INT16_MAX  # the case really is one a saturating kernel gets wrong
    with torch.inference_mode():
        full = onednn_int8_convolution(codes, 0, weight).double()
    scheme = native_int8_scheme()
    if scheme is None:
        pytest.skip("no exact int8 scheme on this CPU (int8 refused: test_int8_is_refused_where_it_cannot_run)")
    if torch.equal(full, exact):  # VNNI / AMX: products accumulated in int32
        assert scheme is FULL_RANGE
    else:  # no VNNI: pair sums saturate at +-32767, so the results are too small in magnitude
        assert full.abs().max() < exact.abs().max()
        assert scheme is int8.REDUCED_RANGE and scheme.largest_pair_sum <= INT16_MAX
    # The chosen scheme at the edges of its own ranges is exact, here and with a zero point.
    for zero_point in (0, scheme.activation_max // 3):
        codes, weight = overflowing_probe(scheme)
        with torch.inference_mode():
            got = onednn_int8_convolution(codes, zero_point, weight).double()
        assert torch.equal(got, integer_convolution(codes, zero_point, weight))


@needs_int8
def test_cpu_flags_predict_the_scheme():
    has_dot_product = int8.cpu_has_int8_dot_product()
    import os
    import platform

    if platform.machine().lower() not in ("x86_64", "amd64"):
        pytest.skip("VNNI / AMX-INT8 are x86 flags")
    if has_dot_product is None or any(os.environ.get(k) for k in ("ONEDNN_MAX_CPU_ISA", "DNNL_MAX_CPU_ISA")):
        pytest.skip("no /proc/cpuinfo, or oneDNN's ISA capped: the flags do not say what oneDNN runs")
    assert (native_int8_scheme() is FULL_RANGE) is has_dot_product


def test_cpu_int8_dot_product_flags(tmp_path):
    for flags, expected in (
        ("fma avx2", False),
        ("avx2 avx_vnni", True),
        ("avx512f avx512_vnni", True),
        ("amx_tile amx_int8", True),
    ):
        (tmp_path / "cpuinfo").write_text(f"processor : 0\nflags : {flags}\n")
        assert int8.cpu_has_int8_dot_product(tmp_path / "cpuinfo") is expected
    assert int8.cpu_has_int8_dot_product(tmp_path / "absent") is None


@pytest.mark.parametrize("per_channel", [False, True])
def test_one_pass_input_quantization_equals_the_elementwise_fallback(monkeypatch, per_channel):
    torch.manual_seed(0)
    x = (torch.randn(2, 16, 9, 7) * 3).contiguous(memory_format=torch.channels_last)
    multiplier = (torch.rand(1, 16, 1, 1) + 0.5) * (255 / 6) if per_channel else 255 / 6
    first = float(multiplier[0, 0, 0, 0]) if per_channel else multiplier
    x[0, 0, 0, :3] = torch.tensor([-1e6, 1e6, -120 / first])  # clamped low, high; code 0 (the zero point's value)
    assert int8._one_pass_quantization() is hasattr(torch, "quantize_per_tensor")  # the probe, before it is patched
    one_pass = int8.quantize_input(x, multiplier, 120)
    monkeypatch.setattr(int8, "_one_pass_quantization", lambda: False)
    fallback = int8.quantize_input(x, multiplier, 120)
    by_hand = torch.clamp(torch.round(x.double() * (multiplier.double() if per_channel else multiplier)) + 120, 0, 255)
    for q in (one_pass, fallback):
        assert q.dtype is torch.uint8 and q.shape == x.shape and q.is_contiguous(memory_format=torch.channels_last)
        assert (q.double() - by_hand).abs().max() <= 1  # float32 products may round a tie the other way
        assert (q.double() != by_hand).float().mean() < 1e-3
        assert q[0, 0, 0, :3].tolist() == [0, 255, 0]
    assert torch.equal(one_pass, fallback)
    assert torch.equal(one_pass + 0, one_pass) and int(one_pass.sum()) == int(fallback.sum())  # a plain uint8 tensor


def test_weight_quantization_per_output_channel():
    weight = torch.zeros(3, 2, 3, 3)
    weight[0] = torch.linspace(-0.5, 0.25, 18).view(2, 3, 3)
    weight[1] = torch.linspace(-1e-4, 3e-4, 18).view(2, 3, 3)  # 3 orders of magnitude smaller: own scale
    q, scale = quantize_weight_per_channel(weight)
    assert q.dtype is torch.int8 and scale.shape == (3,)
    assert scale.tolist() == pytest.approx([0.5 / 127, 3e-4 / 127, 1.0])  # zero channel: scale 1
    assert q[0].min() == -127 and q[1].max() == 127 and q[2].abs().max() == 0
    error = (q.float() * scale[:, None, None, None] - weight).abs()
    assert torch.all(error <= scale[:, None, None, None] / 2 + 1e-12)


@needs_int8
@pytest.mark.parametrize("scheme", EXACT_SCHEMES, ids=lambda s: s.name)
def test_int8_conv_calibrates_then_computes_the_quantised_convolution(scheme):
    torch.manual_seed(0)
    conv = torch.nn.Conv2d(16, 24, 3, padding=1)
    calibration = [torch.randn(1, 16, 12, 10) * s for s in (1.0, 2.0, 0.5)]
    layer = Int8Conv2d(conv, calibration_calls=3, scheme=scheme)
    assert Int8Conv2d(conv).scheme is native_int8_scheme()
    with torch.inference_mode():
        for x in calibration:  # calibrating: the float32 convolution itself
            assert not layer.calibrated
            assert torch.equal(layer(x), conv(x))
        assert layer.calibrated and layer.calls == 3
        low = min(float(x.min()) for x in calibration)
        high = max(float(x.max()) for x in calibration)
        a_max, w_max = scheme.activation_max, scheme.weight_max
        assert (layer.input_scale, layer.input_zero_point) == input_quantization(low, high, a_max)
        x = (torch.randn(2, 16, 12, 10) * 1.5).contiguous(memory_format=torch.channels_last)
        out = layer(x)
        # The same arithmetic by hand in float64: dequantised input and weights, float bias.
        s, z = layer.input_scale, layer.input_zero_point
        x_q = (torch.clamp(torch.round(x.double() / s) + z, 0, a_max) - z) * s
        q, w_scale = quantize_weight_per_channel(conv.weight, w_max)
        assert q.abs().max() == w_max
        expected = F.conv2d(x_q, q.double() * w_scale.double()[:, None, None, None], conv.bias.double(), padding=1)
        exact = conv(x)
    assert out.dtype is torch.float32 and out.shape == (2, 24, 12, 10)
    assert torch.allclose(out.double(), expected, rtol=1e-4, atol=1e-4 * expected.abs().max().item())
    relative = ((out - exact).norm() / exact.norm()).item()
    assert 1e-4 < relative < 3e-2  # int8 ran (not the float path), and quantisation costs ~1 %
    copied = copy.deepcopy(layer)  # oneDNN's opaque packed weight is packed again, not copied
    buffer = io.BytesIO()
    torch.save(layer, buffer)
    buffer.seek(0)
    with torch.inference_mode():
        assert torch.equal(copied(x), out)
        assert torch.equal(torch.load(buffer, weights_only=False)(x), out)
    with pytest.raises(RuntimeError, match="inference-only"):
        layer(torch.randn(1, 16, 12, 10, requires_grad=True))


def test_equalization_divisor_by_hand():
    low = torch.tensor([-4.0, 0.0, -0.5, 0.0])
    high = torch.tensor([2.0, 9.0, 0.25, 0.0])  # the last channel is dead
    weight = torch.zeros(2, 4, 3, 3)
    weight[0, :, 1, 1] = torch.tensor([0.5, -1.0, 2.0, 3.0])
    weight[1, :, 0, 0] = torch.tensor([-0.25, 0.5, 8.0, 1.0])
    reach, weight_reach = torch.tensor([4.0, 9.0, 0.5, 0.0]), torch.tensor([0.5, 1.0, 8.0, 3.0])
    full = equalization_divisor(low, high, weight, 1.0)
    assert full.tolist() == pytest.approx([4.0, 9.0, 0.5, 1.0])  # every live channel's range becomes [-1, 1]
    half = equalization_divisor(low, high, weight, 0.5)
    expected = (reach.sqrt() / weight_reach.sqrt()).tolist()
    assert half.tolist()[:3] == pytest.approx(expected[:3]) and half[3] == 1.0
    weight[:, 0] = 0.0  # a channel no output reads: left alone
    assert equalization_divisor(low, high, weight, 0.5)[0] == 1.0


@needs_int8
@pytest.mark.parametrize("scheme", EXACT_SCHEMES, ids=lambda s: s.name)
def test_channel_equalization_computes_the_same_convolution_and_serves_unlike_ranges(scheme):
    torch.manual_seed(0)
    conv = torch.nn.Conv2d(8, 16, 3, padding=1)
    ranges = torch.tensor([50.0, 0.02, 1.0, 0.05, 3.0, 0.01, 8.0, 0.5]).view(1, 8, 1, 1)  # unlike channels
    with torch.no_grad():  # ... that all matter: small inputs, large weights (as a trained network has them)
        conv.weight /= ranges.view(1, 8, 1, 1)
    calibration = [torch.randn(1, 8, 10, 12) * ranges for _ in range(3)]
    x = (torch.randn(2, 8, 10, 12) * ranges).contiguous(memory_format=torch.channels_last)
    plain = Int8Conv2d(conv, calibration_calls=3, scheme=scheme)
    equalized = Int8Conv2d(conv, calibration_calls=3, channel_equalization=0.5, scheme=scheme)
    with pytest.raises(ValueError, match="channel_equalization"):
        Int8Conv2d(conv, channel_equalization=1.5)
    with torch.inference_mode():
        for c in calibration:
            assert torch.equal(equalized(c), conv(c))  # calibration frames: the float32 convolution
            plain(c)
        exact, out, out_plain = conv(x), equalized(x), plain(x)
        # By hand in float64: x[:, c] / d[c] quantised per tensor, w[:, c] * d[c] per output channel.
        low = torch.stack([c.amin(dim=(0, 2, 3)) for c in calibration]).amin(0)
        high = torch.stack([c.amax(dim=(0, 2, 3)) for c in calibration]).amax(0)
        divisor = equalization_divisor(low, high, conv.weight, 0.5)
        assert torch.equal(equalized.channel_divisor, divisor)
        a_max = scheme.activation_max
        s, z = input_quantization(float((low / divisor).min()), float((high / divisor).max()), a_max)
        assert (equalized.input_scale, equalized.input_zero_point) == (s, z)
        x_eq = x.double() / divisor.double().view(1, -1, 1, 1)
        x_q = (torch.clamp(torch.round(x_eq / s) + z, 0, a_max) - z) * s
        q, w_scale = quantize_weight_per_channel(conv.weight * divisor.view(1, -1, 1, 1), scheme.weight_max)
        expected = F.conv2d(x_q, q.double() * w_scale.double()[:, None, None, None], conv.bias.double(), padding=1)
    assert torch.allclose(out.double(), expected, rtol=1e-4, atol=1e-4 * expected.abs().max().item())
    assert out.is_contiguous(memory_format=torch.channels_last)
    # The small channels vanish under one per-tensor scale set by the 50-wide one; equalised they count.
    error = ((out - exact).norm() / exact.norm()).item()
    error_plain = ((out_plain - exact).norm() / exact.norm()).item()
    assert error < 0.2 * error_plain and error < 0.05, (error, error_plain)


@needs_int8
def test_int8_conv_leaky_relu_is_exact_while_calibrating():
    torch.manual_seed(1)
    conv = torch.nn.Conv2d(8, 8, 3, padding=1)
    layer = Int8Conv2d(conv, calibration_calls=2)
    x = torch.randn(1, 8, 9, 9)
    with torch.inference_mode():
        from m4depthu.model.fused_conv import conv_leaky_relu

        assert torch.equal(conv_leaky_relu(layer, x, 0.1), conv_leaky_relu(conv, x, 0.1))
        conv_leaky_relu(layer, x, 0.1)
        assert layer.calibrated
        out = conv_leaky_relu(layer, x, 0.1)
        assert torch.allclose(out, F.leaky_relu(layer(x), 0.1))
        assert (out < 0).any()  # the negative side keeps its slope


@needs_int8
def test_int8_network_streams_calibration_frames_exactly_then_int8():
    exact = helpers.tiny_net()
    reduced = set_refiner_precision(copy.deepcopy(exact), "int8")
    assert refiner_precision(reduced) == "int8"
    for level in reduced.levels:
        kinds = [type(conv).__name__ for conv in level.refiner.trunk]
        assert kinds == ["Int8Conv2d"] * (len(kinds) - 1) + ["Conv2d"]
        equalization = [conv.channel_equalization for conv in level.refiner.trunk[:-1]]
        assert equalization == [precision.INT8_FIRST_CONV_EQUALIZATION] + [0.0] * (len(kinds) - 2)
        assert 0.0 < precision.INT8_FIRST_CONV_EQUALIZATION <= 1.0
        assert isinstance(level.refiner.parallax_head[-1], torch.nn.Conv2d)
        assert isinstance(level.refiner.uncertainty_head[-1], torch.nn.Conv2d)
    frames = DEFAULT_CALIBRATION_CALLS + 4  # frame 0 runs no refiner: frames 1..8 calibrate
    a, b = _stream(exact, frames=frames), _stream(reduced, frames=frames)
    for t, (x, y) in enumerate(zip(a, b)):
        if t <= DEFAULT_CALIBRATION_CALLS:
            assert torch.equal(x, y), t
        else:
            relative = ((y - x).abs() / x.abs().clamp_min(0.1)).flatten()
            assert torch.isfinite(y).all() and relative.max() > 0, t  # int8 ran
            assert relative.median() < 0.1, (t, relative.median())
    assert list(reduced.state_dict()) == list(exact.state_dict())  # same keys: a checkpoint loads either way
    assert all(torch.equal(v, exact.state_dict()[k]) for k, v in reduced.state_dict().items())
    reduced.load_state_dict(exact.state_dict())  # new weights: calibration starts again
    assert not any(conv.calibrated for level in reduced.levels for conv in level.refiner.trunk[:-1])
    assert all(torch.equal(x, y) for x, y in zip(a[:4], _stream(reduced, frames=4)))
    back = set_refiner_precision(reduced, "float32")  # the float32 convolutions were kept untouched
    assert refiner_precision(back) == "float32"
    assert all(torch.equal(x, y) for x, y in zip(_stream(exact), _stream(back)))


@needs_int8
def test_a_scheme_given_to_set_refiner_precision_reaches_every_int8_convolution():
    net = set_refiner_precision(helpers.tiny_net(), "int8", int8_scheme=SEVEN_BIT_WEIGHTS)
    schemes = {conv.scheme for level in net.levels for conv in level.refiner.trunk if isinstance(conv, Int8Conv2d)}
    assert schemes == {SEVEN_BIT_WEIGHTS}
    assert precision.int8_scheme_name(net) == SEVEN_BIT_WEIGHTS.name
    default = set_refiner_precision(helpers.tiny_net(), "int8")
    assert precision.int8_scheme_name(default) == native_int8_scheme().name


def test_int8_is_refused_where_it_cannot_run(monkeypatch):
    monkeypatch.setattr(precision, "native_int8_scheme", lambda: None)  # no exact int8 arithmetic here
    with pytest.raises(ValueError, match="not exact even with 7-bit activations"):
        set_refiner_precision(helpers.tiny_net(), "int8")
    monkeypatch.setattr(int8, "native_int8_scheme", lambda: None)
    with pytest.raises(ValueError, match="not exact even with 7-bit activations"):
        Int8Conv2d(torch.nn.Conv2d(2, 2, 3, padding=1))
    monkeypatch.setattr(precision, "onednn_int8_available", lambda: False)
    with pytest.raises(ValueError, match="oneDNN int8 convolutions"):
        set_refiner_precision(helpers.tiny_net(), "int8")
    with pytest.raises(ValueError, match="calibration_calls=0"):
        Int8Conv2d(torch.nn.Conv2d(2, 2, 3, padding=1), calibration_calls=0)
    with pytest.raises(ValueError, match="groups=1"):
        Int8Conv2d(torch.nn.Conv2d(4, 4, 3, padding=1, groups=2))


@needs_int8
def test_predictor_int8():
    net = helpers.tiny_net()
    predictor = Predictor(copy.deepcopy(net), input_size=(64, 64), precision="int8", cpu_threads="torch")
    assert predictor.precision == "int8"
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (64, 64, 3), dtype=np.uint8)
    motion = {"rotation": [1.0, 0.0, 0.0, 0.0], "translation": [0.0, 0.0, 0.5]}
    for t in range(DEFAULT_CALIBRATION_CALLS + 2):
        result = predictor.step(image, (40.0, 40.0, 32.0, 32.0), **({} if t == 0 else motion))
        assert result.depth.dtype == np.float32 and np.isfinite(result.depth).all()
    assert all(conv.calibrated for level in predictor.net.levels for conv in level.refiner.trunk[1:-1])
    assert precision.int8_scheme_name(predictor.net) == native_int8_scheme().name  # what eval / predict record
    assert precision.int8_scheme_name(net) is None


@needs_int8
@pytest.mark.parametrize("isa", ["AVX512_CORE_VNNI", "AVX2"])
def test_int8_runs_on_cpus_without_amx(isa):
    # oneDNN capped to an ISA stands for a CPU without AMX (VNNI) or without VNNI (AVX2 only).
    code = (
        "import torch\nfrom m4depthu.inference.precision import set_refiner_precision\n"
        "from tests import helpers\nfrom tests.test_fast_paths import _stream\n"
        "from m4depthu.inference.int8 import FULL_RANGE, kernel_is_exact, native_int8_scheme\n"
        "d = _stream(set_refiner_precision(helpers.tiny_net(), 'int8'), frames=11)\n"
        "assert all(torch.isfinite(x).all() for x in d)\n"
        "print('ok', kernel_is_exact(native_int8_scheme()), "
        "kernel_is_exact(FULL_RANGE), native_int8_scheme() is FULL_RANGE)\n"
    )
    env = {**__import__("os").environ, "ONEDNN_MAX_CPU_ISA": isa}
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=180, check=False
    )
    assert done.returncode == 0 and "ok" in done.stdout, done.stderr[-2000:]
    # Under the cap, the scheme chosen is one the capped kernel computes exactly, and full range is
    # chosen exactly when the capped kernel is exact at full range (it is not where pairs saturate).
    chosen_exact, full_exact, chose_full = done.stdout.split()[-3:]
    assert chosen_exact == "True" and chose_full == full_exact, done.stdout


@needs_int8
def test_int8_calibration_frames_equal_the_unfused_float32_path():
    # Where the float path is not fused (fuse_on_cpu off, autocast, dispatch modes) a calibrating
    # Int8Conv2d must still observe each input once: calibration ends after its 8 frames, not 4.
    from m4depthu.model.fast_paths import fast_paths

    exact = helpers.tiny_net()
    reduced = set_refiner_precision(copy.deepcopy(exact), "int8")
    with fast_paths(fuse_on_cpu=False):
        a, b = (
            _stream(exact, frames=DEFAULT_CALIBRATION_CALLS + 2),
            _stream(reduced, frames=DEFAULT_CALIBRATION_CALLS + 2),
        )
    assert all(
        torch.equal(x, y) for x, y in zip(a[: DEFAULT_CALIBRATION_CALLS + 1], b[: DEFAULT_CALIBRATION_CALLS + 1])
    )
    assert not torch.equal(a[-1], b[-1])  # then int8
