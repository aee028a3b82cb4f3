"""The ROS 2 node (``m4depthu-ros``, ``python -m m4depthu.ros``): depth, its uncertainty and a depth
interval from a camera stream with known poses. docs/ros.md describes its topics and parameters.

Only :mod:`m4depthu.ros.node` imports rclpy (the ``ros`` extra); parameter parsing
(:mod:`m4depthu.ros.parameters`) and the message conversions do not need a ROS graph.
"""
