"""launch/m4depthu_ros.launch.py (for ``ros2 launch``; the launch packages are not installed here):
with stand-ins for ``launch`` and ``launch_ros`` it declares every node parameter and topic, with
the node's defaults, and hands them to the node as ROS types them."""

from __future__ import annotations

import importlib.util
import sys
from types import ModuleType, SimpleNamespace

import pytest

from m4depthu.ros.parameters import DEFAULTS
from tests.helpers import REPO


class _Configuration:
    def __init__(self, name):
        self.name = name

    def perform(self, context):
        return context[self.name]


def _module(name: str, **attributes) -> ModuleType:
    module = ModuleType(name)
    module.__dict__.update(attributes)
    return module


@pytest.fixture
def launch_file(monkeypatch):
    """The launch file's module, imported with stand-ins recording what it builds."""
    stand_ins = {
        "launch": _module("launch", LaunchDescription=list),
        "launch.actions": _module(
            "launch.actions",
            DeclareLaunchArgument=lambda name, default_value, description: SimpleNamespace(
                name=name, default=default_value
            ),
            OpaqueFunction=lambda function: SimpleNamespace(function=function),
        ),
        "launch.substitutions": _module("launch.substitutions", LaunchConfiguration=_Configuration),
        "launch_ros": _module("launch_ros"),
        "launch_ros.actions": _module("launch_ros.actions", Node=lambda **kwargs: kwargs),
    }
    for name, module in stand_ins.items():
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location("m4depthu_ros_launch", REPO / "launch" / "m4depthu_ros.launch.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _launch(module, **overrides) -> dict:
    *arguments, opaque = module.generate_launch_description()
    context = {argument.name: argument.default for argument in arguments} | overrides
    (node,) = opaque.function(context)
    return node


def test_every_node_parameter_is_a_launch_argument_with_the_nodes_default(launch_file):
    assert set(launch_file.PARAMETERS) == set(DEFAULTS)
    node = _launch(launch_file, checkpoint="best.ckpt")
    (parameters,) = node["parameters"]
    # What is not given is the node's own default (input_size: not passed at all).
    assert parameters == {name: value for name, value in DEFAULTS.items() if value is not None} | {
        "checkpoint": "best.ckpt"
    }
    assert node["executable"] == "m4depthu-ros" and node["name"] == "m4depthu"
    topics = ["image", "camera_info", "pose", "odom", "depth", "depth_uncertainty", "depth_lower", "depth_upper"]
    assert node["remappings"] == [(topic, topic) for topic in topics]


def test_launch_arguments_are_typed_as_ros_types_parameter_text(launch_file):
    node = _launch(
        launch_file,
        checkpoint="1",
        input_size="[384, 512]",
        cpu_threads="2",
        precision="bf16",
        max_pose_delay="0.02",
        image="/cam/image_raw",
        pose_type="odom",
        odom="/vio/odom",
    )
    (parameters,) = node["parameters"]
    assert parameters["checkpoint"] == "1" and parameters["input_size"] == [384, 512]
    assert parameters["cpu_threads"] == 2 and parameters["max_pose_delay"] == 0.02 and parameters["pose_type"] == "odom"
    assert ("image", "/cam/image_raw") in node["remappings"] and ("odom", "/vio/odom") in node["remappings"]
