"""What ``python predict.py`` does: depth and uncertainty of a user's image sequence with known poses.

    python predict.py input=frames/ poses=traj.txt pose_format=tum intrinsics=[fx,fy,cx,cy] \
        ckpt_path=m4depthu.ckpt [output_dir=out/] [video=true] [overwrite=true]

Images are sorted by file name (or a video's frames are read in order) and form one trajectory
(the first frame has no estimate). Poses are one per frame in order, or, when the frames and the
pose file both have stamps, associated with the frames by time
(:mod:`m4depthu.inference.time_association`; body poses and clocks: :mod:`m4depthu.inference.pose_files`);
frames without a pose, and with ``min_baseline`` / ``frame_stride`` the frames between keyframes
(:mod:`m4depthu.inference.keyframes`), are skipped and listed in ``frames.csv``. Writes, per
estimated frame ``<stem>``: ``depth/<stem>.npy|.png``, ``uncertainty/<stem>.npy|.png``,
``rel_uncertainty/<stem>.npy|.png``, ``depth_lower/``, ``depth_upper/``, ``preview/<stem>.png``; plus
``frames.csv``, ``predict_info.json``, ``poses_estimated.*`` (the input's pose format),
``predict_manifest.json`` and optionally ``preview.mp4``.
Formats and scales: docs/predict.md.

Every input is checked before anything is written (every frame estimated is decoded once first,
every frame of a video: corrupt files, frame sizes, intrinsics); a problem raises ``PredictError`` (a ``UserError``: one line, exit
status 2). The outputs are written into a staging folder and moved into place once every frame is
done (m4depthu.inference.output_folder), so a failure or Ctrl-C leaves ``output_dir`` as it was.
"""

from __future__ import annotations

import csv
import io
import logging
import math
from pathlib import Path

import cv2
import numpy as np
from omegaconf import DictConfig, OmegaConf
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from m4depthu import result_files
from m4depthu.data.decode import DecodeError, check_complete_file, decode_image_file
from m4depthu.devices import DeviceError, resolve_device
from m4depthu.errors import UserError, hydra_run_dir
from m4depthu.inference import output_folder, writers
from m4depthu.inference import pose_files
from m4depthu.inference.keyframes import select_keyframes
from m4depthu.inference.poses import PoseFileError, relative_motions
from m4depthu.inference.time_association import PoseAssociationError, associate_poses
from m4depthu.inference.video_frames import (
    FrameInputError,
    VideoFrames,
    check_container_stamps,
    frame_names,
    frame_stamps,
    is_video_input,
)
from m4depthu.inference.precision import int8_scheme_name, resolve_precision
from m4depthu.inference.predictor import DEFAULT_INTERVAL_COVERAGE, DEFAULT_MIN_TRANSLATION, Predictor
from m4depthu.model.checkpoint import CheckpointError, load_network, read_checkpoint

log = logging.getLogger("predict")


#: What predict.py may write into its output folder; ``overwrite=true`` replaces only the files
#: its manifest (``predict_manifest.json``) lists.
MAP_FOLDERS: tuple[str, ...] = ("depth", "uncertainty", "rel_uncertainty")
INTERVAL_FOLDERS: tuple[str, ...] = ("depth_lower", "depth_upper")
OUTPUT_FOLDERS: tuple[str, ...] = (*MAP_FOLDERS, *INTERVAL_FOLDERS, "preview")
OUTPUT_FILES: tuple[str, ...] = ("frames.csv", "predict_info.json", "preview.mp4", output_folder.MANIFEST,
                                  "poses_estimated.txt", "poses_estimated.csv", "poses_estimated.npy")
#: ``min_baseline=auto`` where frames are associated with poses by time (chosen with
#: bench/keyframe_baseline.py on validation flights: docs/predict.md, "Keyframes"); one pose per
#: frame in order estimates every frame (``min_baseline`` 0), as predict.py always did.
DEFAULT_MIN_BASELINE: float = 1.25
#: frames.csv statuses of frames that are not estimated (no files are written for them).
SKIP_STATUSES: tuple[str, ...] = ("outside_span", "no_pose_near", "not_keyframe")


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


def check_principal_point(intrinsics: list[float], size: tuple[int, int], image: Path) -> None:
    """Refuse a principal point outside the image: cx in [0, W], cy in [0, H] (pixels of the image
    whose (H, W) is ``size``); such intrinsics are those of another image size or a typo."""
    height, width = size
    for key, value, limit, side in (("cx", intrinsics[2], width, "width"), ("cy", intrinsics[3], height, "height")):
        if not 0.0 <= value <= limit:
            raise PredictError(
                f"intrinsics: {key}={value:g} is outside the image ({image.name} is {width}x{height}: {key} must be in "
                f"[0, {limit}], the image {side} in pixels); intrinsics are in pixels of the input images"
            )


