"""Start the m4depthu ROS 2 node (docs/ros.md) with ``ros2 launch``:

    ros2 launch launch/m4depthu_ros.launch.py checkpoint:=/path/best.ckpt image:=/cam/image_raw \
        camera_info:=/cam/camera_info pose:=/vio/camera_pose

Every node parameter and every topic is a launch argument of the same name; an empty parameter
(the default of ``input_size``) is not passed, so the node uses its own default. A parameter's text
is typed as ROS types ``-p name:=text`` (``cpu_threads:=1`` an integer, ``cpu_threads:=auto`` a
string, ``input_size:="[384, 384]"`` an integer array). ``executable`` is the ``m4depthu-ros``
to run: a full path where the virtual environment holding m4depthu is not on ``PATH``.

It needs a full ROS 2 installation (the ``launch`` and ``launch_ros`` packages, Jazzy or later),
which the ``ros`` extra's wheels do not provide: the tests do not run it.
"""

from __future__ import annotations

import yaml
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription

#: Node parameters: (default text, description). Defaults are the node's.
PARAMETERS: dict[str, tuple[str, str]] = {
    "checkpoint": ("", "path of the m4depthu checkpoint (required)"),
    "input_size": ("", "network input [H, W]; empty: the checkpoint's training size"),
    "precision": ("fp32", "fp32 | bf16 | int8 | fp16 (CUDA) | auto"),
    "interval_coverage": ("0.9", "nominal coverage of depth_lower / depth_upper"),
    "min_translation": (
        "auto",
        "metres moved since the last estimated frame, else skipped; auto: the checkpoint's training spacing",
    ),
    "max_pose_delay": ("0.05", "seconds between an image stamp and the poses it is interpolated from"),
    "pose_type": ("pose", "pose (geometry_msgs/PoseStamped) | odom (nav_msgs/Odometry)"),
    "cpu_threads": ("auto", "auto | number of torch threads"),
    "device": ("auto", "auto | cpu | cuda | cuda:N"),
}
#: Parameters kept as text whatever they look like (a checkpoint named 1.ckpt or true).
TEXT_PARAMETERS = {"checkpoint"}
#: The node's relative topic names: each launch argument remaps it.
TOPICS: dict[str, str] = {
    "image": "sensor_msgs/Image input (rgb8, bgr8, rgba8, bgra8, mono8)",
    "camera_info": "sensor_msgs/CameraInfo of the image",
    "pose": "geometry_msgs/PoseStamped world-from-camera (optical frame), pose_type:=pose",
    "odom": "nav_msgs/Odometry world-from-camera (optical frame), pose_type:=odom",
    "depth": "output: depth, 32FC1 metres",
    "depth_uncertainty": "output: depth uncertainty, 32FC1 metres",
    "depth_lower": "output: lower bound of the interval, 32FC1 metres",
    "depth_upper": "output: upper bound of the interval, 32FC1 metres",
}


def _node(context, *args, **kwargs) -> list[Node]:
    """The node, with the launch arguments' values as parameters and remappings."""
    parameters = {}
    for name in PARAMETERS:
        text = LaunchConfiguration(name).perform(context).strip()
        if text:
            parameters[name] = text if name in TEXT_PARAMETERS else yaml.safe_load(text)
    remappings = [(topic, LaunchConfiguration(topic).perform(context)) for topic in TOPICS]
    return [
        Node(
            executable=LaunchConfiguration("executable").perform(context),
            name=LaunchConfiguration("node_name").perform(context),
            namespace=LaunchConfiguration("namespace").perform(context),
            parameters=[parameters],
            remappings=remappings,
            output="screen",
        )
    ]


def generate_launch_description() -> LaunchDescription:
    """Launch arguments for every parameter and topic, then the node."""
    arguments = [
        DeclareLaunchArgument("executable", default_value="m4depthu-ros", description="the m4depthu-ros to run"),
        DeclareLaunchArgument("node_name", default_value="m4depthu", description="name of the node"),
        DeclareLaunchArgument("namespace", default_value="", description="namespace of the node"),
    ]
    arguments += [
        DeclareLaunchArgument(name, default_value=default, description=description)
        for name, (default, description) in PARAMETERS.items()
    ]
    arguments += [
        DeclareLaunchArgument(topic, default_value=topic, description=description)
        for topic, description in TOPICS.items()
    ]
    return LaunchDescription([*arguments, OpaqueFunction(function=_node)])
