"""What ``python predict.py`` does: depth and uncertainty of a user's image sequence with known poses.

    python predict.py input=frames/ poses=traj.txt pose_format=tum intrinsics=[fx,fy,cx,cy] \
        ckpt_path=m4depthu.ckpt [output_dir=out/] [video=true] [overwrite=true]

Images are sorted by file name and form one trajectory (the first frame has no estimate). Writes,
per image ``<stem>``: ``depth/<stem>.npy|.png``, ``uncertainty/<stem>.npy|.png``,
``rel_uncertainty/<stem>.npy|.png``, ``preview/<stem>.png``; plus ``frames.csv``,
``predict_info.json`` and optionally ``preview.mp4``. Formats and scales: docs/predict.md.

Every input is checked before anything is written; a problem raises ``PredictError`` (a
``UserError``: one line, exit status 2).
"""

from __future__ import annotations

import csv
import io
import logging
import math
import shutil
from pathlib import Path

import cv2
import numpy as np
from omegaconf import DictConfig, OmegaConf
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from m4depthu import result_files
from m4depthu.data.decode import DecodeError, check_complete_file, decode_image_file
from m4depthu.devices import DeviceError, resolve_device
from m4depthu.errors import UserError, is_hydra_bookkeeping
from m4depthu.inference import writers
from m4depthu.inference.poses import POSE_FORMATS, PoseFileError, load_poses, relative_motions
from m4depthu.inference.precision import int8_scheme_name, resolve_precision
from m4depthu.inference.predictor import DEFAULT_INTERVAL_COVERAGE, DEFAULT_MIN_TRANSLATION, Predictor
from m4depthu.model.checkpoint import CheckpointError, load_network, read_checkpoint

log = logging.getLogger("predict")


#: What predict.py writes into its output folder (``overwrite=true`` deletes these, nothing else).
OUTPUT_FOLDERS: tuple[str, ...] = ("depth", "uncertainty", "rel_uncertainty", "preview")
OUTPUT_FILES: tuple[str, ...] = ("frames.csv", "predict_info.json", "preview.mp4")


class PredictError(UserError, ValueError):
    """A problem with predict.py's inputs, reported without a traceback."""


def list_images(folder: str | Path, extensions: list[str]) -> list[Path]:
    """Image files directly in ``folder`` with one of ``extensions`` (case-insensitive), sorted by name."""
    folder = Path(folder)
    if not folder.is_dir():
        raise PredictError(f"input={folder}: not a folder (give the folder holding the images)")
    allowed = {e.lower() if e.startswith(".") else "." + e.lower() for e in extensions}
    images = sorted((p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in allowed), key=lambda p: p.name)
    if not images:
        raise PredictError(f"input={folder}: no image with extension {sorted(allowed)} found")
    stems = [p.stem for p in images]
    duplicates = sorted({s for s in stems if stems.count(s) > 1})
    if duplicates:
        raise PredictError(f"input={folder}: several images share the name stem {duplicates[:3]} (outputs would collide)")
    for image in images:  # a truncated file is found before any output is written
        try:
            check_complete_file(image)
        except DecodeError as error:
            raise PredictError(str(error)) from error
    return images