def scan_frames(images: list[Path], intrinsics: list[float], scale_with_size: bool) -> list[list[float]]:
    """Decode every frame once (corrupt and truncated files are refused before any output is
    written) and return the intrinsics of each frame.

    ``intrinsics`` are in pixels of the first frame. A frame of another size is refused, naming it
    and both sizes, unless ``scale_with_size`` (``intrinsics_scale_with_size=true``: the frames come
    from one camera at different resolutions), which scales fx, cx by the width ratio and fy, cy by
    the height ratio.
    """
    first_size: tuple[int, int] | None = None
    per_frame = []
    for path in images:
        size = read_rgb(path).shape[:2]
        if first_size is None:
            first_size = size
            check_principal_point(intrinsics, size, path)
        if size == first_size:
            per_frame.append(list(intrinsics))
            continue
        if not scale_with_size:
            raise PredictError(
                f"{path} is {size[1]}x{size[0]} (WxH) but {images[0].name} is {first_size[1]}x{first_size[0]}: one set of "
                "intrinsics cannot fit frames of different sizes; give frames of one size, or "
                "intrinsics_scale_with_size=true if they come from one camera (the intrinsics, given for the first frame, "
                "are then scaled with each frame's size)"
            )
        sx, sy = size[1] / first_size[1], size[0] / first_size[0]
        fx, fy, cx, cy = intrinsics
        per_frame.append([fx * sx, fy * sy, cx * sx, cy * sy])
    return per_frame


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


def output_names(cfg: DictConfig) -> list[str]:
    """The top-level files and folders of ``output_dir`` that a run with ``cfg`` writes."""
    names = ["frames.csv", "predict_info.json", output_folder.MANIFEST,
             pose_files.estimated_poses_name(str(cfg.pose_format), str(cfg.poses))]
    if cfg.save_npy or cfg.save_png:
        names += list(MAP_FOLDERS) + (list(INTERVAL_FOLDERS) if cfg.get("save_interval", True) else [])
    if cfg.save_preview:
        names.append("preview")
    if cfg.video:
        names.append("preview.mp4")
    return names


def prepare_output_dir(folder: Path, overwrite: bool,
                       names: list[str] | tuple[str, ...] = OUTPUT_FOLDERS + OUTPUT_FILES) -> frozenset[str]:
    """Refuse to mix two runs' results in one folder, and to write into a file or folder that
    predict.py did not write; returns the previous run's files (its manifest), which the new run
    replaces when it is done. Nothing is deleted here (m4depthu.inference.output_folder)."""
    try:
        return output_folder.check_output_dir(folder, overwrite, names)
    except output_folder.OutputFolderError as error:
        raise PredictError(str(error)) from error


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
    if cfg.pose_format not in pose_files.ALL_POSE_FORMATS:
        raise PredictError(f"pose_format={cfg.pose_format!r} is unknown; expected one of {list(pose_files.ALL_POSE_FORMATS)}")
    intrinsics = _intrinsics(cfg.intrinsics)
    depth_range = _range(cfg.depth_range, "depth_range")
    uncertainty_range = _range(cfg.uncertainty_range, "uncertainty_range")
    selection = _selection_keys(cfg)
    try:
        if is_video_input(cfg.input):
            video, images = VideoFrames(cfg.input), None
            video.scan()  # every frame decoded once: an unreadable video is refused here
            names = frame_names(video.count)
            check_principal_point(intrinsics, video.size, Path(cfg.input))
        else:
            video, images = None, list_images(cfg.input, list(cfg.image_extensions))
            names = [p.stem for p in images]
        stamps, stamp_source = frame_stamps(cfg.get("image_timestamps", "auto"), str(cfg.get("image_timestamps_unit", "auto")),
                                            names, video)
    except FrameInputError as error:
        raise PredictError(str(error)) from error
    camera = _camera_poses(cfg)
    if video is not None and stamp_source == "container" and camera.stamps_ns is not None:
        try:
            check_container_stamps(video, names)
        except FrameInputError as error:
            raise PredictError(str(error)) from error
    plan = _associate(cfg, names, stamps, stamp_source, camera)
    baseline = selection["min_baseline"]
    if baseline is None:  # auto
        baseline = DEFAULT_MIN_BASELINE if plan.by_time else 0.0
    keep = select_keyframes(plan.poses[:, :3, 3], plan.has_pose, baseline, selection["frame_stride"])
    plan.status = np.where(plan.has_pose & ~keep, "not_keyframe", plan.pose_status).astype(object)
    plan.min_baseline = baseline
    try:
        resolve_precision(str(cfg.get("precision", "float32")))
    except ValueError as error:
        raise PredictError(str(error)) from error
    out = _output_dir(cfg)
    previous = prepare_output_dir(out, bool(cfg.get("overwrite", False)), output_names(cfg))
    scale_with_size = bool(cfg.get("intrinsics_scale_with_size", False))
    if images is not None:
        kept = np.flatnonzero(keep)
        frame_intrinsics = dict(zip(kept.tolist(), scan_frames([images[i] for i in kept], intrinsics, scale_with_size)))
    else:
        frame_intrinsics = {int(i): list(intrinsics) for i in np.flatnonzero(keep)}
    predictor = _load_predictor(cfg)
    motions = relative_motions(plan.poses[keep])
    created = not out.exists()
    staging = output_folder.new_staging_folder(out)
    try:
        _predict_into(cfg, staging, _frames(images, video, names, keep), plan, keep, frame_intrinsics, motions,
                      predictor, intrinsics, depth_range, uncertainty_range)
        output_folder.commit(staging, out, previous)
    except BaseException:
        output_folder.discard(staging, out, created)
        raise
    log.info("done: %s", out)
    return out


