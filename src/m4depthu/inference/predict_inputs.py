"""The frames and poses predict.py reads: the input's frames, the pose file as camera poses, the
association of the two and the keyframes estimated, every file checked before any output is written.

Frames come from an image folder (name order) or a video; poses are associated with them by time
when both have stamps (:mod:`m4depthu.poses.association`), else one pose per frame in
order; :mod:`m4depthu.poses.keyframes` then chooses the frames estimated. Problems raise
:class:`~m4depthu.inference.predict_options.PredictError`.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from omegaconf import DictConfig

from m4depthu.data.decode import DecodeError, check_complete_file, decode_image_file
from m4depthu.inference.predict_options import (
    DEFAULT_MIN_BASELINE,
    CheckedOptions,
    PredictError,
    number_option,
    option,
    plain,
)
from m4depthu.inference.video_frames import (
    FrameInputError,
    VideoFrames,
    check_container_stamps,
    frame_names,
    frame_stamps,
    is_video_input,
)
from m4depthu.model.checkpoint import CheckpointError, load_checkpoint_file, trained_frame_spacing
from m4depthu.poses import files as pose_files
from m4depthu.poses.association import PoseAssociationError, associate_poses
from m4depthu.poses.keyframes import select_keyframes
from m4depthu.poses.rigid import PoseFileError

log = logging.getLogger("predict")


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
        raise PredictError(
            f"input={folder}: several images share the name stem {duplicates[:3]} (outputs would collide)"
        )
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
                f"{path} is {size[1]}x{size[0]} (WxH) but {images[0].name} "
                f"is {first_size[1]}x{first_size[0]}: one set of "
                "intrinsics cannot fit frames of different sizes; give frames of one size, or "
                "intrinsics_scale_with_size=true if they come from one "
                "camera (the intrinsics, given for the first frame, "
                "are then scaled with each frame's size)"
            )
        sx, sy = size[1] / first_size[1], size[0] / first_size[0]
        fx, fy, cx, cy = intrinsics
        per_frame.append([fx * sx, fy * sy, cx * sx, cy * sy])
    return per_frame


@dataclass
class FrameSource:
    """The frames of ``input=``: an image folder's files (``images``, name order) or a video's
    frames (``video``); ``names`` are the output stems, one per frame."""

    images: list[Path] | None
    video: VideoFrames | None
    names: list[str]

    def frame_intrinsics(
        self, keep: np.ndarray, intrinsics: list[float], scale_with_size: bool
    ) -> dict[int, list[float]]:
        """Intrinsics of every estimated frame (index in ``keep``); an image folder's estimated
        frames are decoded once here (:func:`scan_frames`), a video's were when it was opened."""
        kept = np.flatnonzero(keep)
        if self.images is not None:
            return dict(zip(kept.tolist(), scan_frames([self.images[i] for i in kept], intrinsics, scale_with_size)))
        return {int(i): list(intrinsics) for i in kept}

    def frames(self, keep: np.ndarray) -> Iterator[tuple[int, str, str, np.ndarray | None]]:
        """(index, output stem, frames.csv image name, RGB or None) for every frame: the image only
        for the frames estimated (a video's other frames are decoded and dropped)."""
        if self.images is not None:
            for index, path in enumerate(self.images):
                yield index, self.names[index], path.name, read_rgb(path) if keep[index] else None
            return
        try:
            for index, image in enumerate(self.video.frames()):
                yield index, self.names[index], self.names[index], image if keep[index] else None
        except FrameInputError as error:
            raise PredictError(str(error)) from error


def open_frames(cfg: DictConfig, intrinsics: list[float]) -> tuple[FrameSource, np.ndarray | None, str]:
    """The frames of ``input=`` and their stamps (ns, or None) with where the stamps came from.
    A video is decoded once here (an unreadable one is refused); an image folder's files are checked complete."""
    try:
        if is_video_input(cfg.input):
            video = VideoFrames(cfg.input)
            video.scan()  # every frame decoded once: an unreadable video is refused here
            source = FrameSource(None, video, frame_names(video.count))
            check_principal_point(intrinsics, video.size, Path(cfg.input))
        else:
            images = list_images(cfg.input, list(cfg.image_extensions))
            source = FrameSource(images, None, [p.stem for p in images])
        stamps, stamp_source = frame_stamps(
            option(cfg, "image_timestamps"), str(option(cfg, "image_timestamps_unit")), source.names, source.video
        )
    except FrameInputError as error:
        raise PredictError(str(error)) from error
    return source, stamps, stamp_source