def read_rgb(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB (8-bit) or uint16 RGB (16-bit files) of an image file."""
    try:
        image = decode_image_file(path, cv2.IMREAD_ANYDEPTH | cv2.IMREAD_COLOR)
    except (DecodeError, FileNotFoundError) as error:
        raise PredictError(str(error)) from error
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def _intrinsics(value) -> list[float]:
    try:
        k = [float(v) for v in value]
    except (TypeError, ValueError) as error:
        raise PredictError(f"intrinsics={value}: expected [fx, fy, cx, cy] in pixels of the input images") from error
    if len(k) != 4 or not all(math.isfinite(v) for v in k) or k[0] <= 0 or k[1] <= 0:
        raise PredictError(f"intrinsics={value}: expected 4 finite numbers [fx, fy, cx, cy] with fx, fy > 0")
    return k


def _range(value, key: str) -> tuple[float, float] | None:
    if value is None:
        return None
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError) as error:
        raise PredictError(f"{key}={value}: expected [low, high] with 0 < low < high") from error
    if not (math.isfinite(high) and 0 < low < high):
        raise PredictError(f"{key}={list(value)}: expected [low, high] with 0 < low < high")
    return low, high


def prepare_output_dir(folder: Path, overwrite: bool) -> None:
    """Refuse to mix two runs' results in one folder; with ``overwrite`` delete the old results first.

    Only predict.py's own outputs (``OUTPUT_FOLDERS``, ``OUTPUT_FILES``) are deleted; anything else
    in the folder is left alone. Hydra's bookkeeping (``.hydra/``, the job log) does not count.
    """
    if not folder.exists():
        return
    if not folder.is_dir():
        raise PredictError(f"output_dir={folder} is a file, not a folder")
    entries = sorted(p.name for p in folder.iterdir() if not is_hydra_bookkeeping(p))
    if not entries:
        return
    ours = [name for name in entries if name in OUTPUT_FOLDERS or name in OUTPUT_FILES]
    if not overwrite:
        raise PredictError(
            f"output_dir={folder} is not empty (holds {entries[:5]}{' ...' if len(entries) > 5 else ''}): results of two "
            "runs would mix; choose a new output_dir, or overwrite=true to delete predict.py's previous outputs there first"
        )
    for name in ours:
        path = folder / name
        shutil.rmtree(path) if path.is_dir() else path.unlink()


def _input_size(value) -> list[int] | None:
    if value is None:
        return None
    try:
        size = [int(v) for v in value]
    except (TypeError, ValueError) as error:
        raise PredictError(f"input_size={value}: expected [H, W] in pixels") from error
    if len(size) != 2 or min(size) <= 0:
        raise PredictError(f"input_size={value}: expected [H, W], two positive integers")
    return size


def _load_predictor(cfg: DictConfig) -> Predictor:
    """The Predictor of ``cfg``: checkpoint errors name ``ckpt_path``, option errors their key."""
    try:
        device = resolve_device(cfg.get("device", "auto"))
    except DeviceError as error:
        raise PredictError(str(error)) from error
    try:
        stored_size = read_checkpoint(cfg.ckpt_path)["m4depthu"].get("input_size")
        net = load_network(cfg.ckpt_path, map_location=device)
    except CheckpointError as error:
        raise PredictError(f"ckpt_path={cfg.ckpt_path}: {error}") from error
    size = _input_size(cfg.input_size) or stored_size
    try:
        return Predictor(net, size, device, cfg.output_interpolation, cfg.get("precision", "float32"),
                         float(cfg.get("min_translation", DEFAULT_MIN_TRANSLATION)),
                         float(cfg.get("interval_coverage", DEFAULT_INTERVAL_COVERAGE)),
                         cpu_threads=cfg.get("cpu_threads", "auto"))
    except ValueError as error:  # the Predictor's messages start with the option at fault
        raise PredictError(str(error)) from error


def run(cfg: DictConfig) -> Path:
    """Everything predict.py does; returns the output folder. Raises ``PredictError`` on bad inputs."""
    if cfg.pose_format not in POSE_FORMATS:
        raise PredictError(f"pose_format={cfg.pose_format!r} is unknown; expected one of {list(POSE_FORMATS)}")
    intrinsics = _intrinsics(cfg.intrinsics)
    depth_range = _range(cfg.depth_range, "depth_range")
    uncertainty_range = _range(cfg.uncertainty_range, "uncertainty_range")
    images = list_images(cfg.input, list(cfg.image_extensions))
    try:
        poses = load_poses(cfg.poses, cfg.pose_format, cfg.camera_axes)
    except (OSError, PoseFileError, ValueError) as error:
        raise PredictError(f"poses={cfg.poses}: {error}") from error
    if len(poses) != len(images):
        raise PredictError(
            f"poses={cfg.poses} holds {len(poses)} poses but input={cfg.input} holds {len(images)} images; "
            "one pose per image is needed, in the images' name order (associate by timestamp first)"
        )
    try:
        resolve_precision(str(cfg.get("precision", "float32")))
    except ValueError as error:
        raise PredictError(str(error)) from error
    predictor = _load_predictor(cfg)
    motions = relative_motions(poses)
    out = Path(cfg.output_dir)
    prepare_output_dir(out, bool(cfg.get("overwrite", False)))
    info = {
        "checkpoint": str(cfg.ckpt_path),
        "uncertainty_mode": predictor.uncertainty_mode,
        "network_input_size": list(predictor.input_size),
        "output_interpolation": predictor.output_interpolation,
        "precision": predictor.precision,
        "int8_scheme": int8_scheme_name(predictor.net),
        "device": str(predictor.device),
        "min_translation_m": predictor.min_translation,
        "interval_coverage": predictor.interval_coverage,
        "uncertainty_calibration": (predictor.net.uncertainty_calibration.to_dict()
                                    if predictor.net.uncertainty_calibration is not None else None),
        "intrinsics": intrinsics,
        "png_scales": {
            "depth": writers.DEPTH_PNG_SCALE,
            "uncertainty": writers.UNCERTAINTY_PNG_SCALE,
            "rel_uncertainty": writers.REL_UNCERTAINTY_PNG_SCALE,
            "depth_lower": writers.DEPTH_PNG_SCALE,
            "depth_upper": writers.DEPTH_PNG_SCALE,
        },
        "config": OmegaConf.to_container(cfg, resolve=True),
    }
    if cfg.get("save_interval", True) and not predictor.calibrated:
        log.warning("%s carries no uncertainty calibration: depth_lower/depth_upper are the raw model's %d %% intervals, "
                    "which a loss with beta < 1 makes too wide by design; fit one with eval.py calibrate=true (docs/metrics.md)",
                    cfg.ckpt_path, round(100 * predictor.interval_coverage))
    result_files.write_json(out / "predict_info.json", info)
    log.info("%d images, network %s at %dx%d, writing to %s", len(images), predictor.uncertainty_mode, *predictor.input_size, out)

    rows = []
    video = writers.PreviewVideo(out / "preview.mp4", cfg.video_fps) if cfg.video else None
    columns = (TextColumn("[bold]predict"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(), TextColumn("{task.description}"))
    try:
        with Progress(*columns, transient=False) as progress:
            task = progress.add_task("", total=len(images))
            for index, path in enumerate(images):
                image = read_rgb(path)
                result = predictor.step(
                    image,
                    intrinsics,
                    rotation=motions.rotation[index],
                    translation=motions.translation[index],
                    new_trajectory=bool(motions.new_traj[index]),
                )
                panel = _write_frame(cfg, out, path.stem, image, result, depth_range, uncertainty_range)
                if video is not None:
                    video.write(panel)
                valid = result.depth[result.depth > 0] if result.valid else np.zeros(0)
                rows.append(
                    {
                        "index": index,
                        "image": path.name,
                        "valid": int(result.valid),
                        "status": result.status,
                        "depth_median_m": f"{np.median(valid):.4f}" if valid.size else "",
                    }
                )
                progress.update(task, advance=1, description=path.name)
    except BaseException:
        if video is not None:
            video.close(keep=False)
        raise
    if video is not None:
        video.close(keep=True)
    buffer = io.StringIO()
    table = csv.DictWriter(buffer, fieldnames=list(rows[0]))
    table.writeheader()
    table.writerows(rows)
    result_files.write_text(out / "frames.csv", buffer.getvalue())
    log.info("done: %s", out)
    return out


def _write_frame(cfg, out: Path, stem: str, image: np.ndarray, result, depth_range, uncertainty_range) -> np.ndarray:
    """Write one frame's files; on a first frame (no estimate) the maps are written as 0 = invalid."""
    maps = {"depth": result.depth, "uncertainty": result.uncertainty, "rel_uncertainty": result.rel_uncertainty}
    scales = {
        "depth": writers.DEPTH_PNG_SCALE,
        "uncertainty": writers.UNCERTAINTY_PNG_SCALE,
        "rel_uncertainty": writers.REL_UNCERTAINTY_PNG_SCALE,
    }
    if cfg.get("save_interval", True):
        maps.update(depth_lower=result.depth_lower, depth_upper=result.depth_upper)
        scales.update(depth_lower=writers.DEPTH_PNG_SCALE, depth_upper=writers.DEPTH_PNG_SCALE)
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
        rgb8, result.depth, result.rel_uncertainty, result.valid, depth_range, uncertainty_range, cfg.preview_height
    )
    if cfg.save_preview:
        writers.write_image(out / "preview" / f"{stem}.png", panel)
    return panel