class _Plan:
    """The association of frames with poses: per frame a camera pose (NaN where none) and a status."""

    def __init__(self, names, poses, pose_status, has_pose, stamps, by_time, info, pose_stamps=None):
        self.names, self.poses, self.pose_status, self.has_pose = names, poses, pose_status, has_pose
        self.status = pose_status  # frames.csv status of a frame not estimated (run() adds not_keyframe)
        self.stamps, self.by_time, self.info = stamps, by_time, info
        self.pose_stamps = stamps if by_time else pose_stamps  # stamps of poses_estimated.*
        self.min_baseline = 0.0


def _number(cfg: DictConfig, key: str, default, minimum: float | None = 0.0, integer: bool = False):
    value = cfg.get(key, default)
    if value is None or (value == "auto" and default == "auto"):
        return value
    try:
        number = int(value) if integer else float(value)
        if integer and number != float(value):
            raise ValueError
    except (TypeError, ValueError) as error:
        raise PredictError(f"{key}={value!r}: expected {'an integer' if integer else 'a number'}") from error
    if not math.isfinite(number) or (minimum is not None and number < minimum):
        raise PredictError(f"{key}={value!r}: expected a finite {'integer' if integer else 'number'}"
                           + (f" >= {minimum:g}" if minimum is not None else ""))
    return number


def _selection_keys(cfg: DictConfig) -> dict:
    """``min_baseline`` (None for auto) and ``frame_stride`` (None or >= 1), checked."""
    baseline = _number(cfg, "min_baseline", "auto")
    if isinstance(baseline, str) and baseline != "auto":
        raise PredictError(f"min_baseline={baseline!r}: expected auto or metres >= 0")
    stride = _number(cfg, "frame_stride", None, 1, integer=True)
    return {"min_baseline": None if baseline == "auto" else baseline, "frame_stride": stride}


def _camera_poses(cfg: DictConfig) -> pose_files.TimedPoses:
    """The pose file read and re-expressed as world-from-camera (OpenCV axes) at camera-clock stamps."""
    columns = None
    try:
        unit = pose_files.check_unit(str(cfg.get("pose_time_unit", "s")), "pose_time_unit")
        if cfg.pose_format == "csv":
            value = cfg.get("pose_columns")
            columns = pose_files.csv_columns(OmegaConf.to_container(value) if OmegaConf.is_config(value) else value)
        camera_from_body = pose_files.parse_extrinsic(_plain(cfg.get("camera_from_body")), "camera_from_body")
        body_from_camera = pose_files.parse_extrinsic(_plain(cfg.get("body_from_camera")), "body_from_camera")
    except PoseFileError as error:
        raise PredictError(str(error)) from error
    if camera_from_body is not None and body_from_camera is not None:
        raise PredictError("camera_from_body and body_from_camera are both set: give one (they are inverses)")
    if body_from_camera is not None:
        camera_from_body = pose_files.invert_pose(body_from_camera)
    offset = _number(cfg, "time_offset", 0.0, None) or 0.0
    try:
        timed = pose_files.read_pose_file(cfg.poses, cfg.pose_format, columns, unit)
        return pose_files.to_camera(timed, camera_from_body, int(round(float(offset) * 1e9)), cfg.camera_axes)
    except (OSError, PoseFileError, ValueError) as error:
        message = str(error)
        raise PredictError(message if message.startswith("pose") else f"poses={cfg.poses}: {message}") from error


