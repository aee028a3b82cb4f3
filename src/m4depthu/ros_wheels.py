"""Where the ``ros`` extra's ROS 2 wheels exist, and the one-line reason when rclpy cannot be imported.

The registry's ROS 2 wheels (``ros-rclpy`` and the message packages) are built for CPython 3.10-3.14
on Linux x86_64 (manylinux_2_28: glibc 2.28 or newer). pyproject.toml's ``ros`` extra requires them
under :data:`ROS_WHEELS_MARKER` only, so that ``pip install -e ".[ros]"`` elsewhere installs the
rest and the node runs on a sourced ROS 2 installation's rclpy, or says with :func:`require_rclpy`
why it cannot.
"""

from __future__ import annotations

import importlib
import os
import platform
import sys
from types import ModuleType

from m4depthu.optional_extras import MissingExtraError

#: The environment marker of every requirement of the ``ros`` extra (tests/test_packaging.py checks).
ROS_WHEELS_MARKER = "sys_platform == 'linux' and platform_machine == 'x86_64' and python_version < '3.15'"
#: What the wheels cover, in words.
ROS_WHEELS_COVER = "CPython 3.10-3.14 on Linux x86_64 (glibc 2.28 or newer)"


def ros_wheels_cover(
    platform_name: str | None = None, machine: str | None = None, version: tuple[int, int] | None = None
) -> bool:
    """Whether :data:`ROS_WHEELS_MARKER` holds: for this interpreter, or the one described."""
    platform_name = sys.platform if platform_name is None else platform_name
    machine = platform.machine() if machine is None else machine
    version = tuple(sys.version_info[:2]) if version is None else tuple(version)
    return platform_name == "linux" and machine == "x86_64" and version < (3, 15)


def rclpy_failure_message(error: BaseException) -> str:
    """Why ``import rclpy`` failed here and what to do, in one line."""
    here = f"CPython {sys.version_info.major}.{sys.version_info.minor} on {sys.platform} {platform.machine()}"
    distro = os.environ.get("ROS_DISTRO")
    if distro:
        return (
            f"rclpy cannot be imported ({error}) although ROS 2 {distro} is sourced: its rclpy is built "
            f"for the Python of that installation, not this {here}; run m4depthu-ros with that Python "
            f"(e.g. a venv made with --system-site-packages from it)"
        )
    if not ros_wheels_cover():
        return (
            f"rclpy cannot be imported ({error}): the ROS 2 wheels of the ros extra (ros-rclpy) cover "
            f"{ROS_WHEELS_COVER}; this is {here}: source a ROS 2 installation (Jazzy or later, e.g. "
            f"source /opt/ros/jazzy/setup.bash) and start m4depthu-ros again"
        )
    return (
        f"rclpy cannot be imported ({error}): install the ROS 2 wheels with pip install \"m4depthu[ros]\" "
        f"(in a clone: pip install -e \".[ros]\"), or source a ROS 2 installation (Jazzy or later)"
    )


def require_rclpy() -> ModuleType:
    """``import rclpy``, or raise :class:`~m4depthu.optional_extras.MissingExtraError` with
    :func:`rclpy_failure_message` (a user error: the script prints it in one line, exit status 2)."""
    try:
        return importlib.import_module("rclpy")
    except ImportError as error:
        raise MissingExtraError(rclpy_failure_message(error)) from error
