"""What ``python predict.py`` does: depth and uncertainty of a user's image sequence with known poses.

    python predict.py input=frames/ poses=traj.txt pose_format=tum intrinsics=[fx,fy,cx,cy] \
        ckpt_path=m4depthu.ckpt [output_dir=out/] [video=true] [overwrite=true]

Images are sorted by file name (or a video's frames are read in order) and form one trajectory
(the first frame has no estimate). Poses are one per frame in order, or, when the frames and the
pose file both have stamps, associated with the frames by time
(:mod:`m4depthu.poses.association`; body poses and clocks: :mod:`m4depthu.poses.files`);
frames without a pose, and with ``min_baseline`` / ``frame_stride`` the frames between keyframes
(:mod:`m4depthu.poses.keyframes`), are skipped and listed in ``frames.csv``. Writes, per
estimated frame ``<stem>``: ``depth/<stem>.npy|.png``, ``uncertainty/<stem>.npy|.png``,
``rel_uncertainty/<stem>.npy|.png``, ``depth_lower/``, ``depth_upper/``, ``preview/<stem>.png``; plus
``frames.csv``, ``predict_info.json``, ``poses_estimated.*`` (the input's pose format),
``predict_manifest.json`` and optionally ``preview.mp4``.
Formats and scales: docs/predict.md.

Every input is checked before anything is written (every frame estimated is decoded once first,
every frame of a video: corrupt files, frame sizes, intrinsics); a problem raises ``PredictError``
(a ``UserError``: one line, exit status 2). The outputs are written into a staging folder and moved
into place once every frame is done (m4depthu.inference.output_folder), so a failure or Ctrl-C
leaves ``output_dir`` as it was.
"""

from __future__ import annotations

import csv
import io
import logging
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from m4depthu import result_files
from m4depthu.devices import DeviceError, resolve_device
from m4depthu.errors import hydra_run_dir
from m4depthu.inference import output_folder, writers
from m4depthu.inference.precision import int8_scheme_name
from m4depthu.inference.predict_inputs import PredictInputs, read_inputs
from m4depthu.inference.predict_options import (  # noqa: F401 - DEFAULT_MIN_BASELINE: part of this module's API
    DEFAULT_MIN_BASELINE,
    CheckedOptions,
    PredictError,
    check_options,
    check_precision,
    option,
    parse_input_size,
    plain,
)
from m4depthu.inference.predictor import Prediction, Predictor, default_min_translation
from m4depthu.model.checkpoint import CheckpointError, load_network, read_checkpoint
from m4depthu.poses import files as pose_files
from m4depthu.poses.rigid import RelativeMotions, relative_motions

log = logging.getLogger("predict")


#: What predict.py may write into its output folder; ``overwrite=true`` replaces only the files
#: its manifest (``predict_manifest.json``) lists.
MAP_FOLDERS: tuple[str, ...] = ("depth", "uncertainty", "rel_uncertainty")
INTERVAL_FOLDERS: tuple[str, ...] = ("depth_lower", "depth_upper")
OUTPUT_FOLDERS: tuple[str, ...] = (*MAP_FOLDERS, *INTERVAL_FOLDERS, "preview")
OUTPUT_FILES: tuple[str, ...] = (
    "frames.csv",
    "predict_info.json",
    "preview.mp4",
    output_folder.MANIFEST,
    "poses_estimated.txt",
    "poses_estimated.csv",
    "poses_estimated.npy",
)
#: frames.csv statuses of frames that are not estimated (no files are written for them).
SKIP_STATUSES: tuple[str, ...] = ("outside_span", "no_pose_near", "not_keyframe")


def run(cfg: DictConfig) -> Path:
    """Everything predict.py does; returns the output folder. Raises ``PredictError`` on bad inputs.

    Steps: check the options, read the frames and poses (associated, keyframes chosen), check the
    output folder, decode the estimated frames, load the network, then estimate every frame into a
    staging folder that replaces the output folder's previous results once all is written."""
    options = check_options(cfg)
    inputs = read_inputs(cfg, options)
    check_precision(cfg)
    out = output_dir(cfg)
    previous = prepare_output_dir(out, bool(option(cfg, "overwrite")), output_names(cfg))
    frame_intrinsics = inputs.source.frame_intrinsics(
        inputs.keep, options.intrinsics, bool(option(cfg, "intrinsics_scale_with_size"))
    )
    predictor = load_predictor(cfg)
    created = not out.exists()
    staging = output_folder.new_staging_folder(out)
    try:
        predict_into(cfg, staging, inputs, options, frame_intrinsics, predictor)
        output_folder.commit(staging, out, previous)
    except BaseException:
        output_folder.discard(staging, out, created)
        raise
    log.info("done: %s", out)
    return out