def _plain(value):
    return OmegaConf.to_container(value) if OmegaConf.is_config(value) else value


def _associate(cfg: DictConfig, names: list[str], stamps, stamp_source: str, camera: pose_files.TimedPoses) -> _Plan:
    """Frames -> poses: by time when both the frames and the poses have stamps, else one pose per frame in order."""
    count = len(names)
    if stamps is None or camera.stamps_ns is None:
        if str(cfg.get("image_timestamps", "auto")) not in ("auto", "none") and camera.stamps_ns is None:
            raise PredictError(f"image_timestamps={cfg.get('image_timestamps')}: pose_format={cfg.pose_format} has no "
                               f"stamps to associate with; use a timestamped format ({list(pose_files.TIMED_POSE_FORMATS)}) "
                               "or image_timestamps=none (one pose per frame, in order)")
        if len(camera.poses) != count:
            raise PredictError(
                f"poses={cfg.poses} holds {len(camera.poses)} poses but input={cfg.input} holds {count} "
                f"{'frames' if is_video_input(cfg.input) else 'images'}; one pose per image is needed, in the images' "
                "name order (or associate by timestamp: a timestamped pose_format and image_timestamps=<file>, docs/predict.md)"
            )
        info = {"mode": "order", "image_timestamps": stamp_source}
        return _Plan(names, camera.poses, np.full(count, "order", dtype=object), np.ones(count, dtype=bool), stamps,
                     False, info, camera.stamps_ns)
    max_delay = _number(cfg, "max_pose_delay", 0.05)
    origin = int(stamps[0])
    frame_s = pose_files.seconds_since(stamps, origin)
    pose_s = pose_files.seconds_since(camera.stamps_ns, origin)
    try:
        poses, status = associate_poses(frame_s, pose_s, camera.poses, max_delay)
    except PoseAssociationError as error:
        message = str(error)
        raise PredictError(message if message.startswith("max_pose_delay") else f"poses={cfg.poses}: {message}") from error
    status = status.astype(object)
    has_pose = np.isin(status, ("exact", "interpolated"))
    offset = float(cfg.get("time_offset", 0.0) or 0.0)
    spans = (f"the frames span [{frame_s[0]:.3f}, {frame_s[-1]:.3f}] s and the poses (after time_offset={offset:g} s) "
             f"[{pose_s[0]:.3f}, {pose_s[-1]:.3f}] s from the first frame's stamp")
    if not has_pose.any():
        raise PredictError(
            f"poses={cfg.poses}: no frame of input={cfg.input} has a pose within max_pose_delay={max_delay:g} s: {spans}; "
            "check image_timestamps / image_timestamps_unit / time_offset (or image_timestamps=none: one pose per frame)")
    skipped = {key: int((status == key).sum()) for key in ("outside_span", "no_pose_near")}
    if sum(skipped.values()):
        log.warning("%d of %d frames have no pose and are skipped (frames.csv status; predict_info.json frames): "
                    "%d outside the poses' span (%s), %d without a pose within max_pose_delay=%g s (%s); %s",
                    sum(skipped.values()), count, skipped["outside_span"], _name_runs(names, status == "outside_span"),
                    skipped["no_pose_near"], max_delay, _name_runs(names, status == "no_pose_near"), spans)
    info = {"mode": "time", "image_timestamps": stamp_source, "time_offset_s": offset, "max_pose_delay_s": max_delay,
            "exact": int((status == "exact").sum()), "interpolated": int((status == "interpolated").sum())}
    return _Plan(names, poses, status, has_pose, stamps, True, info)


def _name_runs(names: list[str], mask: np.ndarray, most: int = 4) -> str:
    """``a-b, c, ...``: the runs of consecutive frames in ``mask``, by name (the first ``most``)."""
    runs, start = [], None
    for i, flag in enumerate([*mask.tolist(), False]):
        if flag and start is None:
            start = i
        elif not flag and start is not None:
            runs.append(names[start] if i - 1 == start else f"{names[start]}-{names[i - 1]}")
            start = None
    if not runs:
        return "none"
    return ", ".join(runs[:most]) + (f", ... ({len(runs) - most} more runs)" if len(runs) > most else "")


