"""The run's loggers, built and fed the same way by train.py and eval.py (``cfg.logger``)."""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import cv2
import hydra
import numpy as np
from omegaconf import DictConfig

from m4depthu.config_resolvers import WANDB_OFFLINE_MODES
from m4depthu.metrics import names

#: The hparam metrics (TensorBoard's HPARAMS tab): copies of a run's final numbers under their own
#: names, apart from the curves (``test/AbsRel`` also holds the untrained baseline's test).
HPARAM_METRIC_PREFIX = "hp/"
#: The test metrics a run reports as hparam metrics: ``hp/test/<name>``.
HPARAM_TEST_METRICS: tuple[str, ...] = (*names.TABLE_I, *names.OTHER_DEPTH, *names.CALIBRATION)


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


def hparam_metric_names(test: bool, monitor: str | None) -> list[str]:
    """The hparam metrics of a run: ``hp/best_<monitor>`` (the best monitored validation value,
    what train.py returns to a sweeper) and, with ``test``, ``hp/test/<metric>``."""
    found = [f"{HPARAM_METRIC_PREFIX}best_{monitor}"] if monitor else []
    return found + ([f"{HPARAM_METRIC_PREFIX}test/{name}" for name in HPARAM_TEST_METRICS] if test else [])


def hparam_metrics(
    test_metrics: Mapping[str, float], best_score: float | None, monitor: str | None
) -> dict[str, float]:
    """The values of :func:`hparam_metric_names` at the end of a run (those it measured)."""
    values = {f"{HPARAM_METRIC_PREFIX}test/{k}": float(v) for k, v in test_metrics.items() if k in HPARAM_TEST_METRICS}
    if monitor and best_score is not None:
        values[f"{HPARAM_METRIC_PREFIX}best_{monitor}"] = float(best_score)
    return values


def log_hyperparams(loggers: Iterable[Any], record: Mapping[str, Any], metric_names: Iterable[str] = ()) -> None:
    """Give ``record`` (flat plain values) to every logger: wandb's run config, the CSV logger's
    hparams.yaml, TensorBoard's hparams. TensorBoard's HPARAMS tab lists a run only with its
    metrics: they are declared here (placeholder NaN at step 0) and get their values from
    :func:`finish_loggers`, the documented pattern of Lightning's TensorBoardLogger."""
    from lightning.pytorch.loggers import TensorBoardLogger

    metric_names = list(metric_names)
    for logger in loggers:
        if isinstance(logger, TensorBoardLogger) and metric_names:
            logger.log_hyperparams(dict(record), metrics={name: math.nan for name in metric_names}, step=0)
        else:
            logger.log_hyperparams(dict(record))


def finish_loggers(loggers: Iterable[Any], final_metrics: Mapping[str, float], step: int) -> None:
    """End a run's loggers: log the hparam metrics' values (:func:`hparam_metrics`) at ``step``,
    write the loggers' files (``finalize``) and finish the wandb run, so that the next job of a
    multirun in the same process (Hydra's basic launcher) gets a wandb run of its own."""
    from lightning.pytorch.loggers import WandbLogger

    for logger in loggers:
        if final_metrics:
            logger.log_metrics(dict(final_metrics), step=step)
        logger.finalize("success")
        if isinstance(logger, WandbLogger):
            logger.experiment.finish()


def wandb_online_requested(section: DictConfig | Mapping[str, Any] | None) -> bool:
    """Whether a wandb logger of ``cfg.logger`` is configured online (``offline: false``)."""
    for entry in (section or {}).values():
        if (
            entry is not None
            and str(entry.get("_target_", "")).endswith("WandbLogger")
            and not entry.get("offline", False)
        ):
            return True
    return False


def configure_wandb_mode(section: DictConfig | Mapping[str, Any] | None) -> None:
    """Set ``WANDB_MODE`` before any logger exists. A wandb logger with ``offline: false`` runs
    online even where the environment says ``WANDB_MODE=offline`` (the command line wins); a
    ``WANDB_MODE`` of the user's other than offline is left as it is (``disabled`` stays off).
    Otherwise wandb stays offline: nothing leaves the machine unless asked."""
    if wandb_online_requested(section):
        if os.environ.get("WANDB_MODE", "").strip().lower() in WANDB_OFFLINE_MODES:
            os.environ["WANDB_MODE"] = "online"
    else:
        os.environ.setdefault("WANDB_MODE", "offline")
    os.environ.setdefault("WANDB_SILENT", "true")
