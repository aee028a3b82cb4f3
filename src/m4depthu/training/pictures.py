"""Pictures made during training (sent to the loggers by :func:`m4depthu.loggers.log_pictures`)."""

from __future__ import annotations

import numpy as np
import torch

from m4depthu.geometry.resize import resize_nearest
from m4depthu.visualization import colorize_depth, colorize_uncertainty, side_by_side, to_rgb8


def training_pictures(
    batch: dict[str, torch.Tensor], outputs: list[list[dict[str, torch.Tensor]]]
) -> dict[str, np.ndarray]:
    """RGB | gt depth | estimated depth | estimated uncertainty of the last frame of sample 0,
    and the estimated depth of every level (finest-level maps nearest-upsampled to full size)."""
    size = tuple(batch["image"].shape[-2:])
    last = outputs[-1]
    finest = last[0]
    up = lambda x: resize_nearest(x[:1].detach().float(), size)[0, 0]  # noqa: E731
    overview = side_by_side(
        [
            to_rgb8(batch["image"][0, -1]),
            colorize_depth(batch["depth"][0, -1, 0]),
            colorize_depth(up(finest["depth"])),
            colorize_uncertainty(up(finest["rel_uncertainty_para"])),
        ]
    )
    levels = side_by_side([colorize_depth(up(level["depth"])) for level in last])
    return {"rgb_gt_estimate_uncertainty": overview, "depth_per_level": levels}
