"""``eval.py calibrate=true``: fit a post-hoc calibration of each checkpoint's uncertainty on the
data set's **validation** split, store it in a copy of the checkpoint, and evaluate the test
split before and after (docs/metrics.md, "Post-hoc calibration").

The validation split is streamed like the test (frame by frame, the protocol's pixel selection:
80 m cut-off, every 4th frame at half resolution on dense sets); the map is fitted on the pooled
pixels' evaluated uncertainty and standardised error (m4depthu.calibration.fit). The test split
is never used for fitting.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig

from m4depthu.calibration.fit import fit_calibration
from m4depthu.evaluation.models import EvaluatedModel, EvaluationError, build_datamodule, protocol_options
from m4depthu.evaluation.protocol import EvaluationProtocol, EvaluationRules
from m4depthu.metrics.tables import plain_metrics
from m4depthu.model.checkpoint import CheckpointError, write_calibrated_checkpoint
from m4depthu.model.stream import DepthStream


def validation_loader(data_cfg: DictConfig) -> tuple[Any, str]:
    """The data module's validation stream and its dataset kind, whose frame source gives its protocol rules."""
    if data_cfg.get("val_split") in (None, ""):
        raise EvaluationError(
            f"calibrate=true needs a validation split: data.val_split is not set for {data_cfg.get('kind')}"
        )
    datamodule = build_datamodule(data_cfg, "validate")
    return datamodule.val_dataloader(), datamodule.val_kind


@torch.inference_mode()
def validation_pixels(
    net: torch.nn.Module,
    loader: Any,
    rules: EvaluationRules | str,
    device: torch.device,
    max_frames: int | None = None,
    ause_stride: int | None = None,
) -> tuple[torch.Tensor, torch.Tensor, dict[str, float]]:
    """Stream the validation split through ``net`` (raw, uncalibrated): the pooled pixels'
    evaluated uncertainty and |L|, plus the split's uncalibrated metrics. ``rules``: the
    validation set's dataset kind (:func:`validation_loader`) or its evaluation rules;
    ``ause_stride``: every N-th frame feeds the pixels (None: the protocol's, 4 on dense sets)."""
    options = {} if ause_stride is None else {"ause_stride": int(ause_stride)}
    protocol = EvaluationProtocol.for_source(
        rules, uncertainty_mode=net.uncertainty_mode, keep_calibration_pixels=True, **options
    ).to(device)
    stream = DepthStream(net)
    frames = 0
    for batch in loader:
        for t, outputs, new_traj in stream.frames(batch, device):
            protocol.update(
                outputs["depth"],
                stream.evaluated_uncertainty(outputs),
                batch["depth"][:, t].to(device),
                new_traj,
                outputs=outputs,
            )
            frames += 1
        if max_frames is not None and frames >= max_frames:
            break
    uncertainty, abs_error = protocol.calibration.pixels()
    return uncertainty.cpu(), abs_error.cpu(), plain_metrics(protocol.compute())


def calibrated_names(sources: list[Path]) -> list[str]:
    """File names of the calibrated copies of ``sources``, distinct from each other:
    ``<stem>.calibrated.ckpt``; sources of the same stem are told apart by the shortest run of
    parent folders that differs (``runA_checkpoints_last.calibrated.ckpt``), or else numbered."""
    sources = [Path(source).absolute() for source in sources]
    for depth in range(max(len(source.parts) for source in sources)):
        names = []
        for source in sources:
            parents = (
                [part for part in source.parent.parts[len(source.parent.parts) - depth :] if part != source.anchor]
                if depth
                else []
            )
            names.append("_".join([*parents, source.stem]) + ".calibrated.ckpt")
        if len(set(names)) == len(names):
            return names
    return [f"{source.stem}.{k + 1}.calibrated.ckpt" for k, source in enumerate(sources)]


def check_validation_size(models: list[EvaluatedModel], loader: Any) -> None:
    """The validation frames fit every network (a multiple of 2^levels), checked before streaming."""
    source = getattr(getattr(loader, "dataset", None), "source", None)
    size = getattr(source, "size", None)
    if size is None:
        return
    height, width = size
    for model in models:
        multiple = 2**model.net.config.levels
        if height % multiple or width % multiple:
            raise EvaluationError(
                f"the validation frames are {height}x{width} (data.val_image_size / data.image_size), "
                f"not a multiple of 2^levels = {multiple} required by the network of {model.ckpt_path}"
            )


def calibrate_models(
    models: list[EvaluatedModel],
    cfg: DictConfig,
    device: torch.device,
    test_rules: EvaluationRules | str,
    output_dir: Path,
    metrics_device: torch.device | None = None,
) -> list[EvaluatedModel]:
    """For every model: fit on validation, write ``<output_dir>/<ckpt stem>.calibrated.ckpt`` (two
    models of one stem: :func:`calibrated_names`); returns the models without calibration (before)
    followed by the calibrated ones (after), whose test protocols follow ``test_rules`` (the test
    set's evaluation rules or dataset kind)."""
    options = cfg.get("calibration") or {}
    method, bins = str(options.get("method", "monotone")), int(options.get("bins", 10))
    loader, val_name = validation_loader(cfg.data)
    check_validation_size(models, loader)
    names = calibrated_names([model.ckpt_path for model in models])
    before, after = [], []
    for model, name in zip(models, names):
        raw = copy.deepcopy(model.net)
        raw.set_uncertainty_calibration(None)
        print(f"calibrating {model.label} ({method}) on the validation split {cfg.data.get('val_split')} ...")
        uncertainty, abs_error, val_metrics = validation_pixels(raw, loader, val_name, device, cfg.get("max_frames"))
        info = {
            "fitted_on": str(cfg.data.get("val_split")),
            "val_trajectories": list(cfg.data.get("val_trajectories") or []),
            "source_checkpoint": str(model.ckpt_path),
            "bins": bins,
            "validation_before": {
                k: val_metrics[k] for k in ("Coverage50", "Coverage90", "MiscalibrationArea", "NLL") if k in val_metrics
            },
        }
        try:
            calibration = fit_calibration(uncertainty, abs_error, raw.uncertainty_mode, method, bins, info)
        except ValueError as error:
            raise EvaluationError(f"calibration of {model.ckpt_path}: {error}") from error
        target = output_dir / name
        try:
            write_calibrated_checkpoint(model.ckpt_path, target, calibration)
        except CheckpointError as error:
            raise EvaluationError(str(error)) from error
        print(
            f"  {calibration.info['num_pixels']} validation pixels; "
            f"factor {float(calibration.factor(uncertainty).median()):.4g} "
            f"(median) -> {target}"
        )
        calibrated = copy.deepcopy(raw)
        calibrated.set_uncertainty_calibration(calibration)
        for net, label, path, into in (
            (raw, model.label, model.ckpt_path, before),
            (calibrated, f"{model.label} calibrated", target, after),
        ):
            protocol = EvaluationProtocol.for_source(
                test_rules, uncertainty_mode=net.uncertainty_mode, **protocol_options(cfg)
            ).to(metrics_device or device)
            into.append(
                EvaluatedModel(label, path, net, protocol, model.run_config, model.precision, model.trained_size)
            )
    return before + after
