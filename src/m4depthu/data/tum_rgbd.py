"""``data=tum_rgbd``: a user's own recordings in the TUM RGB-D layout (docs/data.md, "Your own recording").

``data.root`` is one recording or a folder of recordings (:mod:`m4depthu.data.tum_recording`).
The split names ``train`` / ``val`` / ``test`` are the parts of each recording cut in time by
``data.split_fractions`` (or, with several recordings, the recordings named by
``data.train_recordings`` / ``val_recordings`` / ``test_recordings``), spaced by ``data.frame_stride``
or ``data.min_baseline`` (:mod:`m4depthu.data.recording_parts`). Depth: 16-bit PNG divided by
``data.depth_scale`` (units per metre: TUM's 5000) or ``.npy`` metres; 0 = no measurement. Frames
of any size are fitted to ``data.image_size`` (:mod:`m4depthu.data.frame_fit`).
"""

from __future__ import annotations

from collections.abc import Collection
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pandas as pd

from m4depthu.data.base import AugmentationFlags, FrameSource, SourceOptionError
from m4depthu.data.csv_split import SplitError, Trajectory
from m4depthu.data.decode import DecodeError, check_same_size, read_color, read_depth_map
from m4depthu.data.frame_fit import FrameFit
from m4depthu.data.recording_parts import STAGES, cut_in_time, part_trajectories
from m4depthu.data.registry import register_source
from m4depthu.data.tum_recording import (
    DEFAULT_MAX_DIFFERENCE,
    DEPTH_LIST,
    RGB_LIST,
    TRAJECTORY,
    TUM_DEPTH_SCALE,
    Recording,
    associate_recording,
    recording_folders,
)
from m4depthu.poses.rigid import CAMERA_AXES, relative_motions

LISTS: tuple[str, ...] = (RGB_LIST, DEPTH_LIST, TRAJECTORY)


