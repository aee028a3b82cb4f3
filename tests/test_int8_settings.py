"""The int8 path's switches (``m4depthu.inference.int8.int8_settings``): what benches change instead
of assigning module globals, each for one block, then restored."""

import pytest
import torch

import m4depthu.inference.int8 as int8
from m4depthu.inference.int8 import (
    FIRST_CONV_EQUALIZATION,
    FULL_RANGE,
    INT8_SETTINGS,
    REDUCED_RANGE,
    SEVEN_BIT_WEIGHTS,
    Int8Conv2d,
    int8_settings,
    native_int8_scheme,
    onednn_int8_available,
)
from m4depthu.inference.precision import set_refiner_precision
from tests import helpers

needs_int8 = pytest.mark.skipif(not onednn_int8_available(), reason="PyTorch built without oneDNN int8 convolutions")


def _defaults() -> dict:
    return {
        "one_pass_quantization": INT8_SETTINGS.one_pass_quantization,
        "reduced_range": INT8_SETTINGS.reduced_range,
        "first_conv_equalization": INT8_SETTINGS.first_conv_equalization,
        "input_observer": INT8_SETTINGS.input_observer,
    }


def test_settings_hold_for_the_block_and_are_restored_after_it_even_on_an_error():
    assert _defaults() == {
        "one_pass_quantization": True,
        "reduced_range": REDUCED_RANGE,
        "first_conv_equalization": FIRST_CONV_EQUALIZATION,
        "input_observer": None,
    }
    with int8_settings(one_pass_quantization=False, first_conv_equalization=None) as settings:
        assert settings is INT8_SETTINGS
        assert INT8_SETTINGS.one_pass_quantization is False and INT8_SETTINGS.first_conv_equalization is None
        assert INT8_SETTINGS.reduced_range is REDUCED_RANGE  # unnamed settings unchanged
        with int8_settings(first_conv_equalization=0.5):  # nested: the inner block's value, then the outer's
            assert INT8_SETTINGS.first_conv_equalization == 0.5
        assert INT8_SETTINGS.first_conv_equalization is None
    assert (
        _defaults()["one_pass_quantization"] is True
        and INT8_SETTINGS.first_conv_equalization == FIRST_CONV_EQUALIZATION
    )
    with pytest.raises(RuntimeError, match="inside"), int8_settings(reduced_range=SEVEN_BIT_WEIGHTS):
        raise RuntimeError("inside")
    assert INT8_SETTINGS.reduced_range is REDUCED_RANGE


def test_unknown_settings_and_out_of_range_strengths_are_refused_naming_them():
    with (
        pytest.raises(TypeError, match=r"unknown int8 settings \['one_pass'\]; known: .*one_pass_quantization"),
        int8_settings(one_pass=False),
    ):
        pass
    with (
        pytest.raises(ValueError, match=r"first_conv_equalization=1.5 must be in \[0, 1\]"),
        int8_settings(first_conv_equalization=1.5),
    ):
        pass
    assert INT8_SETTINGS.first_conv_equalization == FIRST_CONV_EQUALIZATION


def test_elementwise_quantization_switch_skips_the_one_pass_kernel_and_gives_the_same_codes(monkeypatch):
    if not int8._one_pass_quantization():
        pytest.skip("this torch has no one-pass quantisation kernel: the fallback is the only path")
    x = torch.linspace(-3.0, 5.0, 2 * 3 * 4 * 4).view(2, 3, 4, 4)
    one_pass = int8.quantize_input(x, 255 / 8.0, 96)
    assert int8.one_pass_quantization() is True

    def no_kernel(*args, **kwargs):
        raise AssertionError("quantize_per_tensor called although one_pass_quantization=False")

    monkeypatch.setattr(torch, "quantize_per_tensor", no_kernel)
    with int8_settings(one_pass_quantization=False):
        assert int8.one_pass_quantization() is False
        assert torch.equal(int8.quantize_input(x, 255 / 8.0, 96), one_pass)
    with pytest.raises(AssertionError, match="although"):  # outside the block the kernel is taken again
        int8.quantize_input(x, 255 / 8.0, 96)


@needs_int8
def test_reduced_range_switch_changes_the_scheme_of_cpus_without_an_int8_dot_product():
    native = native_int8_scheme()
    if native is None:
        pytest.skip("no exact int8 scheme on this CPU")
    with int8_settings(reduced_range=SEVEN_BIT_WEIGHTS):
        # VNNI / AMX CPUs keep the full range; the others take the reduced scheme asked for (exact there too)
        assert native_int8_scheme() is (FULL_RANGE if native is FULL_RANGE else SEVEN_BIT_WEIGHTS)
        assert Int8Conv2d(torch.nn.Conv2d(4, 4, 3, padding=1)).scheme is native_int8_scheme()
    assert native_int8_scheme() is native


@needs_int8
def test_first_conv_equalization_switch_reaches_set_refiner_precision():
    def first_convs(net):
        return [level.refiner.trunk[0] for level in net.levels]

    default = first_convs(set_refiner_precision(helpers.tiny_net(), "int8"))
    assert {(type(c).__name__, c.channel_equalization) for c in default} == {("Int8Conv2d", FIRST_CONV_EQUALIZATION)}
    with int8_settings(first_conv_equalization=0.75):
        stronger = first_convs(set_refiner_precision(helpers.tiny_net(), "int8"))
    assert {(type(c).__name__, c.channel_equalization) for c in stronger} == {("Int8Conv2d", 0.75)}
    with int8_settings(first_conv_equalization=None):  # that convolution stays float32
        plain = set_refiner_precision(helpers.tiny_net(), "int8")
    assert all(type(c) is torch.nn.Conv2d for c in first_convs(plain))
    assert all(isinstance(level.refiner.trunk[1], Int8Conv2d) for level in plain.levels)  # the others are int8


@needs_int8
def test_input_observer_sees_every_int8_call_of_a_calibrated_convolution_only_inside_the_block():
    torch.manual_seed(0)
    conv = Int8Conv2d(torch.nn.Conv2d(4, 6, 3, padding=1), calibration_calls=2)
    frames = [torch.randn(1, 4, 8, 8) for _ in range(5)]
    seen: list[tuple[torch.nn.Module, torch.Tensor]] = []
    with torch.inference_mode():
        with int8_settings(input_observer=lambda module, x: seen.append((module, x))):
            conv(frames[0])  # calibration calls: float32, not observed
            conv.conv_leaky_relu(frames[1], 0.1)
            assert seen == [] and conv.calibrated
            out = conv(frames[2])
            activated = conv.conv_leaky_relu(frames[3], 0.1)
        conv(frames[4])  # after the block: nothing observes
        assert torch.equal(out, conv(frames[2])) and torch.equal(activated, conv.conv_leaky_relu(frames[3], 0.1))
    assert [m for m, _ in seen] == [conv, conv]
    assert [x is f for (_, x), f in zip(seen, frames[2:4])] == [True, True]
