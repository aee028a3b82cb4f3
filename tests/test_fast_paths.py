"""The CPU fast paths: fused conv + LeakyReLU (exact) and the reduced-precision refiners (deploy)."""

import copy
import warnings

import numpy as np
import pytest
import torch
import torch.nn.functional as F

import m4depthu.model.fused_conv as fused_conv
from m4depthu.inference import Predictor
from m4depthu.inference.precision import (
    cpu_has_native_bf16,
    onednn_has_bf16_convolution,
    precision_dtype,
    refiner_precision,
    resolve_precision,
    set_refiner_precision,
)
from m4depthu.model import M4DepthU
from m4depthu.model.encoder import FeaturePyramidEncoder
from m4depthu.model.fast_paths import fast_paths
from m4depthu.model.fused_conv import can_fuse, conv_leaky_relu
from m4depthu.model.refiner import ParallaxRefiner
from tests import helpers

needs_bf16_convolution = pytest.mark.skipif(
    not onednn_has_bf16_convolution(), reason="this CPU has no bfloat16 convolution (AVX2 only)"
)

needs_fused_kernel = pytest.mark.skipif(not fused_conv._AVAILABLE, reason="PyTorch built without oneDNN")


def _stream(net, frames=3, size=64, seed=1):
    """Depth maps of a short stream of random frames with a constant forward motion."""
    g = torch.Generator().manual_seed(seed)
    images = torch.rand(frames, 1, 3, size, size, generator=g)
    rotation = torch.tensor([[0.9999, 0.005, 0.01, 0.0]])
    rotation = rotation / rotation.norm()
    translation = torch.tensor([[0.05, -0.02, 0.4]])
    focal, principal = torch.tensor([[size * 0.6, size * 0.6]]), torch.tensor([[size / 2, size / 2]])
    state, depths = None, []
    with torch.inference_mode():
        for t in range(frames):
            out, state = net.step(images[t], rotation, translation, focal, principal, t == 0, state)
            depths.append(out["depth"])
    return depths


@needs_fused_kernel
@pytest.mark.parametrize("channels_last", [False, True])
@pytest.mark.parametrize("stride,padding", [(1, 1), (2, 0)])
def test_fused_conv_equals_conv_then_leaky_relu(channels_last, stride, padding):
    torch.manual_seed(0)
    conv = torch.nn.Conv2d(12, 20, 3, stride=stride, padding=padding)
    x = torch.randn(2, 12, 17, 16) * 3
    if channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    with torch.inference_mode():
        assert can_fuse(conv, x)
        fused = conv_leaky_relu(conv, x, 0.1)
        reference = F.leaky_relu(conv(x), 0.1)
    assert fused.shape == reference.shape == ((2, 20, 17, 16) if stride == 1 else (2, 20, 8, 7))
    if channels_last:  # the layout is kept: no re-layout between the refiner's convs
        assert fused.is_contiguous(memory_format=torch.channels_last)
    assert torch.allclose(fused, reference, rtol=1e-5, atol=1e-5)
    assert (fused < 0).any()  # the negative slope was applied, not a plain ReLU
    assert torch.allclose(fused[fused < 0], reference[fused < 0], rtol=1e-5, atol=1e-6)


def test_fused_path_is_not_taken_where_it_cannot_be():
    conv = torch.nn.Conv2d(4, 4, 3, padding=1)
    x = torch.randn(1, 4, 8, 8)
    assert not can_fuse(conv, x)  # gradients recorded: the fused kernel has no autograd formula
    with torch.no_grad():
        assert can_fuse(conv, x) == fused_conv._AVAILABLE
        assert not can_fuse(conv, x.double())
        assert not can_fuse(torch.nn.Conv2d(4, 4, 3, padding="same"), x)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            assert not can_fuse(conv, x)  # autocast would not apply to the fused kernel
        from torch.utils.flop_counter import FlopCounterMode

        counter = FlopCounterMode(display=False)
        with counter:
            assert not can_fuse(conv, x)
            conv_leaky_relu(conv, x)
        assert counter.get_total_flops() == 2 * 4 * 4 * 9 * 64  # FLOPs of the plain conv, counted
        with fast_paths(fuse_on_cpu=False):
            assert not can_fuse(conv, x)
    # training: the unfused path, and gradients flow
    y = conv_leaky_relu(conv, x.requires_grad_())
    y.sum().backward()
    assert x.grad is not None and conv.weight.grad is not None


