"""Generate a synthetic dataset in Mid-Air's on-disk layout (cached, deterministic, resumable-safe).

Runs that start together on an empty cache generate it once: the generation holds an exclusive
lock (``flock``) on ``.<root name>.lock`` beside the dataset root; a second run waits for it, then
finds the completed set and returns.
"""

from __future__ import annotations

import contextlib
import json
import logging
import multiprocessing
import os
import shutil
import threading
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, Sequence

try:
    import fcntl
except ImportError:  # not POSIX: no lock between processes
    fcntl = None  # type: ignore[assignment]

import numpy as np

from m4depthu import result_files

from .climate import CLIMATES, Climate
from .objects import place_objects
from .render import render
from .scene import Scene, make_textures
from .terrain import make_terrain
from .trajectory import GT_PER_FRAME, GT_RATE_HZ, Flight, make_flight
from .writer import write_disparity_png, write_jpeg, write_sensor_records

log = logging.getLogger(__name__)

GENERATOR_VERSION = 2  # 2: Mid-Air-like motion (faster, fewer turns per row)
MARKER_NAME = "synthetic_midair_complete.json"
IN_PROGRESS_NAME = "synthetic_midair_in_progress.json"


_HELD: dict[Path, int] = {}  # lock file -> nesting depth in this process (flock is per open file)
_HELD_GUARD = threading.RLock()


def lock_path(root: str | Path) -> Path:
    """The lock file of the dataset at ``root``: ``.<name>.lock`` in its parent folder (the cache)."""
    root = Path(root).absolute()
    return root.parent / f".{root.name}.lock"


@contextlib.contextmanager
def generation_lock(root: str | Path) -> Iterator[None]:
    """Hold the exclusive lock of the dataset at ``root`` (waiting for another process that holds
    it); re-entrant within a process."""
    path = lock_path(root)
    with _HELD_GUARD:
        if _HELD.get(path):
            _HELD[path] += 1
            try:
                yield
            finally:
                _HELD[path] -= 1
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        handle = open(path, "a+b")  # noqa: SIM115 - held for the block
        try:
            if fcntl is not None:
                fcntl.flock(handle.fileno(), fcntl.LOCK_EX)
            _HELD[path] = 1
            try:
                yield
            finally:
                del _HELD[path]
        finally:
            handle.close()  # releases the flock


def trajectory_scene(
    seed: int, climate: Climate, number: int, n_gt: int, **flight_options: Any
) -> tuple[Scene, Flight]:
    """Scene and flight of trajectory ``number`` (e.g. 4002) — a pure function of its arguments.

    ``flight_options`` are keyword arguments of :func:`make_flight` (benches compare motions with
    them; the generated dataset uses the defaults).
    """
    rng = np.random.default_rng(np.random.SeedSequence([seed, number]))
    terrain = make_terrain(rng)
    flight = make_flight(rng, terrain, n_gt, **flight_options)
    objects = place_objects(
        rng,
        terrain,
        flight.position[::10, :2],
        foliage_palette=climate.foliage_palette,
        wall_palette=climate.wall_palette,
    )
    return Scene(terrain, objects, climate, *make_textures(rng)), flight


