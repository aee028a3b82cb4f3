"""``train.py calibrate=true``: after the test, fit a post-hoc calibration of the best checkpoint's
uncertainty on the validation split and write ``<best>.calibrated.ckpt`` beside it (eval.py,
predict.py, the Predictor and the ROS node apply it), then test that copy too.

The same fit as ``eval.py calibrate=true`` (m4depthu.evaluation.calibrate): the validation split
streamed frame by frame with the protocol's pixel selection, the map fitted on its pooled pixels.
The test split is never used for fitting.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from m4depthu.calibration.fit import fit_calibration
from m4depthu.calibration.uncertainty_map import UncertaintyCalibration
from m4depthu.evaluation.calibrate import validation_pixels
from m4depthu.model.checkpoint import load_network, write_calibrated_checkpoint


def calibrated_path(best: str | Path) -> Path:
    """``<dir>/<stem>.calibrated.ckpt`` of a checkpoint."""
    best = Path(best)
    return best.with_name(f"{best.stem}.calibrated.ckpt")


def calibrate_best_checkpoint(
    best: str | Path, datamodule: Any, method: str = "monotone", bins: int = 10, ause_stride: int | None = None
) -> tuple[Path, UncertaintyCalibration]:
    """Fit on ``datamodule``'s validation stream and write the calibrated copy of ``best``
    (``ause_stride``: every N-th validation frame gives pixels, as validation's ``model.val_ause_stride``).

    Returns:
        (the calibrated checkpoint's path, the calibration).

    Raises:
        ValueError: no validation split, or too few validation pixels to fit.
    """
    if datamodule.val_split is None:
        raise ValueError("calibrate=true needs a validation split (data.val_split) to fit on")
    net = load_network(best)
    net.set_uncertainty_calibration(None)
    loader = datamodule.val_dataloader()
    uncertainty, abs_error, before = validation_pixels(
        net, loader, datamodule.val_kind, torch.device("cpu"), ause_stride=ause_stride
    )
    info = {
        "fitted_on": str(datamodule.val_split),
        "source_checkpoint": str(best),
        "bins": int(bins),
        "validation_before": {
            k: before[k] for k in ("Coverage50", "Coverage90", "MiscalibrationArea", "NLL") if k in before
        },
    }
    calibration = fit_calibration(uncertainty, abs_error, net.uncertainty_mode, method, int(bins), info)
    target = write_calibrated_checkpoint(best, calibrated_path(best), calibration)
    return target, calibration
