"""eval.py's results sent to the loggers of ``cfg.logger`` (``logger=wandb|tensorboard|csv``; none
by default): every metric of every method as ``eval/<method>/<metric>`` and, for loggers that take
images (wandb, TensorBoard), the plots and sample pictures eval.py wrote. The result files stay
the reference; this only mirrors them where the user looks at training runs."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
from omegaconf import DictConfig

from m4depthu.loggers import instantiate_list, log_pictures

_IMAGE_LOGGERS = ("WandbLogger", "TensorBoardLogger")


def metric_key(label: str, metric: str) -> str:
    """``eval/<method>/<metric>`` with the method label's spaces as underscores."""
    return f"eval/{label.replace(' ', '_')}/{metric}"


def log_evaluation(cfg: DictConfig, results: Mapping[str, Mapping[str, float]], written: list[Path]) -> list[Any]:
    """Send ``results`` and the PNGs among ``written`` to each configured logger; returns the loggers."""
    loggers = instantiate_list(cfg.get("logger"))
    metrics = {
        metric_key(label, name): value
        for label, values in results.items()
        for name, value in values.items()
        if isinstance(value, (int, float)) and math.isfinite(value)
    }
    pictures = {}
    for path in written:
        if path.suffix == ".png":
            bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if bgr is not None:
                pictures[path.stem] = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    for logger in loggers:
        logger.log_metrics(metrics, step=0)
        if type(logger).__name__ in _IMAGE_LOGGERS:
            log_pictures(logger, "eval", pictures, step=0)
        logger.save()
        logger.finalize("success")
    return loggers