def frame_indices(n_gt: int, frame_stride: int) -> np.ndarray:
    """Camera frames written: 0, stride, ... below ``n_gt / 4`` (frame n <-> gt sample 4n)."""
    return np.arange(0, n_gt // GT_PER_FRAME, frame_stride)


def _render_trajectory(args: tuple) -> tuple[str, np.ndarray, np.ndarray]:
    root, seed, climate_name, number, n_gt, resolution, frame_stride = args
    import cv2

    cv2.setNumThreads(1)
    climate = CLIMATES[climate_name]
    scene, flight = trajectory_scene(seed, climate, number, n_gt)
    base = Path(root) / climate.set_name / climate.name
    name = f"trajectory_{number:04d}"
    for n in frame_indices(n_gt, frame_stride):
        g = n * GT_PER_FRAME
        rgb, depth = render(scene, flight.position[g], flight.attitude[g], resolution)
        write_jpeg(base / "color_left" / name / f"{n:06d}.JPEG", rgb)
        write_disparity_png(base / "stereo_disparity" / name / f"{n:06d}.PNG", depth)
    return name, flight.attitude, flight.position


def generate_synthetic_midair(
    root: Path,
    *,
    seed: int = 0,
    resolution: int = 256,
    trajectories_per_climate: int = 4,
    duration_s: float = 10.0,
    climates: Sequence[str] = ("sunny", "fall"),
    frame_stride: int = 4,
    workers: int | None = None,
    overwrite: bool = False,
) -> Path:
    """Create (once) a synthetic Mid-Air-format dataset under ``root`` and return ``root``.

    Layout: ``root/<Kite_training|PLE_training>/<climate>/{color_left,stereo_disparity}/
    trajectory_NNNN/FFFFFF.{JPEG,PNG}`` and ``root/.../<climate>/sensor_records.hdf5``;
    trajectories of a climate are numbered from Mid-Air's first number (sunny 0000, fall 4000, ...).

    Args:
        root: dataset root (the ``midair`` root of the loader); created if needed.
        seed: master seed; everything is a deterministic function of the arguments.
        resolution: image side in pixels (square, 90 deg FOV, fx = fy = cx = cy = resolution / 2).
        trajectories_per_climate: flights per climate.
        duration_s: flight duration in seconds (ground truth at 100 Hz: N = round(100 * duration_s)).
        climates: names from ``CLIMATES`` (sunny, sunset, foggy, cloudy, fall, spring, winter).
        frame_stride: write every ``frame_stride``-th 25 Hz camera frame; 4 (default) writes exactly
            the frames the Mid-Air split generator (FRAME_SKIP = 4) refers to, 1 writes all frames.
        workers: processes rendering trajectories in parallel (default: min(2, CPU count)).
        overwrite: regenerate even if a completed dataset with the same parameters exists; also
            allows writing into a folder that already holds Mid-Air-like data not made by us.

    Returns:
        ``root``. The marker ``root/synthetic_midair_complete.json`` (written last) holds the
        parameters; a call with the same parameters returns immediately.
    """
    root = Path(root)
    n_gt = int(round(duration_s * GT_RATE_HZ))
    if n_gt < 32:
        raise ValueError("duration_s must give at least one split row (>= 0.32 s)")
    unknown = [c for c in climates if c not in CLIMATES]
    if unknown:
        raise ValueError(f"unknown climates {unknown}; choose from {sorted(CLIMATES)}")
    params = {
        "generator_version": GENERATOR_VERSION,
        "seed": seed,
        "resolution": resolution,
        "trajectories_per_climate": trajectories_per_climate,
        "n_gt": n_gt,
        "climates": list(climates),
        "frame_stride": frame_stride,
    }
    with generation_lock(root):  # a run started beside this one waits, then finds the set complete
        return _generate(
            root, params, overwrite, climates, workers, seed, n_gt, resolution, trajectories_per_climate, frame_stride
        )


def _generate(
    root: Path,
    params: dict[str, Any],
    overwrite: bool,
    climates: Sequence[str],
    workers: int | None,
    seed: int,
    n_gt: int,
    resolution: int,
    trajectories_per_climate: int,
    frame_stride: int,
) -> Path:
    """The body of :func:`generate_synthetic_midair`, under its lock."""
    marker = root / MARKER_NAME
    in_progress = root / IN_PROGRESS_NAME
    if not overwrite and marker.exists():
        try:
            if json.loads(marker.read_text()) == params:
                return root
        except (OSError, json.JSONDecodeError):
            pass
    ours = marker.exists() or in_progress.exists()
    foreign = [root / s for s in ("Kite_training", "PLE_training", "Kite_test", "PLE_test") if (root / s).exists()]
    if foreign and not ours and not overwrite:
        raise FileExistsError(
            f"{root} holds Mid-Air folders not generated by this generator; pass overwrite=True or choose another root"
        )

    root.mkdir(parents=True, exist_ok=True)
    marker.unlink(missing_ok=True)
    in_progress.write_text(json.dumps(params))
    for c in CLIMATES.values():  # remove any earlier (possibly partial or differently sized) output
        shutil.rmtree(root / c.set_name / c.name, ignore_errors=True)

    jobs = [
        (str(root), seed, name, CLIMATES[name].first_traj + i, n_gt, resolution, frame_stride)
        for name in climates
        for i in range(trajectories_per_climate)
    ]
    workers = min(2, os.cpu_count() or 1) if workers is None else workers
    # Said before the half minute of silence a first run would otherwise show.
    log.info(
        "Generating the synthetic Mid-Air-format set once: %d flights at %dx%d into %s (%d worker%s)",
        len(jobs),
        resolution,
        resolution,
        root,
        min(workers, len(jobs)),
        "" if workers == 1 else "s",
    )
    if workers > 1 and len(jobs) > 1:
        ctx = multiprocessing.get_context("spawn")  # no fork of a parent that may hold torch threads
        with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=ctx) as pool:
            results = list(pool.map(_render_trajectory, jobs))
    else:
        results = [_render_trajectory(j) for j in jobs]

    for name in climates:
        c = CLIMATES[name]
        recs = {traj: (att, pos) for (traj, att, pos), job in zip(results, jobs) if job[2] == name}
        write_sensor_records(root / c.set_name / c.name / "sensor_records.hdf5", recs)
    result_files.write_text(marker, json.dumps(params))
    in_progress.unlink(missing_ok=True)
    return root