def camera_poses(cfg: DictConfig) -> pose_files.TimedPoses:
    """The pose file read and re-expressed as world-from-camera (OpenCV axes) at camera-clock stamps."""
    columns = None
    try:
        unit = pose_files.check_unit(str(option(cfg, "pose_time_unit")), "pose_time_unit")
        if cfg.pose_format == "csv":
            columns = pose_files.csv_columns(plain(option(cfg, "pose_columns")))
        camera_from_body = pose_files.parse_extrinsic(plain(option(cfg, "camera_from_body")), "camera_from_body")
        body_from_camera = pose_files.parse_extrinsic(plain(option(cfg, "body_from_camera")), "body_from_camera")
    except PoseFileError as error:
        raise PredictError(str(error)) from error
    if camera_from_body is not None and body_from_camera is not None:
        raise PredictError("camera_from_body and body_from_camera are both set: give one (they are inverses)")
    if body_from_camera is not None:
        camera_from_body = pose_files.invert_pose(body_from_camera)
    offset = number_option(cfg, "time_offset", None) or 0.0
    try:
        timed = pose_files.read_pose_file(cfg.poses, cfg.pose_format, columns, unit)
        return pose_files.to_camera(timed, camera_from_body, int(round(float(offset) * 1e9)), cfg.camera_axes)
    except (OSError, PoseFileError, ValueError) as error:
        message = str(error)
        raise PredictError(message if message.startswith("pose") else f"poses={cfg.poses}: {message}") from error


class FramePlan:
    """The association of frames with poses: per frame a camera pose (NaN where none) and a status."""

    def __init__(self, names, poses, pose_status, has_pose, stamps, by_time, info, pose_stamps=None):
        self.names, self.poses, self.pose_status, self.has_pose = names, poses, pose_status, has_pose
        self.status = pose_status  # frames.csv status of a frame not estimated (choose_keyframes adds not_keyframe)
        self.stamps, self.by_time, self.info = stamps, by_time, info
        self.pose_stamps = stamps if by_time else pose_stamps  # stamps of poses_estimated.*
        self.min_baseline = 0.0
        self.frame_stride: int | None = None


def associate(cfg: DictConfig, names: list[str], stamps, stamp_source: str, camera: pose_files.TimedPoses) -> FramePlan:
    """Frames -> poses: by time when both the frames and the poses have stamps, else one pose per frame in order."""
    count = len(names)
    if stamps is None or camera.stamps_ns is None:
        if str(option(cfg, "image_timestamps")) not in ("auto", "none") and camera.stamps_ns is None:
            raise PredictError(
                f"image_timestamps={cfg.get('image_timestamps')}: pose_format={cfg.pose_format} has no "
                f"stamps to associate with; use a timestamped format ({list(pose_files.TIMED_POSE_FORMATS)}) "
                "or image_timestamps=none (one pose per frame, in order)"
            )
        if len(camera.poses) != count:
            raise PredictError(
                f"poses={cfg.poses} holds {len(camera.poses)} poses but input={cfg.input} holds {count} "
                f"{'frames' if is_video_input(cfg.input) else 'images'}; one pose per image is needed, in the images' "
                "name order (or associate by timestamp: a timestamped "
                "pose_format and image_timestamps=<file>, docs/predict.md)"
            )
        info = {"mode": "order", "image_timestamps": stamp_source}
        return FramePlan(
            names,
            camera.poses,
            np.full(count, "order", dtype=object),
            np.ones(count, dtype=bool),
            stamps,
            False,
            info,
            camera.stamps_ns,
        )
    max_delay = number_option(cfg, "max_pose_delay")
    origin = int(stamps[0])
    frame_s = pose_files.seconds_since(stamps, origin)
    pose_s = pose_files.seconds_since(camera.stamps_ns, origin)
    try:
        poses, status = associate_poses(frame_s, pose_s, camera.poses, max_delay)
    except PoseAssociationError as error:
        message = str(error)
        raise PredictError(
            message if message.startswith("max_pose_delay") else f"poses={cfg.poses}: {message}"
        ) from error
    status = status.astype(object)
    has_pose = np.isin(status, ("exact", "interpolated"))
    offset = float(option(cfg, "time_offset") or 0.0)
    spans = (
        f"the frames span [{frame_s[0]:.3f}, {frame_s[-1]:.3f}] s and the poses (after time_offset={offset:g} s) "
        f"[{pose_s[0]:.3f}, {pose_s[-1]:.3f}] s from the first frame's stamp"
    )
    if not has_pose.any():
        raise PredictError(
            f"poses={cfg.poses}: no frame of input={cfg.input} has a pose within max_pose_delay={max_delay:g} s: "
            f"{spans}; "
            "check image_timestamps / image_timestamps_unit / "
            "time_offset (or image_timestamps=none: one pose per frame)"
        )
    skipped = {key: int((status == key).sum()) for key in ("outside_span", "no_pose_near")}
    if sum(skipped.values()):
        log.warning(
            "%d of %d frames have no pose and are skipped (frames.csv status; predict_info.json frames): "
            "%d outside the poses' span (%s), %d without a pose within max_pose_delay=%g s (%s); %s",
            sum(skipped.values()),
            count,
            skipped["outside_span"],
            name_runs(names, status == "outside_span"),
            skipped["no_pose_near"],
            max_delay,
            name_runs(names, status == "no_pose_near"),
            spans,
        )
    info = {
        "mode": "time",
        "image_timestamps": stamp_source,
        "time_offset_s": offset,
        "max_pose_delay_s": max_delay,
        "exact": int((status == "exact").sum()),
        "interpolated": int((status == "interpolated").sum()),
    }
    return FramePlan(names, poses, status, has_pose, stamps, True, info)


