"""Camera poses: rigid transforms and relative motions (:mod:`~m4depthu.poses.rigid`), the pose-file
formats (:mod:`~m4depthu.poses.files`) and the association of frames with poses by time
(:mod:`~m4depthu.poses.association`).

numpy only, below ``data/`` (a recording's ground-truth trajectory), ``inference/`` (predict.py) and
``ros/`` (the node): every reader of a pose uses these, so a format or a tolerance lives in one place.
"""
