r"""Turn a recording that predict.py reads (images, depth maps, a pose file) into the TUM RGB-D layout
that ``data=tum_rgbd`` trains and evaluates on (docs/data.md, "Your own recording").

    python -m m4depthu.data.to_tum_layout --images <dir> --depth <dir> --depth-scale 1000 \\
        --poses <file> --pose-format tum --intrinsics fx fy cx cy --out <new dir>
    (console script: m4depthu-to-tum)

Inputs:
* ``--images``: a folder of colour images (``--image-glob``, default every .png/.jpg), name order;
* ``--depth``: a folder of depth maps in the same order and number (``--depth-glob``): 16-bit PNG
  with ``--depth-scale`` units per metre, or ``.npy`` metres; 0 = no measurement;
* ``--poses``: a pose file in any ``pose_format`` predict.py reads (tum, euroc, csv, kitti,
  matrices), or a folder of one 4x4 text file per frame (``matrices``, ``--pose-glob``); the
  poses of the camera, or of a body with ``--camera-from-body`` / ``--body-from-camera``; camera
  axes ``--camera-axes`` (opencv, opengl, ned);
* frame stamps: from the image file names (``--image-stamps name``, in ``--stamp-unit``), needed
  to associate a timed pose file; or ``order`` (one pose per image, stamped ``i / --fps``).

It writes ``--out`` (a new or empty folder, never inside an input): ``rgb/`` (the images, copied),
``depth/`` (16-bit PNG at ``--out-depth-scale``, TUM's 5000 by default), ``rgb.txt``, ``depth.txt``,
``groundtruth.txt`` (world-from-camera, OpenCV axes) and ``recording.yaml`` (the keys to give
``data=tum_rgbd``). Anything it cannot map is refused with the file (and line) at fault.
It uses argparse, as the other file converters (``m4depthu-convert-tf``): it has no configuration
to compose, only paths.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from m4depthu.data.decode import DecodeError, decode_image_file, read_depth_map
from m4depthu.data.tum_recording import DEPTH_LIST, RGB_LIST, TRAJECTORY, TUM_DEPTH_SCALE
from m4depthu.errors import USER_ERROR_STATUS, UserError
from m4depthu.poses.files import (
    ALL_POSE_FORMATS,
    TIME_UNITS,
    PoseFileError,
    TimedPoses,
    format_seconds,
    parse_extrinsic,
    parse_stamp_ns,
    read_pose_file,
    to_camera,
)
from m4depthu.poses.rigid import (
    CAMERA_AXES,
    ORTHONORMALIZE_TOLERANCE,
    check_poses,
    invert_pose,
    matrix_to_quaternion,
    orthonormalize_poses,
)

IMAGE_SUFFIXES: tuple[str, ...] = (".png", ".jpg", ".jpeg")


class ConversionError(UserError, ValueError):
    """An input the converter cannot map (the message names the file, and the line where there is one)."""


def _files(folder: Path, pattern: str | None, suffixes: Sequence[str], what: str) -> list[Path]:
    if not folder.is_dir():
        raise ConversionError(f"--{what}: {folder} is not a folder")
    found = (
        sorted(folder.glob(pattern)) if pattern else sorted(p for p in folder.iterdir() if p.suffix.lower() in suffixes)
    )
    found = [p for p in found if p.is_file()]
    if not found:
        raise ConversionError(
            f"--{what}: no file {'matching ' + repr(pattern) if pattern else 'with suffix ' + str(list(suffixes))} "
            f"in {folder}"
        )
    return found


def read_matrix_file(path: Path) -> np.ndarray:
    """One pose per file: a 4x4 (or 3x4) world-from-camera matrix written as 16 (12) numbers, in rows
    or on one line (7-Scenes' ``frame-XXXXXX.pose.txt``)."""
    try:
        numbers = np.array(path.read_text().split(), dtype=np.float64)
    except (OSError, UnicodeDecodeError, ValueError) as error:
        raise ConversionError(f"pose file {path}: not a matrix of numbers ({error})") from None
    if numbers.size not in (12, 16):
        raise ConversionError(f"pose file {path}: {numbers.size} numbers, expected 16 (4x4) or 12 (3x4)")
    pose = np.eye(4)
    pose[: numbers.size // 4] = numbers.reshape(-1, 4)
    return pose


def _stamps(images: list[Path], mode: str, unit: str, fps: float) -> np.ndarray:
    if mode == "order":
        return np.round(np.arange(len(images)) * (1e9 / fps)).astype(np.int64)
    stamps = []
    for image in images:
        try:
            stamps.append(parse_stamp_ns(image.stem, unit, f"image {image}"))
        except PoseFileError:
            raise ConversionError(
                f"--image-stamps name: the file name of {image} is not a stamp in {unit} "
                "(use --image-stamps order for one pose per image, in name order)"
            ) from None
    stamps = np.asarray(stamps, dtype=np.int64)
    repeated = np.flatnonzero(np.diff(stamps) <= 0)
    if repeated.size:
        i = int(repeated[0]) + 1
        raise ConversionError(f"images {images[i - 1].name} and {images[i].name}: their stamps do not increase")
    return stamps


def _poses(args: argparse.Namespace) -> TimedPoses:
    poses_path = Path(args.poses)
    try:
        if poses_path.is_dir():
            if args.pose_format != "matrices":
                raise ConversionError(
                    f"--poses {poses_path} is a folder: only --pose-format matrices reads one file per frame"
                )
            files = _files(poses_path, args.pose_glob, (".txt",), "poses")
            timed = TimedPoses(np.stack([read_matrix_file(f) for f in files]), None)
        else:
            columns = dict(item.split("=", 1) for item in args.pose_columns) if args.pose_columns else None
            timed = read_pose_file(poses_path, args.pose_format, columns, args.pose_time_unit, checked=False)
        if args.orthonormalize:
            timed = TimedPoses(orthonormalize_poses(timed.poses, str(poses_path)), timed.stamps_ns)
        else:
            try:
                check_poses(timed.poses, str(poses_path))
            except PoseFileError as error:
                raise ConversionError(
                    f"{error}; --orthonormalize replaces each rotation by the nearest one when it deviates by "
                    f"at most {ORTHONORMALIZE_TOLERANCE}"
                ) from None
        if args.camera_from_body and args.body_from_camera:
            raise ConversionError("give --camera-from-body or --body-from-camera, not both")
        extrinsic = parse_extrinsic(args.camera_from_body, "--camera-from-body")
        if args.body_from_camera:
            extrinsic = invert_pose(parse_extrinsic(args.body_from_camera, "--body-from-camera"))
        return to_camera(timed, extrinsic, 0, args.camera_axes)
    except PoseFileError as error:
        raise ConversionError(str(error)) from None


def _check_output(out: Path, inputs: Sequence[Path]) -> None:
    resolved = out.resolve()
    for folder in inputs:
        folder = folder.resolve()
        if resolved == folder or (folder.is_dir() and resolved.is_relative_to(folder)):
            raise ConversionError(
                f"--out {out} lies inside the input {folder}: the converter never writes into its input"
            )
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ConversionError(f"--out {out} exists and is not an empty folder: choose a new one")


def convert(args: argparse.Namespace) -> Path:
    """Write the TUM layout of ``args`` (see the module docstring); returns the output folder."""
    images = _files(Path(args.images), args.image_glob, IMAGE_SUFFIXES, "images")
    depths = _files(Path(args.depth), args.depth_glob, (".png", ".npy"), "depth")
    if len(images) != len(depths):
        raise ConversionError(
            f"--images {args.images} holds {len(images)} images but --depth {args.depth} holds {len(depths)} depth "
            "maps: they are paired in name order, one depth map per image"
        )
    out = Path(args.out)
    _check_output(out, [Path(args.images), Path(args.depth), Path(args.poses)])
    camera = _poses(args)
    mode = args.image_stamps
    if camera.stamps_ns is None and mode == "name":
        mode = "order"  # kitti, matrices: one pose per image
    if camera.stamps_ns is None and len(camera.poses) != len(images):
        raise ConversionError(
            f"--poses {args.poses} holds {len(camera.poses)} poses for {len(images)} images: pose format "
            f"{args.pose_format} has no stamps, so one pose per image is needed, in name order"
        )
    if camera.stamps_ns is not None and mode == "order":
        raise ConversionError(
            f"--pose-format {args.pose_format} poses are stamped: the images need stamps too (--image-stamps name)"
        )
    stamps = _stamps(images, mode, args.stamp_unit, float(args.fps))
    pose_stamps = camera.stamps_ns if camera.stamps_ns is not None else stamps
    limit = 65535 / float(args.out_depth_scale)
    staging = out.with_name(f".{out.name}.partial")
    if staging.exists():
        shutil.rmtree(staging)
    (staging / "rgb").mkdir(parents=True)
    (staging / "depth").mkdir()
    rgb_lines, depth_lines = ["# timestamp filename"], ["# timestamp filename"]
    try:
        for index, (image, depth_path, stamp) in enumerate(zip(images, depths, stamps)):
            decoded = decode_image_file(image, cv2.IMREAD_COLOR)  # refuses truncated and corrupt files
            depth = read_depth_map(depth_path, float(args.depth_scale), args.invalid_depth_value).astype(np.float64)
            if depth.shape != decoded.shape[:2]:
                raise ConversionError(
                    f"{depth_path} is {depth.shape[1]}x{depth.shape[0]} but its image {image} is "
                    f"{decoded.shape[1]}x{decoded.shape[0]}: a depth map must have its image's size"
                )
            if depth.max() >= limit:
                raise ConversionError(
                    f"{depth_path}: depth {depth.max():.2f} m does not fit a 16-bit PNG at --out-depth-scale "
                    f"{args.out_depth_scale} (at most {limit:.2f} m): give a smaller one, e.g. 1000 or 256"
                )
            name = f"{format_seconds(int(stamp))}"
            target = Path("rgb") / f"{name}{image.suffix.lower()}"
            shutil.copyfile(image, staging / target)
            encoded = np.round(depth * float(args.out_depth_scale)).astype(np.uint16)
            cv2.imwrite(str(staging / "depth" / f"{name}.png"), encoded)
            rgb_lines.append(f"{name} {target.as_posix()}")
            depth_lines.append(f"{name} depth/{name}.png")
        (staging / RGB_LIST).write_text("\n".join(rgb_lines) + "\n")
        (staging / DEPTH_LIST).write_text("\n".join(depth_lines) + "\n")
        rows = ["# timestamp tx ty tz qx qy qz qw (world-from-camera, OpenCV camera axes)"]
        quaternions = matrix_to_quaternion(camera.poses[:, :3, :3])
        for stamp, pose, q in zip(pose_stamps, camera.poses, quaternions):
            t = pose[:3, 3]
            rows.append(
                f"{format_seconds(int(stamp))} {t[0]:.9f} {t[1]:.9f} {t[2]:.9f} "
                f"{q[1]:.9f} {q[2]:.9f} {q[3]:.9f} {q[0]:.9f}"
            )
        (staging / TRAJECTORY).write_text("\n".join(rows) + "\n")
        fx, fy, cx, cy = (float(v) for v in args.intrinsics)
        (staging / "recording.yaml").write_text(
            "# data=tum_rgbd keys of this recording (python -m m4depthu.data.to_tum_layout)\n"
            f"intrinsics: [{fx:g}, {fy:g}, {cx:g}, {cy:g}]\ndepth_scale: {float(args.out_depth_scale):g}\n"
            "camera_axes: opencv\n"
        )
        if out.exists():
            out.rmdir()
        staging.rename(out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return out


def parser() -> argparse.ArgumentParser:
    """The command line (module docstring)."""
    p = argparse.ArgumentParser(
        prog="python -m m4depthu.data.to_tum_layout",
        description="Convert images + depth maps + a pose file into the TUM RGB-D layout of data=tum_rgbd "
        "(docs/data.md, 'Your own recording'). argparse, as the other file converters: only paths, nothing to compose.",
    )
    p.add_argument("--images", required=True, help="folder of colour images (name order)")
    p.add_argument("--image-glob", default=None, help="pattern of the images in --images (default: *.png, *.jpg)")
    p.add_argument("--depth", required=True, help="folder of depth maps, one per image in name order")
    p.add_argument("--depth-glob", default=None, help="pattern of the depth maps (default: *.png, *.npy)")
    p.add_argument("--depth-scale", type=float, default=TUM_DEPTH_SCALE, help="depth PNG units per metre (input)")
    p.add_argument(
        "--invalid-depth-value",
        type=int,
        default=None,
        help="a raw depth PNG value meaning no measurement besides 0 (7-Scenes: 65535)",
    )
    p.add_argument("--out-depth-scale", type=float, default=TUM_DEPTH_SCALE, help="depth PNG units per metre written")
    p.add_argument("--poses", required=True, help="pose file, or a folder of per-frame 4x4 text files (matrices)")
    p.add_argument("--pose-format", required=True, choices=ALL_POSE_FORMATS)
    p.add_argument("--pose-glob", default=None, help="pattern of the per-frame pose files (--poses a folder)")
    p.add_argument("--pose-columns", nargs="*", default=None, help="csv: field=column pairs, e.g. t=time x=px ...")
    p.add_argument("--pose-time-unit", default="s", choices=list(TIME_UNITS), help="csv: unit of the stamps")
    p.add_argument(
        "--camera-from-body", default=None, type=_matrix_arg, help="16 numbers row-major, or tx ty tz qx qy qz qw"
    )
    p.add_argument("--body-from-camera", default=None, type=_matrix_arg, help="the inverse (EuRoC's T_BS)")
    p.add_argument("--camera-axes", default="opencv", choices=sorted(CAMERA_AXES))
    p.add_argument(
        "--orthonormalize",
        action="store_true",
        help=f"replace each rotation by the nearest one (deviations up to {ORTHONORMALIZE_TOLERANCE}; others refused)",
    )
    p.add_argument(
        "--image-stamps", default="name", choices=("name", "order"), help="frame stamps from file names, or i/fps"
    )
    p.add_argument("--stamp-unit", default="s", choices=list(TIME_UNITS), help="unit of the stamps in the image names")
    p.add_argument("--fps", type=float, default=30.0, help="--image-stamps order: frames per second")
    p.add_argument("--intrinsics", required=True, type=float, nargs=4, metavar=("FX", "FY", "CX", "CY"))
    p.add_argument("--out", required=True, help="a new or empty folder")
    return p


def _matrix_arg(text: str) -> list[float]:
    try:
        return [float(v) for v in text.replace(",", " ").split()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected numbers") from None


def main(argv: Sequence[str] | None = None) -> int:
    """Convert, printing one error line (exit status 2) for what cannot be mapped."""
    arguments = parser()
    args = arguments.parse_args(argv)
    try:
        out = convert(args)
    except (ConversionError, DecodeError, FileNotFoundError) as error:
        print(f"{arguments.prog}: error: {' '.join(str(error).split())}", file=sys.stderr)
        return USER_ERROR_STATUS
    fx, fy, cx, cy = args.intrinsics
    print(
        f"wrote {out}; evaluate with: python eval.py data=tum_rgbd data.root={out} "
        f"data.intrinsics=[{fx:g},{fy:g},{cx:g},{cy:g}] data.depth_scale={float(args.out_depth_scale):g} "
        "ckpt_path=<checkpoint>"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