@register_source("tum_rgbd")
class TumRgbdSource(FrameSource):
    """Recordings in the TUM RGB-D layout (module docstring); ``split`` is ``train``, ``val`` or ``test``."""

    depth_is_sparse = False  # an RGB-D camera's dense map (holes are 0 and never scored)
    ause_frame_stride = 1  # a recording's parts are short: every frame feeds the AuSE
    augmentations = AugmentationFlags(horizontal_flip=True, color=True)
    download_hint = (
        "data.root is a recording in the TUM RGB-D layout (rgb.txt, depth.txt, groundtruth.txt, rgb/, depth/) "
        "or a folder of them; python -m m4depthu.data.to_tum_layout converts other recordings "
        "(docs/data.md, 'Your own recording')"
    )
    default_size = (128, 192)
    reads_split_csvs = False
    short_trajectory_hint = (
        "give that part a larger share (data.split_fractions) or keep more of its frames "
        "(a smaller data.min_baseline or data.frame_stride)"
    )
    options: ClassVar[dict[str, Any]] = {
        "intrinsics": None,
        "depth_scale": TUM_DEPTH_SCALE,
        "camera_axes": "opencv",
        "max_difference": DEFAULT_MAX_DIFFERENCE,
        "max_pose_delay": 0.05,
        "split_fractions": [0.7, 0.1, 0.2],
        "train_recordings": None,
        "val_recordings": None,
        "test_recordings": None,
        "frame_stride": None,
        "min_baseline": 0.0,
        "train_offsets": 1,
    }
    _recordings: ClassVar[dict[tuple, Recording]] = {}

    # ------------------------------------------------------------------------------ options
    def _intrinsics(self) -> tuple[float, float, float, float]:
        value = self.option_values["intrinsics"]
        try:
            numbers = tuple(float(v) for v in value)
        except (TypeError, ValueError):
            numbers = ()
        if len(numbers) != 4 or not all(np.isfinite(numbers)) or min(numbers[:2]) <= 0:
            raise SourceOptionError(
                f"data.intrinsics={value!r}: expected [fx, fy, cx, cy] in pixels of the stored images, "
                "fx and fy > 0 (TUM RGB-D freiburg1: [517.3, 516.5, 318.6, 255.3])"
            )
        return numbers  # type: ignore[return-value]

    def _check_options(self) -> None:
        options = self.option_values
        scale = options["depth_scale"]
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not np.isfinite(scale) or scale <= 0:
            raise SourceOptionError(f"data.depth_scale={scale!r}: expected the depth PNG's units per metre (> 0)")
        if options["camera_axes"] not in CAMERA_AXES:
            raise SourceOptionError(
                f"data.camera_axes={options['camera_axes']!r}: expected one of {sorted(CAMERA_AXES)}"
            )
        self.intrinsics = self._intrinsics()

    def _recording(self, folder: Path) -> Recording:
        options = self.option_values
        # the lists' modification times too: an edited recording is read again, not taken from the cache
        stamps = tuple((folder / name).stat().st_mtime_ns if (folder / name).exists() else 0 for name in LISTS)
        key = (
            str(folder.resolve()),
            stamps,
            options["max_difference"],
            options["max_pose_delay"],
            options["camera_axes"],
        )
        if key not in self._recordings:
            recording = associate_recording(
                folder,
                max_difference=float(options["max_difference"]),
                max_pose_delay=float(options["max_pose_delay"]),
                camera_axes=str(options["camera_axes"]),
            )
            print(recording.summary())
            self._recordings[key] = recording
        return self._recordings[key]

    def _parts(self, stage: str) -> list[tuple[Recording, range]]:
        """(recording, frame range) of each piece of ``stage``."""
        folders = recording_folders(self.root)
        named = {s: self.option_values[f"{s}_recordings"] for s in STAGES}
        if all(v is None for v in named.values()):
            return [
                (recording, cut_in_time(len(recording), self.option_values["split_fractions"])[stage])
                for recording in (self._recording(f) for f in folders)
            ]
        by_name = {f.name: f for f in folders}
        seen: dict[str, str] = {}
        for part, names in named.items():
            for name in names or []:
                if str(name) not in by_name:
                    raise SplitError(
                        f"data.{part}_recordings names {name!r}, not a recording under {self.root} "
                        f"(recordings: {sorted(by_name)})"
                    )
                if str(name) in seen:
                    raise SplitError(
                        f"recording {name!r} is in both data.{seen[str(name)]}_recordings and data.{part}_recordings: "
                        "a recording trains, validates or tests, not two of these"
                    )
                seen[str(name)] = part
        recordings = [self._recording(by_name[str(n)]) for n in named[stage] or []]
        return [(r, range(len(r))) for r in recordings]

    # ------------------------------------------------------------------------------ FrameSource
    def read_trajectories(
        self, split: str | Path, include: Collection[str] | None, exclude: Collection[str] | None
    ) -> list[Trajectory]:
        stage = str(split)
        if stage not in STAGES:
            raise SplitError(
                f"data.kind=tum_rgbd: split {stage!r} is not a part of a recording; the splits are {list(STAGES)} "
                "(data.train_split=train, data.val_split=val, data.test_split=test)"
            )
        self._check_options()
        options = self.option_values
        trajectories: list[Trajectory] = []
        for recording, frames in self._parts(stage):
            pieces = part_trajectories(
                recording.poses,
                frames,
                stage,
                options["frame_stride"],
                float(options["min_baseline"]),
                int(options["train_offsets"]),
            )
            for offset, rows in enumerate(pieces):
                if not rows:
                    continue
                trajectories.append(self._table(recording, rows, stage, offset))
        if not trajectories:
            fractions = options["split_fractions"]
            raise SplitError(
                f"data.kind=tum_rgbd: the {stage} part of {self.root} has no frame "
                f"(data.split_fractions={list(fractions)}"
                f"{'' if options[f'{stage}_recordings'] is None else ', ' + stage + '_recordings'}); "
                f"give it a share, or set data.{stage}_split=null where the run needs no {stage} part"
            )
        return trajectories

    def _table(self, recording: Recording, rows: list[int], stage: str, offset: int) -> Trajectory:
        folder = recording.folder.resolve()  # absolute: the table's paths do not depend on data.root
        motions = relative_motions(recording.poses[rows])
        table = pd.DataFrame(
            {
                "id": np.arange(len(rows), dtype=np.int64),
                "camera_l": [str(folder / recording.rgb[i]) for i in rows],
                "depth": [str(folder / recording.depth[i]) for i in rows],
                "stamp": recording.stamps_ns[rows],
                "qw": motions.rotation[:, 0],
                "qx": motions.rotation[:, 1],
                "qy": motions.rotation[:, 2],
                "qz": motions.rotation[:, 3],
                "tx": motions.translation[:, 0],
                "ty": motions.translation[:, 1],
                "tz": motions.translation[:, 2],
            }
        )
        name = f"{stage}" + (f"+{offset}" if offset else "")
        return Trajectory(csv_path=recording.folder / f"rgb.txt@{name}", table=table)

    def _fit(self, image: np.ndarray, path: Path) -> FrameFit:
        stored = tuple(image.shape[:2])
        fit = self.__dict__.get("_frame_fit")
        if fit is None:
            fit = self._frame_fit = FrameFit(stored, self.size)  # type: ignore[arg-type]
        elif fit.stored != stored:
            raise DecodeError(
                f"{path} is {stored[1]}x{stored[0]} (WxH), the recording's first frame "
                f"{fit.stored[1]}x{fit.stored[0]}: "
                "data.intrinsics are those of one image size"
            )
        return fit

    def load_frame(self, trajectory: int, row: int, *, evaluation: bool = False) -> tuple[np.ndarray, np.ndarray]:
        table = self.trajectories[trajectory].table
        image_path, depth_path = self.path(table["camera_l"].iloc[row]), self.path(table["depth"].iloc[row])
        image = read_color(image_path)
        depth = read_depth_map(depth_path, float(self.option_values["depth_scale"]))
        check_same_size(image, image_path, depth, depth_path)
        fit = self._fit(image, image_path)
        return fit.image(image), fit.depth(depth)

    def camera(self, trajectory: int, row: int) -> tuple[np.ndarray, np.ndarray]:
        fit = self.__dict__.get("_frame_fit")
        if fit is None:
            self.load_frame(trajectory, row)
            fit = self._frame_fit
        return fit.intrinsics(self.intrinsics)