def output_dir(cfg: DictConfig) -> Path:
    """``output_dir``, or the Hydra run folder (outputs/predict/<date>/<time>) where it is null."""
    value = option(cfg, "output_dir")
    if value in (None, ""):
        value = hydra_run_dir()
    if value is None:
        raise PredictError("output_dir=...: required (outside predict.py there is no Hydra run folder to default to)")
    return Path(value)


def output_names(cfg: DictConfig) -> list[str]:
    """The top-level files and folders of ``output_dir`` that a run with ``cfg`` writes."""
    names = [
        "frames.csv",
        "predict_info.json",
        output_folder.MANIFEST,
        pose_files.estimated_poses_name(str(cfg.pose_format), str(cfg.poses)),
    ]
    if cfg.save_npy or cfg.save_png:
        names += list(MAP_FOLDERS) + (list(INTERVAL_FOLDERS) if option(cfg, "save_interval") else [])
    if cfg.save_preview:
        names.append("preview")
    if cfg.video:
        names.append("preview.mp4")
    return names


def prepare_output_dir(
    folder: Path, overwrite: bool, names: list[str] | tuple[str, ...] = OUTPUT_FOLDERS + OUTPUT_FILES
) -> frozenset[str]:
    """Refuse to mix two runs' results in one folder, and to write into a file or folder that
    predict.py did not write; returns the previous run's files (its manifest), which the new run
    replaces when it is done. Nothing is deleted here (m4depthu.inference.output_folder)."""
    try:
        return output_folder.check_output_dir(folder, overwrite, names)
    except output_folder.OutputFolderError as error:
        raise PredictError(str(error)) from error


def load_predictor(cfg: DictConfig) -> Predictor:
    """The Predictor of ``cfg``: checkpoint errors name ``ckpt_path``, option errors their key."""
    try:
        device = resolve_device(option(cfg, "device"))
    except DeviceError as error:
        raise PredictError(str(error)) from error
    try:
        checkpoint = read_checkpoint(cfg.ckpt_path)
        stored_size = checkpoint["m4depthu"].get("input_size")
        net = load_network(cfg.ckpt_path, map_location=device)
    except CheckpointError as error:
        raise PredictError(f"ckpt_path={cfg.ckpt_path}: {error}") from error
    size = parse_input_size(cfg.input_size) or stored_size
    try:
        return Predictor(
            net,
            size,
            device,
            cfg.output_interpolation,
            option(cfg, "precision"),
            min_translation_option(option(cfg, "min_translation"), checkpoint),
            float(option(cfg, "interval_coverage")),
            cpu_threads=option(cfg, "cpu_threads"),
        )
    except ValueError as error:  # the Predictor's messages start with the option at fault
        raise PredictError(str(error)) from error


def min_translation_option(value: Any, checkpoint: dict) -> float:
    """``min_translation``: metres, or ``auto`` (the checkpoint's training spacing, else the default)."""
    if value == "auto":
        return default_min_translation(checkpoint)
    try:
        return float(value)
    except (TypeError, ValueError):
        raise PredictError(f"min_translation={value!r}: expected auto or metres >= 0") from None


def png_scales(interval: bool = True) -> dict[str, float]:
    """Units per metre (depth, uncertainty, bounds) or per unit of relative uncertainty of each
    map folder's 16-bit PNGs (docs/predict.md); ``interval``: with depth_lower/ and depth_upper/."""
    scales = {
        "depth": writers.DEPTH_PNG_SCALE,
        "uncertainty": writers.UNCERTAINTY_PNG_SCALE,
        "rel_uncertainty": writers.REL_UNCERTAINTY_PNG_SCALE,
    }
    if interval:
        scales.update(depth_lower=writers.DEPTH_PNG_SCALE, depth_upper=writers.DEPTH_PNG_SCALE)
    return scales


