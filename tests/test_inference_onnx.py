"""ONNX export of the streaming step: named state tensors, first-frame selection, ORT == PyTorch."""

import numpy as np
import pytest
import torch

from m4depthu.model.checkpoint import save_network
from tests import helpers

onnx = pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")

from m4depthu.inference.onnx_export import (  # noqa: E402
    OUTPUT_NAMES,
    OnnxStreamer,
    compare_with_pytorch,
    main,
    state_names,
)

pytestmark = pytest.mark.slow  # the export fixture alone takes ~10 s

HEIGHT, WIDTH = 64, 64


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    net = helpers.tiny_net()
    folder = tmp_path_factory.mktemp("onnx")
    save_network(net, folder / "net.ckpt")
    assert (
        main(
            [
                "--ckpt",
                str(folder / "net.ckpt"),
                "--out",
                str(folder / "step.onnx"),
                "--height",
                str(HEIGHT),
                "--width",
                str(WIDTH),
            ]
        )
        == 0
    )
    return net, folder / "step.onnx"


def test_graph_interface(exported):
    _, path = exported
    model = onnx.load(str(path))
    assert max(o.version for o in model.opset_import if o.domain in ("", "ai.onnx")) >= 17
    inputs = [i.name for i in model.graph.input]
    outputs = [o.name for o in model.graph.output]
    assert inputs == ["image", "rotation", "translation", "focal", "principal", "new_traj"] + state_names(4)
    assert outputs == list(OUTPUT_NAMES) + state_names(4, "next_")
    assert "features_1" in inputs and "uncertainty_4" in inputs and "next_depth_2" in outputs
    shapes = {i.name: [d.dim_value for d in i.type.tensor_type.shape.dim] for i in model.graph.input}
    assert shapes["features_1"] == [1, 8, 32, 32] and shapes["depth_4"] == [1, 1, 4, 4]
    meta = {p.key: p.value for p in model.metadata_props}
    assert meta["levels"] == "4" and meta["uncertainty_mode"] == "relative" and meta["height"] == "64"


def test_onnxruntime_matches_pytorch_over_five_frames(exported):
    net, path = exported
    diff = compare_with_pytorch(net, path, frames=5)
    print("ORT vs PyTorch max relative differences:", {k: f"{v:.2e}" for k, v in diff.items()})
    assert diff["depth_per_step"] < 1e-4
    assert diff["uncertainty_per_step"] < 1e-3
    assert diff["depth_free"] < 1e-2  # random weights amplify float differences through the recurrence


def test_first_frame_selection_ignores_the_state(exported):
    net, path = exported
    streamer = OnnxStreamer(path)
    image = np.random.default_rng(0).random((1, 3, HEIGHT, WIDTH), dtype=np.float32)
    motion = [np.array([[1, 0, 0, 0]], np.float32), np.array([[0, 0, 0.5]], np.float32)]
    camera = [np.array([[32, 32]], np.float32)] * 2
    first = streamer.step(image, *motion, *camera)
    np.testing.assert_array_equal(first["depth"], 1000.0)
    second = streamer.step(image, *motion, *camera)
    assert np.all(second["depth"] < 1000.0)
    with torch.no_grad():
        _, state = net.step(torch.from_numpy(image), *map(torch.from_numpy, motion + camera), True, None)
        expected, _ = net.step(torch.from_numpy(image), *map(torch.from_numpy, motion + camera), False, state)
    np.testing.assert_allclose(second["depth"], expected["depth"].numpy(), rtol=1e-4)
    streamer.reset()  # a new trajectory: the stored state is not used
    np.testing.assert_array_equal(streamer.step(image, *motion, *camera)["depth"], 1000.0)


def test_cli_reports_bad_arguments(exported, tmp_path, capsys):
    assert main(["--ckpt", str(tmp_path / "none.ckpt"), "--out", str(tmp_path / "m.onnx")]) == 2
    assert "checkpoint not found" in capsys.readouterr().err
    checkpoint = exported[1].parent / "net.ckpt"
    assert main(["--ckpt", str(checkpoint), "--out", str(tmp_path / "m.onnx"), "--height", "60", "--width", "64"]) == 2
    assert "multiples of 2^levels = 16" in capsys.readouterr().err
    assert not (tmp_path / "m.onnx").exists()


def test_onnx_streamer_follows_the_stream_contract(exported):
    """step_frame: the same frames give the same outputs as DepthStream, new_traj resets both."""
    from m4depthu.model.stream import DepthStream

    net, path = exported
    streamer, stream = OnnxStreamer(path), DepthStream(net)
    rng = np.random.default_rng(1)
    camera = {"focal": torch.tensor([[32.0, 32.0]]), "principal": torch.tensor([[32.0, 32.0]])}
    for t, new in enumerate([False, False, False, True, False]):  # the first frame starts one without being told
        frame = {
            "image": torch.from_numpy(rng.random((1, 3, HEIGHT, WIDTH), dtype=np.float32)),
            "rotation": torch.tensor([[1.0, 0, 0, 0]]),
            "translation": torch.tensor([[0.0, 0.0, 0.5]]),
            "new_traj": torch.tensor([new]),
            **camera,
        }
        ort, ort_new = streamer.step_frame(frame)
        with torch.no_grad():
            ref, ref_new = stream.step(frame)
        assert ort_new == ref_new == (t in (0, 3))
        np.testing.assert_allclose(ort["depth"], ref["depth"].numpy(), rtol=1e-3, atol=1e-3)


def test_a_calibrated_checkpoint_exports_calibrated_uncertainties(exported, tmp_path):
    import json

    from m4depthu.calibration import UncertaintyCalibration
    from m4depthu.model.checkpoint import load_network, write_calibrated_checkpoint

    net, raw_path = exported
    source = tmp_path / "net.ckpt"
    save_network(net, source)
    calibration = UncertaintyCalibration("relative", [-3.0, 0.0], [-2.0, -1.0], "monotone")
    calibrated = write_calibrated_checkpoint(source, tmp_path / "net.calibrated.ckpt", calibration)
    out = tmp_path / "calibrated.onnx"
    assert main(["--ckpt", str(calibrated), "--out", str(out), "--height", str(HEIGHT), "--width", str(WIDTH)]) == 0
    meta = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    assert json.loads(meta["uncertainty_calibration"])["log_factors"] == [-2.0, -1.0]
    assert (
        json.loads({p.key: p.value for p in onnx.load(str(raw_path)).metadata_props}["uncertainty_calibration"]) is None
    )
    diff = compare_with_pytorch(load_network(calibrated), out, frames=3)
    assert diff["uncertainty_per_step"] < 1e-3
    # and it is not the raw graph: its uncertainties differ from the raw network's
    raw = OnnxStreamer(raw_path)
    cal = OnnxStreamer(out)
    frame = dict(
        image=np.random.default_rng(0).random((1, 3, HEIGHT, WIDTH), dtype=np.float32),
        rotation=np.array([[1.0, 0, 0, 0]], np.float32),
        translation=np.array([[0, 0, 0.5]], np.float32),
        focal=np.array([[32.0, 32.0]], np.float32),
        principal=np.array([[32.0, 32.0]], np.float32),
    )
    for streamer in (raw, cal):
        streamer.step(**frame)
    a, b = raw.step(**frame), cal.step(**frame)
    np.testing.assert_allclose(a["depth"], b["depth"], rtol=1e-6)
    assert not np.allclose(a["rel_uncertainty_depth"], b["rel_uncertainty_depth"])