@needs_fused_kernel
def test_network_outputs_do_not_depend_on_the_fusion():
    net = helpers.tiny_net()
    fused = _stream(net)
    with fast_paths(fuse_on_cpu=False):
        plain = _stream(net)
    for a, b in zip(fused, plain):
        assert torch.allclose(a, b, rtol=1e-4, atol=1e-5)


def test_encoder_and_refiner_fused_equal_unfused():
    torch.manual_seed(0)
    encoder, refiner = FeaturePyramidEncoder((8, 16)), ParallaxRefiner(30)
    image, x = torch.rand(1, 3, 32, 32), torch.randn(1, 30, 16, 16)
    with torch.inference_mode():
        fast = encoder(image), refiner(x)
    with torch.no_grad(), torch.enable_grad():  # grad mode on: the unfused path
        slow = encoder(image), refiner(x)
    assert len(fast[0]) == 2 and len(fast[1]) == 3
    for a, b in [*zip(fast[0], slow[0]), *zip(fast[1], slow[1])]:
        assert a.shape == b.shape
        assert torch.allclose(a, b, rtol=1e-5, atol=1e-5)  # float rounding of the accumulation order


def test_precision_names_and_errors():
    assert precision_dtype("float32") is torch.float32 and precision_dtype("bf16") is torch.bfloat16
    assert precision_dtype("fp16") is torch.float16
    net = M4DepthU(levels=3, encoder_channels=(8, 8, 8))
    with pytest.raises(
        ValueError, match=r"precision='int4'; expected one of \['float32', 'bf16', 'fp16', 'int8', 'auto'\]"
    ):
        set_refiner_precision(net, "int4")
    with pytest.raises(ValueError, match="'fp16' is for CUDA"):
        set_refiner_precision(net, "fp16")
    assert refiner_precision(net) == "float32"


def test_bf16_support_is_read_from_cpuinfo_and_a_missing_unit_warns(tmp_path, monkeypatch):
    import m4depthu.inference.precision as precision

    with_amx, without = tmp_path / "amx", tmp_path / "plain"
    with_amx.write_text("flags\t\t: fpu sse2 avx512f amx_bf16 amx_tile\n")
    without.write_text("flags\t\t: fpu sse2 avx2 avx512f\n")
    assert cpu_has_native_bf16(with_amx) is True
    assert cpu_has_native_bf16(without) is False
    assert cpu_has_native_bf16(tmp_path / "missing") is None
    net = M4DepthU(levels=3, encoder_channels=(8, 8, 8))
    monkeypatch.setattr(precision, "cpu_has_native_bf16", lambda: False)
    monkeypatch.setattr(precision, "onednn_has_bf16_convolution", lambda: True)
    with pytest.warns(RuntimeWarning, match="without AMX or AVX512-BF16"):
        set_refiner_precision(net, "bf16")
    assert refiner_precision(net) == "bf16"  # emulated (AVX-512 without bf16): a warning, not a refusal
    monkeypatch.setattr(precision, "onednn_has_bf16_convolution", lambda: False)
    with pytest.raises(ValueError, match="AVX2 only"):  # no bf16 convolution at all: refused before it crashes
        set_refiner_precision(M4DepthU(levels=3, encoder_channels=(8, 8, 8)), "bf16")


def test_auto_precision_is_bf16_only_where_the_cpu_has_bf16_units(monkeypatch):
    import m4depthu.inference.precision as precision

    for native, convolution, avx2, int8, expected in (
        (True, True, True, True, "bf16"),
        (False, True, False, True, "float32"),
        (True, False, False, True, "float32"),
        (None, True, None, True, "float32"),
        (False, True, True, True, "int8"),
        (True, False, True, True, "int8"),
        (False, True, True, False, "float32"),  # no oneDNN int8 convolutions in this torch
        (False, True, True, "inexact", "float32"),  # int8 convolutions that no scheme makes exact
    ):
        monkeypatch.setattr(precision, "cpu_has_native_bf16", lambda native=native: native)
        monkeypatch.setattr(precision, "onednn_has_bf16_convolution", lambda convolution=convolution: convolution)
        monkeypatch.setattr(precision, "cpu_has_flag", lambda flag, avx2=avx2: avx2 if flag == "avx2" else None)
        monkeypatch.setattr(precision, "onednn_int8_available", lambda int8=int8: bool(int8))
        monkeypatch.setattr(
            precision, "native_int8_scheme", lambda int8=int8: None if int8 == "inexact" else "a scheme"
        )
        assert resolve_precision("auto") == expected, (native, convolution, avx2, int8)
        assert resolve_precision("auto", "cuda") == "float32"  # GPU deploy path not measured yet
    assert resolve_precision("fp16") == "fp16"
    with pytest.raises(ValueError, match="int4"):
        resolve_precision("int4")
    net = M4DepthU(levels=3, encoder_channels=(8, 8, 8))
    monkeypatch.setattr(precision, "cpu_has_native_bf16", lambda: False)
    monkeypatch.setattr(precision, "cpu_has_flag", lambda flag: False)
    assert refiner_precision(set_refiner_precision(net, "auto")) == "float32"