def predict_into(
    cfg: DictConfig,
    out: Path,
    inputs: PredictInputs,
    options: CheckedOptions,
    frame_intrinsics: dict[int, list[float]],
    predictor: Predictor,
) -> None:
    """Every estimated frame's outputs, ``frames.csv``, ``predict_info.json`` and the estimated
    frames' poses, written into ``out`` (the staging folder)."""
    if option(cfg, "save_interval") and not predictor.calibrated:
        log.warning(
            "%s carries no uncertainty calibration: depth_lower/depth_upper are the raw model's %d %% intervals, "
            "which a loss with beta < 1 makes too wide by design; "
            "fit one with eval.py calibrate=true (docs/metrics.md)",
            cfg.ckpt_path,
            round(100 * predictor.interval_coverage),
        )
    result_files.write_json(
        out / "predict_info.json", predict_info(cfg, out, inputs, options, frame_intrinsics, predictor)
    )
    log.info(
        "%d frames (%d estimated), network %s at %dx%d, writing to %s",
        len(inputs.plan.names),
        int(inputs.keep.sum()),
        predictor.uncertainty_mode,
        *predictor.input_size,
        out.parent,
    )
    rows = estimate_frames(cfg, out, inputs, options, frame_intrinsics, predictor)
    write_frames_csv(out / "frames.csv", rows)
    write_estimated_poses(cfg, out, inputs)


def predict_info(
    cfg: DictConfig,
    out: Path,
    inputs: PredictInputs,
    options: CheckedOptions,
    frame_intrinsics: dict[int, list[float]],
    predictor: Predictor,
) -> dict:
    """``predict_info.json``: the network and options that ran, the PNG scales, the frames estimated and skipped."""
    plan, keep, intrinsics = inputs.plan, inputs.keep, options.intrinsics
    counts = {key: int((plan.status == key).sum()) for key in SKIP_STATUSES}
    return {
        "checkpoint": str(cfg.ckpt_path),
        "uncertainty_mode": predictor.uncertainty_mode,
        "network_input_size": list(predictor.input_size),
        "output_interpolation": predictor.output_interpolation,
        "precision": predictor.precision,
        "int8_scheme": int8_scheme_name(predictor.net),
        "device": str(predictor.device),
        "min_translation_m": predictor.min_translation,
        "interval_coverage": predictor.interval_coverage,
        "uncertainty_calibration": (
            predictor.net.uncertainty_calibration.to_dict()
            if predictor.net.uncertainty_calibration is not None
            else None
        ),
        "intrinsics": intrinsics,
        "intrinsics_scaled_with_size": any(k != intrinsics for k in frame_intrinsics.values()),
        "png_scales": png_scales(),
        "input": {"path": str(cfg.input), "kind": "images" if inputs.source.images is not None else "video"},
        "frames": {"total": len(plan.names), "estimated": int(keep.sum()), "skipped": counts},
        "association": plan.info,
        "keyframes": {"min_baseline_m": plan.min_baseline, "frame_stride": plan.frame_stride},
        "estimated_poses": pose_files.estimated_poses_name(str(cfg.pose_format), str(cfg.poses)),
        "output_dir": str(out.parent),  # out is the staging folder inside it
        "config": OmegaConf.to_container(cfg, resolve=True),
    }