def _frames(images: list[Path] | None, video: VideoFrames | None, names: list[str], keep: np.ndarray):
    """(index, output stem, frames.csv image name, RGB or None) for every frame: the image only
    for the frames estimated (a video's other frames are decoded and dropped)."""
    if images is not None:
        for index, path in enumerate(images):
            yield index, names[index], path.name, read_rgb(path) if keep[index] else None
        return
    try:
        for index, image in enumerate(video.frames()):
            yield index, names[index], names[index], image if keep[index] else None
    except FrameInputError as error:
        raise PredictError(str(error)) from error


def _output_dir(cfg: DictConfig) -> Path:
    """``output_dir``, or the Hydra run folder (outputs/predict/<date>/<time>) where it is null."""
    value = cfg.get("output_dir")
    if value in (None, ""):
        value = hydra_run_dir()
    if value is None:
        raise PredictError("output_dir=...: required (outside predict.py there is no Hydra run folder to default to)")
    return Path(value)


def _predict_into(cfg: DictConfig, out: Path, frames, plan: _Plan, keep: np.ndarray, frame_intrinsics: dict,
                  motions, predictor: Predictor, intrinsics: list[float], depth_range, uncertainty_range) -> None:
    """Every estimated frame's outputs, ``frames.csv``, ``predict_info.json`` and the estimated
    frames' poses, written into ``out``."""
    counts = {key: int((plan.status == key).sum()) for key in SKIP_STATUSES}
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
        "intrinsics_scaled_with_size": any(k != intrinsics for k in frame_intrinsics.values()),
        "png_scales": {
            "depth": writers.DEPTH_PNG_SCALE,
            "uncertainty": writers.UNCERTAINTY_PNG_SCALE,
            "rel_uncertainty": writers.REL_UNCERTAINTY_PNG_SCALE,
            "depth_lower": writers.DEPTH_PNG_SCALE,
            "depth_upper": writers.DEPTH_PNG_SCALE,
        },
        "input": {"path": str(cfg.input), "kind": "video" if is_video_input(cfg.input) else "images"},
        "frames": {"total": len(plan.names), "estimated": int(keep.sum()), "skipped": counts},
        "association": plan.info,
        "keyframes": {"min_baseline_m": plan.min_baseline, "frame_stride": cfg.get("frame_stride")},
        "estimated_poses": pose_files.estimated_poses_name(str(cfg.pose_format), str(cfg.poses)),
        "output_dir": str(out.parent),  # out is the staging folder inside it
        "config": OmegaConf.to_container(cfg, resolve=True),
    }
    if cfg.get("save_interval", True) and not predictor.calibrated:
        log.warning("%s carries no uncertainty calibration: depth_lower/depth_upper are the raw model's %d %% intervals, "
                    "which a loss with beta < 1 makes too wide by design; fit one with eval.py calibrate=true (docs/metrics.md)",
                    cfg.ckpt_path, round(100 * predictor.interval_coverage))
    result_files.write_json(out / "predict_info.json", info)
    log.info("%d frames (%d estimated), network %s at %dx%d, writing to %s", len(plan.names), int(keep.sum()),
             predictor.uncertainty_mode, *predictor.input_size, out.parent)

    rows = []
    fed = 0  # index into motions (the estimated frames)
    video = writers.PreviewVideo(out / "preview.mp4", cfg.video_fps) if cfg.video else None
    columns = (TextColumn("[bold]predict"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(), TextColumn("{task.description}"))
    try:
        with Progress(*columns, transient=False) as progress:
            task = progress.add_task("", total=len(plan.names))
            for index, name, label, image in frames:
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
                    panel = _write_frame(cfg, out, name, image, result, depth_range, uncertainty_range)
                    if video is not None:
                        video.write(panel)
                    valid = result.depth[result.depth > 0] if result.valid else np.zeros(0)
                    row.update(valid=int(result.valid), status=result.status,
                               depth_median_m=f"{np.median(valid):.4f}" if valid.size else "")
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
    buffer = io.StringIO()
    table = csv.DictWriter(buffer, fieldnames=list(rows[0]))
    table.writeheader()
    table.writerows(rows)
    result_files.write_text(out / "frames.csv", buffer.getvalue())
    _write_estimated_poses(cfg, out, plan, keep)


def _write_estimated_poses(cfg: DictConfig, out: Path, plan: _Plan, keep: np.ndarray) -> None:
    """``poses_estimated.*``: world-from-camera (OpenCV axes) of the estimated frames, input's format."""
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
        columns = pose_files.csv_columns(_plain(cfg.get("pose_columns")))
    text = pose_files.format_poses(str(cfg.pose_format), poses, stamps, columns, str(cfg.get("pose_time_unit", "s")))
    result_files.write_text(out / name, text)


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
