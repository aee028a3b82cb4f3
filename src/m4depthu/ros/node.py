"""``m4depthu-ros`` / ``python -m m4depthu.ros``: start the ROS 2 node (docs/ros.md).

    m4depthu-ros --ros-args -p checkpoint:=best.ckpt -r image:=/cam/image_raw

A bad parameter is one log line naming it and exit status 2, before anything is subscribed;
without rclpy (the ``ros`` extra or a sourced ROS 2) one line says why and what to do
(``m4depthu.ros_wheels``).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from m4depthu.errors import USER_ERROR_STATUS
from m4depthu.optional_extras import MissingExtraError
from m4depthu.ros_wheels import require_rclpy


def main(argv: Sequence[str] | None = None) -> int:
    """Run the node until shutdown (Ctrl-C, SIGTERM); returns the exit status."""
    argv = list(sys.argv if argv is None else argv)
    try:
        require_rclpy()
    except MissingExtraError as error:
        print(f"m4depthu-ros: error: {' '.join(str(error).split())}", file=sys.stderr)
        return USER_ERROR_STATUS
    import rclpy
    from rclpy.executors import ExternalShutdownException

    from m4depthu.ros.depth_node import DepthNode
    from m4depthu.ros.parameters import ParameterError

    rclpy.init(args=argv)
    try:
        node = DepthNode()
    except ParameterError:  # DepthNode logged it
        rclpy.try_shutdown()
        return USER_ERROR_STATUS
    except KeyboardInterrupt:  # stopped while the network loads
        rclpy.try_shutdown()
        return 130
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.stop()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
