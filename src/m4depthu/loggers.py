"""The run's loggers, built and fed the same way by train.py and eval.py (``cfg.logger``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import hydra
import numpy as np
from omegaconf import DictConfig


def instantiate_list(section: DictConfig | None) -> list[Any]:
    """Every ``_target_`` entry of a config section (``cfg.logger``, ``cfg.callbacks``), instantiated."""
    if not section:
        return []
    return [hydra.utils.instantiate(entry) for entry in section.values() if entry is not None and "_target_" in entry]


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
