"""Pictures logged during training, for any Lightning logger (wandb, TensorBoard, CSV)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch

from m4depthu.geometry.resize import resize_nearest
from m4depthu.visualization import colorize_depth, colorize_uncertainty, side_by_side, to_rgb8


def training_pictures(batch: dict[str, torch.Tensor], outputs: list[list[dict[str, torch.Tensor]]]) -> dict[str, np.ndarray]:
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


def log_pictures(logger, key: str, pictures: dict[str, np.ndarray], step: int) -> None:
    """Send pictures to the run's logger; loggers without image support get PNG files."""
    if logger is None:
        return
    name = type(logger).__name__
    if name == "WandbLogger":
        # One key per picture, as TensorBoard below: wandb shows a list of images as one gallery
        # of a single size ("Images sizes do not match"), and these differ (4 panels, one per level).
        for caption, picture in pictures.items():
            logger.log_image(key=f"{key}/{caption}", images=[picture], caption=[caption], step=step)
        return
    if name == "TensorBoardLogger":
        for caption, picture in pictures.items():
            logger.experiment.add_image(f"{key}/{caption}", picture, step, dataformats="HWC")
        return
    folder = Path(logger.log_dir or ".") / "pictures"
    folder.mkdir(parents=True, exist_ok=True)
    for caption, picture in pictures.items():
        cv2.imwrite(str(folder / f"step{step:07d}_{caption}.png"), cv2.cvtColor(picture, cv2.COLOR_RGB2BGR))
