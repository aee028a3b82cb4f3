"""The ROS 2 node's parameters, without a ROS graph (m4depthu.ros.parameters is plain Python)."""

import array

import pytest

from m4depthu.model.checkpoint import save_network
from m4depthu.ros.parameters import DEFAULTS, ParameterError, build_predictor, parse_parameters
from tests import helpers


def test_defaults_and_the_forms_ros_gives():
    p = parse_parameters({"checkpoint": "best.ckpt"})
    assert (
        p.input_size,
        p.precision,
        p.interval_coverage,
        p.min_translation,
        p.max_pose_delay,
        p.pose_type,
        p.cpu_threads,
        p.device,
    ) == (None, "float32", 0.9, None, 0.05, "pose", "auto", "cpu")  # min_translation None: auto, the checkpoint's
    # cpu_threads:=1 arrives as an integer, cpu_threads:=auto as a string, input_size as array.array
    assert parse_parameters({"checkpoint": "c", "cpu_threads": 1}).cpu_threads == 1
    assert parse_parameters({"checkpoint": "c", "cpu_threads": "2"}).cpu_threads == 2
    assert parse_parameters({"checkpoint": "c", "cpu_threads": "auto"}).cpu_threads == "auto"
    assert parse_parameters({"checkpoint": "c", "input_size": array.array("q", [64, 96])}).input_size == (64, 96)
    assert parse_parameters({"checkpoint": "c", "input_size": []}).input_size is None
    assert parse_parameters({"checkpoint": "c", "interval_coverage": 0.5, "max_pose_delay": 0}).max_pose_delay == 0.0
    assert parse_parameters({"checkpoint": "c", "min_translation": 1}).min_translation == 1.0  # an integer literal
    assert parse_parameters({"checkpoint": "c", "precision": "int8", "pose_type": "odom"}).pose_type == "odom"
    assert set(DEFAULTS) == {
        "checkpoint",
        "input_size",
        "precision",
        "interval_coverage",
        "min_translation",
        "max_pose_delay",
        "pose_type",
        "cpu_threads",
        "device",
    }


@pytest.mark.parametrize(
    "name, value",
    [
        ("checkpoint", ""),
        ("checkpoint", 3),
        ("input_size", [384]),
        ("input_size", [0, 32]),
        ("input_size", [32.0, 32.0]),
        ("precision", "float16"),
        ("interval_coverage", 1.0),
        ("interval_coverage", 0),
        ("interval_coverage", "0.9"),
        ("min_translation", -0.1),
        ("min_translation", float("nan")),
        ("max_pose_delay", float("inf")),
        ("max_pose_delay", True),
        ("pose_type", "tf"),
        ("cpu_threads", 0),
        ("cpu_threads", "many"),
        ("cpu_threads", 1.5),
        ("device", "gpu"),
    ],
)
def test_a_bad_value_names_its_parameter(name, value):
    with pytest.raises(ParameterError) as error:
        parse_parameters({"checkpoint": "c.ckpt", name: value})
    message = str(error.value)
    assert message.startswith(f"{name}=") and "\n" not in message


@pytest.mark.slow
def test_build_predictor_names_the_parameter_the_network_refuses(tmp_path):
    checkpoint = tmp_path / "net.ckpt"
    save_network(helpers.tiny_net(4), checkpoint, extra={"input_size": [32, 32]})
    predictor = build_predictor(
        parse_parameters({"checkpoint": str(checkpoint), "cpu_threads": 1, "interval_coverage": 0.8})
    )
    assert predictor.input_size == (32, 32) and predictor.interval_coverage == 0.8  # the checkpoint's size
    with pytest.raises(ParameterError, match=r"^input_size=\[30, 32\]"):
        build_predictor(parse_parameters({"checkpoint": str(checkpoint), "input_size": [30, 32], "cpu_threads": 1}))
    with pytest.raises(ParameterError, match=r"^checkpoint='.*missing.ckpt'"):
        build_predictor(parse_parameters({"checkpoint": str(tmp_path / "missing.ckpt")}))


def test_without_rclpy_the_executable_says_why_in_one_line(monkeypatch, capsys):
    from m4depthu.optional_extras import MissingExtraError
    from m4depthu.ros import node

    def missing():
        raise MissingExtraError("rclpy cannot be imported (No module named 'rclpy'): install\nthe ROS 2 wheels")

    monkeypatch.setattr(node, "require_rclpy", missing)
    assert node.main(["m4depthu-ros", "--ros-args", "-p", "checkpoint:=x.ckpt"]) == 2
    assert (
        capsys.readouterr().err
        == "m4depthu-ros: error: rclpy cannot be imported (No module named 'rclpy'): install the ROS 2 wheels\n"
    )