def name_runs(names: list[str], mask: np.ndarray, most: int = 4) -> str:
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


def choose_keyframes(plan: FramePlan, options: CheckedOptions, trained_spacing: dict | None = None) -> np.ndarray:
    """The (N,) mask of the frames estimated; ``plan.status`` marks the others with a pose
    ``not_keyframe`` and ``plan.min_baseline`` records the baseline used (auto resolved).

    ``min_baseline=auto`` (with no ``frame_stride``): the spacing the checkpoint was trained with
    (``trained_spacing``, :func:`~m4depthu.model.checkpoint.trained_frame_spacing`) whatever the
    association, where it records one; else :data:`DEFAULT_MIN_BASELINE` for frames associated by
    time and every frame for one pose per frame in order."""
    baseline, stride = options.min_baseline, options.frame_stride
    if baseline is None:  # auto
        trained = trained_spacing or {}
        if stride is None and trained.get("frame_stride"):
            baseline, stride = 0.0, int(trained["frame_stride"])
        elif trained.get("min_baseline"):
            baseline = float(trained["min_baseline"])
        else:
            baseline = DEFAULT_MIN_BASELINE if plan.by_time else 0.0
    keep = select_keyframes(plan.poses[:, :3, 3], plan.has_pose, baseline, stride)
    plan.status = np.where(plan.has_pose & ~keep, "not_keyframe", plan.pose_status).astype(object)
    plan.min_baseline, plan.frame_stride = baseline, stride
    return keep


@dataclass
class PredictInputs:
    """What predict.py estimates: the frames, their association with poses and the keyframe mask (N,)."""

    source: FrameSource
    plan: FramePlan
    keep: np.ndarray


def read_inputs(cfg: DictConfig, options: CheckedOptions) -> PredictInputs:
    """The frames and poses of ``cfg``, associated, with the keyframes chosen (every file checked)."""
    source, stamps, stamp_source = open_frames(cfg, options.intrinsics)
    camera = camera_poses(cfg)
    if source.video is not None and stamp_source == "container" and camera.stamps_ns is not None:
        try:
            check_container_stamps(source.video, source.names)
        except FrameInputError as error:
            raise PredictError(str(error)) from error
    plan = associate(cfg, source.names, stamps, stamp_source, camera)
    return PredictInputs(source, plan, choose_keyframes(plan, options, checkpoint_spacing(cfg)))


def checkpoint_spacing(cfg: DictConfig) -> dict | None:
    """The frame spacing ``ckpt_path`` was trained with (None where it records none or cannot be
    read: loading the network reports an unreadable checkpoint, naming ckpt_path)."""
    try:  # memory-mapped: only the metadata is read here, the network loads later
        checkpoint = load_checkpoint_file(cfg.ckpt_path, mmap=True)
    except CheckpointError:
        return None
    return trained_frame_spacing(checkpoint) if isinstance(checkpoint, dict) else None
