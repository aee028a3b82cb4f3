"""``python -m m4depthu.ros --ros-args -p checkpoint:=best.ckpt``: the ROS 2 node (as ``m4depthu-ros``)."""

import sys

from m4depthu.ros.node import main

sys.exit(main())