def test_cpu_flags_are_read_from_cpuinfo(tmp_path):
    from m4depthu.inference.precision import cpu_has_flag

    (tmp_path / "cpuinfo").write_text("flags\t\t: fpu sse2 avx2 fma\n")
    assert cpu_has_flag("avx2", tmp_path / "cpuinfo") is True
    assert cpu_has_flag("avx512f", tmp_path / "cpuinfo") is False
    assert cpu_has_flag("avx2", tmp_path / "missing") is None


def test_an_avx2_only_cpu_is_seen_and_bf16_refused(tmp_path):
    import subprocess
    import sys

    # oneDNN capped to AVX2 stands for an AVX2-only CPU (a laptop, a drone computer).
    code = (
        "from m4depthu.inference.precision import onednn_has_bf16_convolution, "
        "resolve_precision, set_refiner_precision\n"
        "from m4depthu.model import M4DepthU\n"
        "assert not onednn_has_bf16_convolution()\n"
        "from m4depthu.inference.precision import cpu_has_flag\n"
        "assert resolve_precision('auto') == ('int8' if cpu_has_flag('avx2') else 'float32')  # no bf16: int8\n"
        "try:\n    set_refiner_precision(M4DepthU(levels=3, encoder_channels=(8, 8, 8)), 'bf16')\n"
        "except ValueError as error:\n    print('refused:', error)\n"
    )
    env = {**__import__("os").environ, "ONEDNN_MAX_CPU_ISA": "AVX2"}
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120, check=False
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert "refused: precision='bf16' needs a CPU with bfloat16 convolutions" in done.stdout


@needs_bf16_convolution
def test_bf16_refiners_only_and_close_to_float32():
    exact = helpers.tiny_net()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a CPU without bf16 units only warns
        reduced = set_refiner_precision(copy.deepcopy(exact), "bf16")
    assert refiner_precision(reduced) == "bf16"
    dtypes = {name: p.dtype for name, p in reduced.named_parameters()}

    def output_conv(name):  # the last conv of each head writes the outputs: kept in float32
        return any(
            f".refiner.{head}.{len(getattr(reduced.levels[0].refiner, head)) - 1}." in name
            for head in ("parallax_head", "uncertainty_head")
        )

    assert all((d is torch.bfloat16) == (".refiner." in name and not output_conv(name)) for name, d in dtypes.items())
    assert sum(d is torch.bfloat16 for d in dtypes.values()) == 2 * 6 * len(
        reduced.levels
    )  # 6 trunk convs, weight + bias
    assert sum(output_conv(name) for name in dtypes) == 4 * len(reduced.levels)
    a, b = _stream(exact), _stream(reduced)
    for t, (x, y) in enumerate(zip(a, b)):
        assert y.dtype is torch.float32 and y.shape == x.shape
        relative = ((y - x).abs() / x.abs().clamp_min(0.1)).flatten()
        if t == 0:
            assert torch.equal(x, y)  # first frame: no refiner runs
        else:
            assert relative.median() < 2e-2, (t, relative.median())
            assert relative.max() > 0  # the bf16 path did run
    set_refiner_precision(reduced, "float32")
    assert refiner_precision(reduced) == "float32"