def estimate_frames(
    cfg: DictConfig,
    out: Path,
    inputs: PredictInputs,
    options: CheckedOptions,
    frame_intrinsics: dict[int, list[float]],
    predictor: Predictor,
) -> list[dict]:
    """The frame loop: each estimated frame through the Predictor and its files written (and the
    preview video); returns the frames.csv row of every frame, estimated or not."""
    plan, keep = inputs.plan, inputs.keep
    motions: RelativeMotions = relative_motions(plan.poses[keep])
    rows = []
    fed = 0  # index into motions (the estimated frames)
    video = writers.PreviewVideo(out / "preview.mp4", cfg.video_fps) if cfg.video else None
    columns = (
        TextColumn("[bold]predict"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        TextColumn("{task.description}"),
    )
    try:
        with Progress(*columns, transient=False) as progress:
            task = progress.add_task("", total=len(plan.names))
            for index, name, label, image in inputs.source.frames(keep):
                row = {"index": index, "image": label, "valid": 0, "status": plan.status[index], "depth_median_m": ""}
                if keep[index]:
                    result = predictor.step(
                        image,
                        frame_intrinsics[index],
                        rotation=motions.rotation[fed],
                        translation=motions.translation[fed],
                        new_trajectory=bool(motions.new_traj[fed]),
                    )
                    fed += 1
                    panel = write_frame(cfg, out, name, image, result, options)
                    if video is not None:
                        video.write(panel)
                    valid = result.depth[result.depth > 0] if result.valid else np.zeros(0)
                    row.update(
                        valid=int(result.valid),
                        status=result.status,
                        depth_median_m=f"{np.median(valid):.4f}" if valid.size else "",
                    )
                if plan.stamps is not None:
                    row["stamp_s"] = pose_files.format_seconds(int(plan.stamps[index]))
                if plan.by_time:
                    row["pose"] = plan.pose_status[index]
                rows.append(row)
                progress.update(task, advance=1, description=name)
    except BaseException:
        if video is not None:
            video.close(keep=False)
        raise
    if video is not None:
        video.close(keep=True)
    return rows


def write_frame(
    cfg: DictConfig, out: Path, stem: str, image: np.ndarray, result: Prediction, options: CheckedOptions
) -> np.ndarray:
    """Write one frame's files; on a first frame (no estimate) the maps are written as 0 = invalid.
    Returns the preview panel (image | log depth | log relative uncertainty)."""
    maps = {"depth": result.depth, "uncertainty": result.uncertainty, "rel_uncertainty": result.rel_uncertainty}
    interval = bool(option(cfg, "save_interval"))
    if interval:
        maps.update(depth_lower=result.depth_lower, depth_upper=result.depth_upper)
    scales = png_scales(interval)
    for name, values in maps.items():
        values = values if result.valid else np.zeros_like(values)
        if cfg.save_npy:
            writers.write_npy(out / name / f"{stem}.npy", values)
        if cfg.save_png:
            if name == "depth_upper":  # unbounded (inf) saturates at 65535 instead of reading as invalid (0)
                values = np.where(np.isposinf(values), np.inf if not result.valid else 1e30, values)
            elif name == "depth_lower":  # a lower bound of 0 m is a bound, not a missing value
                values = np.maximum(values, 1.0 / scales[name])
            writers.write_image(out / name / f"{stem}.png", writers.encode_png16(values, scales[name], result.valid))
    rgb8 = image if image.dtype == np.uint8 else np.round(image.astype(np.float64) / 257.0).astype(np.uint8)
    panel = writers.preview_panel(
        rgb8,
        result.depth,
        result.rel_uncertainty,
        result.valid,
        options.depth_range,
        options.uncertainty_range,
        cfg.preview_height,
    )
    if cfg.save_preview:
        writers.write_image(out / "preview" / f"{stem}.png", panel)
    return panel


def write_frames_csv(path: Path, rows: list[dict]) -> None:
    """``frames.csv``: one row per input frame (the columns of the first row)."""
    buffer = io.StringIO()
    table = csv.DictWriter(buffer, fieldnames=list(rows[0]))
    table.writeheader()
    table.writerows(rows)
    result_files.write_text(path, buffer.getvalue())


def write_estimated_poses(cfg: DictConfig, out: Path, inputs: PredictInputs) -> None:
    """``poses_estimated.*``: world-from-camera (OpenCV axes) of the estimated frames, input's format."""
    plan, keep = inputs.plan, inputs.keep
    name = pose_files.estimated_poses_name(str(cfg.pose_format), str(cfg.poses))
    poses = plan.poses[keep]
    if name.endswith(".npy"):
        writers.write_npy(out / name, poses)
        return
    stamps = plan.pose_stamps[keep] if plan.pose_stamps is not None else None
    if cfg.pose_format in pose_files.TIMED_POSE_FORMATS and stamps is None:
        stamps = np.zeros(len(poses), dtype=np.int64)  # one pose per frame, no frame stamps: the file's order
    columns = None
    if cfg.pose_format == "csv":
        columns = pose_files.csv_columns(plain(option(cfg, "pose_columns")))
    text = pose_files.format_poses(str(cfg.pose_format), poses, stamps, columns, str(option(cfg, "pose_time_unit")))
    result_files.write_text(out / name, text)
