"""Which frames predict.py estimates: keyframes by camera baseline, or every N-th frame.

Depth comes from parallax; a 30 fps camera moves a few centimetres between frames, far less than
between the frames the network was trained on (Mid-Air at 25 Hz subsampled 4x: about a metre).
``min_baseline`` (metres) keeps a frame when its camera centre is at least that far from the last
kept frame's; ``frame_stride`` keeps every N-th frame with a pose instead. The first frame with a
pose is always kept (it starts the trajectory).
"""

from __future__ import annotations

import numpy as np


def select_keyframes(
    camera_centres: np.ndarray, has_pose: np.ndarray, min_baseline: float = 0.0, frame_stride: int | None = None
) -> np.ndarray:
    """Keyframe mask (N,) over frames with camera centres (N, 3) (world, metres).

    Args:
        camera_centres: (N, 3); rows where ``has_pose`` is False are ignored (may be NaN).
        has_pose: (N,) bool: frames that have a pose (only they can be kept).
        min_baseline: keep a frame whose centre is >= this far from the last kept frame's centre
            (0 keeps every frame with a pose).
        frame_stride: if set, keep every ``frame_stride``-th frame with a pose (0, N, 2N, ... among
            them) and ignore ``min_baseline``.
    """
    has_pose = np.asarray(has_pose, dtype=bool)
    keep = np.zeros(len(has_pose), dtype=bool)
    candidates = np.flatnonzero(has_pose)
    if frame_stride is not None:
        keep[candidates[:: int(frame_stride)]] = True
        return keep
    centres = np.asarray(camera_centres, dtype=np.float64)
    last = None
    for i in candidates:
        if last is None or np.linalg.norm(centres[i] - centres[last]) >= min_baseline:
            keep[i] = True
            last = i
    return keep