@needs_bf16_convolution
def test_predictor_precision():
    torch.manual_seed(0)
    net = M4DepthU(levels=4, encoder_channels=(8, 8, 8, 16))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        predictor = Predictor(copy.deepcopy(net), input_size=(64, 64), precision="bf16")
    exact = Predictor(net, input_size=(64, 64))
    assert predictor.precision == "bf16" and refiner_precision(predictor.net) == "bf16"
    assert exact.precision == "float32"
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 255, (64, 64, 3), dtype=np.uint8) for _ in range(3)]
    for t, image in enumerate(images):
        motion = {} if t == 0 else {"rotation": [1.0, 0.0, 0.0, 0.0], "translation": [0.0, 0.0, 0.5]}
        a = exact.step(image, (40.0, 40.0, 32.0, 32.0), **motion)
        b = predictor.step(image, (40.0, 40.0, 32.0, 32.0), **motion)
        assert b.depth.dtype == np.float32 and b.depth.shape == (64, 64)
        assert np.median(np.abs(b.depth - a.depth) / np.maximum(a.depth, 0.1)) < 2e-2
    with pytest.raises(ValueError, match="fp16"):
        Predictor(copy.deepcopy(net), input_size=(64, 64), precision="fp16")


def test_channels_last_encoder_training_equals_nchw():

    torch.manual_seed(0)
    encoder = FeaturePyramidEncoder((8, 16, 16))
    image = torch.rand(2, 3, 32, 32)
    results = {}
    for channels_last in (True, False):
        with fast_paths(train_channels_last_on_cpu=channels_last):
            encoder.zero_grad()
            features = encoder(image)
            sum((f * torch.linspace(-1, 1, f.numel()).view_as(f)).sum() for f in features).backward()
        assert all(f.is_contiguous() for f in features)  # handed on in NCHW either way
        results[channels_last] = ([f.detach() for f in features], [p.grad.clone() for p in encoder.parameters()])
    for a, b in zip(results[True][0], results[False][0]):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    # (the first conv's bias gradient is 0 up to rounding: DINL removes the channel mean)
    scale = max(float(g.abs().max()) for g in results[False][1])
    assert scale > 0
    for a, b in zip(results[True][1], results[False][1]):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5 * scale)


def test_refiner_under_autocast_leaves_the_casts_to_autocast():
    """Under autocast the refiner adds no casts of its own: the outputs are what autocast's convs
    give (bf16), exactly as with plain conv + LeakyReLU layers."""
    torch.manual_seed(0)
    refiner = ParallaxRefiner(12)
    x = torch.randn(1, 12, 8, 8)
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        parallax, memory, uncertainty = refiner(x)
        h = x
        for conv in refiner.trunk:
            h = F.leaky_relu(conv(h), 0.1)
        expected = refiner.parallax_head[0](h)
    assert parallax.dtype == memory.dtype == uncertainty.dtype == torch.bfloat16
    torch.testing.assert_close(parallax, expected[:, :1], rtol=0, atol=0)


def test_fast_paths_switch_restores_and_rejects_unknown_names():
    from m4depthu.model.fast_paths import ALL_OFF, FAST_PATHS

    with fast_paths(**ALL_OFF):
        assert not any(vars(FAST_PATHS).values())
        with fast_paths(fuse_on_cpu=True):
            assert FAST_PATHS.fuse_on_cpu and not FAST_PATHS.sncv_custom_backward
        assert not FAST_PATHS.fuse_on_cpu
    assert all(vars(FAST_PATHS).values())
    with pytest.raises(TypeError, match=r"unknown fast paths \['fuse'\]"):
        with fast_paths(fuse=False):
            pass


def test_the_plain_sncv_formulation_gives_the_same_values_and_gradients():
    from m4depthu.model.cost_volumes import spatial_neighbourhood_cost_volume

    torch.manual_seed(3)
    features = torch.randn(2, 8, 7, 9, dtype=torch.float64, requires_grad=True)
    upstream = torch.randn(2, 49 * 4, 7, 9, dtype=torch.float64)
    got = {}
    for fast in (True, False):
        with fast_paths(sncv_shifted_products=fast):
            out = spatial_neighbourhood_cost_volume(features, 4)
            got[fast] = (out.detach(), torch.autograd.grad(out, features, upstream)[0])
    torch.testing.assert_close(got[True][0], got[False][0], rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(got[True][1], got[False][1], rtol=1e-10, atol=1e-12)


@needs_fused_kernel
def test_inference_does_not_depend_on_the_thread_count():
    """cpu_threads=auto changes the thread count while a stream runs: the fused path gives the
    same bits at 1 and 2 threads. (Unfused 3x3 convs on maps below 32x32, faster by 13 % at
    64x64, did not: up to 0.03 m apart; docs/performance.md.)"""
    net = M4DepthU().eval()
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        one = _stream(net, frames=3, size=64)
        torch.set_num_threads(2)
        two = _stream(net, frames=3, size=64)
    finally:
        torch.set_num_threads(before)
    assert all(torch.equal(a, b) for a, b in zip(one, two))
