"""Camera motion and motion parallax of the synthetic drone flights compared with real Mid-Air.

Usage::

    python bench/studies/motion_statistics.py [--out bench/studies/results/motion_statistics.json]
        [--seed 0] [--climates sunny fall] [--trajectories-per-climate 9] [--duration-s 10]
        [--speed-mps LO HI] [--agl-m LO HI] [--clearance-radius-m R] [--heading-rate-rps W]
        [--yaw-offset-deg D]    # make_flight options; default: the generator's own
        [--render-every 10] [--render-resolution 128] [--synthetic-resolution 128]
        [--midair-resolution 384] [--midair-depth-m 30] [--grid 16] [--levels 3 6]
        [--min-parallax-px 0.5]

Prints the machine, the date and a markdown table (``median [p10, p90]`` of each quantity);
``--out`` also writes everything as JSON. Runs in well under a minute on one CPU core.

Data:
    * Mid-Air: the shipped split CSVs ``midair/{train_data,test_data}`` (one row = motion between
      consecutive used frames, 4 camera frames at 25 Hz = 0.16 s; rotation current -> previous
      camera, translation = current camera centre in the previous camera frame, metres, camera
      axes x right, y down, z forward). The climates of a Mid-Air set share their flights, so
      identical pose tables are counted once. There is no Mid-Air depth here: its depth is
      mostly 5-200 m and the parallax uses one assumed depth, ``--midair-depth-m`` (default 30).
    * Synthetic: the flights of ``m4depthu.data.synthetic`` (trajectory numbers from each
      climate's ``first_traj``), built by ``trajectory_scene`` with any ``make_flight``
      options given on the command line (speed, height above ground, clearance, turn rate, yaw
      offset), and converted to split rows by ``camera_motion``. Depth comes from rendering the current frame
      of every ``--render-every``-th row; sky pixels (``SKY_DEPTH_M``) are excluded from the depth
      and parallax statistics and counted in the sky fraction.

Parallax (``m4depthu.geometry.depth_to_parallax``): the displacement, in pixels of the training
resolution, of a pixel between the current and the previous frame after derotation. It is exactly
proportional to the focal length, so it is computed on a ``--grid`` x ``--grid`` grid of rays (or
the render's own grid) spanning the 90 deg field of view and scaled to the training resolution
(synthetic 128 -> f = 64, Mid-Air 384 -> f = 192). At decoder level l the network works at
f / 2**l (``m4depthu.geometry.level_intrinsics``: level 1 = half resolution, level 6 = 1/64), so
the parallax there is the full-resolution parallax divided by 2**l.
"""

from __future__ import annotations

import argparse
import sys
import json
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/: bench_common and the maintained benches
import bench_common as bc
from m4depthu.data.csv_split import read_split
from m4depthu.data.midair_splits import camera_motion
from m4depthu.data.synthetic import CLIMATES, SKY_DEPTH_M, render
from m4depthu.data.synthetic.generate import trajectory_scene
from m4depthu.data.synthetic.trajectory import GT_RATE_HZ
from m4depthu.geometry import depth_to_parallax

MIDAIR_SPLITS = ("midair/train_data", "midair/test_data")
GT_STEP = 16  # ground-truth samples (100 Hz) per split row: 4 camera frames at 25 Hz
CHUNK_ROWS = 2048  # rows per depth_to_parallax call (bounds the memory of the pixel maps)


def quantiles(values: np.ndarray) -> dict[str, float]:
    """Median, 10th and 90th percentiles."""
    p10, median, p90 = np.percentile(np.asarray(values, dtype=np.float64), [10, 50, 90])
    return {"median": float(median), "p10": float(p10), "p90": float(p90)}


def motion_statistics(rotation: np.ndarray, translation: np.ndarray) -> dict[str, dict[str, float]]:
    """Quantiles of the per-row translation norm, forward and lateral components and rotation angle."""
    angle = np.degrees(2.0 * np.arctan2(np.linalg.norm(rotation[:, 1:], axis=1), np.abs(rotation[:, 0])))
    return {
        "translation_norm_m": quantiles(np.linalg.norm(translation, axis=1)),
        "tz_m": quantiles(translation[:, 2]),
        "lateral_m": quantiles(np.hypot(translation[:, 0], translation[:, 1])),
        "rotation_deg": quantiles(angle),
    }


def parallax_px(depth: torch.Tensor, rotation: np.ndarray, translation: np.ndarray, train_size: int) -> np.ndarray:
    """Parallax (pixels at ``train_size``) of every pixel of ``depth`` (B, 1, G, G) metres.

    The G x G map spans the 90 deg field of view (f = cx = cy = G / 2); the result is scaled by
    ``train_size / G``, the exact ratio of the focal lengths.
    """
    size = depth.shape[-1]
    out = []
    for start in range(0, len(rotation), CHUNK_ROWS):
        stop = min(start + CHUNK_ROWS, len(rotation))
        intrinsics = torch.full((stop - start, 2), size / 2.0, dtype=torch.float64)
        rho = depth_to_parallax(depth[start:stop], torch.from_numpy(rotation[start:stop]),
                                torch.from_numpy(translation[start:stop]), intrinsics, intrinsics)
        out.append(rho.numpy())
    return np.concatenate(out) * (train_size / size)


def parallax_statistics(rho: np.ndarray, levels: list[int], min_px: float) -> dict[str, dict[str, float]]:
    """Quantiles of the parallax at full training resolution and at each decoder level, and the
    fraction of pixels whose parallax at that level is below ``min_px``."""
    stats = {"full": quantiles(rho)}
    for level in levels:
        at_level = rho / 2**level
        stats[f"level{level}"] = {**quantiles(at_level), "below_min_fraction": float(np.mean(at_level < min_px))}
    return stats


def midair_motion() -> tuple[np.ndarray, np.ndarray, int, int]:
    """Rows of the distinct Mid-Air flights: rotation (K, 4), translation (K, 3), flights, files."""
    columns = ["qw", "qx", "qy", "qz", "tx", "ty", "tz"]
    flights: dict[bytes, np.ndarray] = {}
    n_files = 0
    for split in MIDAIR_SPLITS:
        for trajectory in read_split(split):
            poses = trajectory.table[columns].to_numpy(dtype=np.float64)
            flights.setdefault(poses.tobytes(), poses)
            n_files += 1
    rows = np.concatenate(list(flights.values()))
    return rows[:, :4], rows[:, 4:], len(flights), n_files


def flight_options(args: argparse.Namespace) -> dict[str, object]:
    """``make_flight`` keyword arguments given on the command line (the generator's defaults otherwise)."""
    options = {"speed_mps": args.speed_mps, "agl_m": args.agl_m, "clearance_radius_m": args.clearance_radius_m,
               "heading_rate_rps": args.heading_rate_rps, "yaw_offset_deg": args.yaw_offset_deg}
    return {k: (tuple(v) if isinstance(v, list) else v) for k, v in options.items() if v is not None}


def synthetic_data(args: argparse.Namespace) -> dict[str, np.ndarray | int]:
    """Split rows of all synthetic flights and the rendered depth of a subsample of them."""
    n_gt = int(round(args.duration_s * GT_RATE_HZ))
    rotations, translations, depths, depth_rows = [], [], [], []
    offset = 0  # index of the flight's first row among all rows
    for climate in args.climates:
        for i in range(args.trajectories_per_climate):
            scene, flight = trajectory_scene(args.seed, CLIMATES[climate], CLIMATES[climate].first_traj + i, n_gt,
                                             **flight_options(args))
            rotation, translation = camera_motion(flight.attitude, flight.position)
            for k in range(0, len(rotation), args.render_every):
                g = GT_STEP * (k + 1)  # the current frame of row k
                depths.append(render(scene, flight.position[g], flight.attitude[g], args.render_resolution)[1])
                depth_rows.append(offset + k)
            rotations.append(rotation)
            translations.append(translation)
            offset += len(rotation)
    return {"rotation": np.concatenate(rotations), "translation": np.concatenate(translations),
            "depth": np.stack(depths).astype(np.float64), "depth_rows": np.asarray(depth_rows),
            "flights": len(rotations)}


def fmt(q: dict[str, float]) -> str:
    """``median [p10, p90]`` with 3 significant digits."""
    return f"{q['median']:.3g} [{q['p10']:.3g}, {q['p90']:.3g}]"


def fmt_level(q: dict[str, float], min_px: float) -> str:
    return f"{fmt(q)}; {100 * q['below_min_fraction']:.0f} % < {min_px:g} px"


def markdown_table(results: dict[str, dict], args: argparse.Namespace) -> str:
    """One row per quantity, one column per dataset."""
    names = list(results)
    na = "n/a"
    rows: list[tuple[str, list[str]]] = [
        ("rows (distinct flights)", [f"{r['rows']} ({r['flights']})" for r in results.values()]),
        ("translation norm per row (m)", [fmt(r["motion"]["translation_norm_m"]) for r in results.values()]),
        ("forward tz per row (m)", [fmt(r["motion"]["tz_m"]) for r in results.values()]),
        ("lateral sqrt(tx²+ty²) per row (m)", [fmt(r["motion"]["lateral_m"]) for r in results.values()]),
        ("rotation angle per row (deg)", [fmt(r["motion"]["rotation_deg"]) for r in results.values()]),
        ("depth, non-sky (m)", [fmt(r["depth_m"]) if "depth_m" in r else
                                f"{r['assumed_depth_m']:g} assumed (no depth here; typically 5-200)"
                                for r in results.values()]),
        ("sky fraction of pixels", [f"{r['sky_fraction']:.3f}" if "sky_fraction" in r else na
                                    for r in results.values()]),
        ("training resolution (f, px)", [f"{r['train_size']} ({r['train_size'] / 2:g})" for r in results.values()]),
    ]
    for key, label in (("parallax_at_median_depth", "parallax at median depth"),
                       ("parallax_rendered_depth", "parallax with rendered depth")):
        rows.append((f"{label} (px)", [fmt(r[key]["full"]) if key in r else na for r in results.values()]))
        for level in args.levels:
            rows.append((f"{label}, level {level} (/{2**level}) (px)",
                         [fmt_level(r[key][f"level{level}"], args.min_parallax_px) if key in r else na
                          for r in results.values()]))
    lines = ["| quantity (median [p10, p90]) | " + " | ".join(names) + " |",
             "|---|" + "---|" * len(names)]
    lines += [f"| {label} | " + " | ".join(cells) + " |" for label, cells in rows]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=None, help="also write the results as JSON here")
    parser.add_argument("--seed", type=int, default=0, help="synthetic master seed")
    parser.add_argument("--climates", nargs="+", default=["sunny", "fall"], choices=sorted(CLIMATES))
    parser.add_argument("--trajectories-per-climate", type=int, default=9)
    parser.add_argument("--duration-s", type=float, default=10.0, help="synthetic flight duration (100 Hz gt)")
    parser.add_argument("--speed-mps", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                        help="make_flight horizontal speed range (m/s; default: the generator's)")
    parser.add_argument("--agl-m", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                        help="make_flight height above the local ground maximum (m)")
    parser.add_argument("--clearance-radius-m", type=float, default=None, help="make_flight clearance radius (m)")
    parser.add_argument("--heading-rate-rps", type=float, default=None, help="make_flight largest turn rate (rad/s)")
    parser.add_argument("--yaw-offset-deg", type=float, default=None, help="make_flight largest camera yaw offset (deg)")
    parser.add_argument("--render-every", type=int, default=10, help="render the current frame of every n-th row")
    parser.add_argument("--render-resolution", type=int, default=128, help="side of the rendered depth maps")
    parser.add_argument("--synthetic-resolution", type=int, default=128, help="synthetic training resolution")
    parser.add_argument("--midair-resolution", type=int, default=384, help="Mid-Air training resolution")
    parser.add_argument("--midair-depth-m", type=float, default=30.0, help="assumed median Mid-Air depth (m)")
    parser.add_argument("--grid", type=int, default=16, help="rays per side for the parallax at one depth")
    parser.add_argument("--levels", type=int, nargs="+", default=[3, 6], help="decoder levels (f / 2**level)")
    parser.add_argument("--min-parallax-px", type=float, default=0.5,
                        help="report the fraction of pixels below this parallax at each level")
    args = parser.parse_args()

    machine = bc.machine_info()
    results: dict[str, dict] = {}

    rotation, translation, n_flights, n_files = midair_motion()
    flat = torch.full((len(rotation), 1, args.grid, args.grid), args.midair_depth_m, dtype=torch.float64)
    results["Mid-Air (real)"] = {
        "rows": len(rotation), "flights": n_flights, "split_files": n_files,
        "train_size": args.midair_resolution, "assumed_depth_m": args.midair_depth_m,
        "motion": motion_statistics(rotation, translation),
        "parallax_at_median_depth": parallax_statistics(
            parallax_px(flat, rotation, translation, args.midair_resolution), args.levels, args.min_parallax_px),
    }

    syn = synthetic_data(args)
    depth = syn["depth"]
    valid = depth < SKY_DEPTH_M
    median_depth = float(np.median(depth[valid]))
    flat = torch.full((len(syn["rotation"]), 1, args.grid, args.grid), median_depth, dtype=torch.float64)
    rows = syn["depth_rows"]
    rendered = parallax_px(torch.from_numpy(depth[:, None]), syn["rotation"][rows], syn["translation"][rows],
                           args.synthetic_resolution)[:, 0]
    results[f"synthetic (seed {args.seed}, {'+'.join(args.climates)})"] = {
        "rows": len(syn["rotation"]), "flights": syn["flights"], "rendered_frames": len(depth),
        "train_size": args.synthetic_resolution,
        "motion": motion_statistics(syn["rotation"], syn["translation"]),
        "depth_m": quantiles(depth[valid]), "sky_fraction": float(1.0 - valid.mean()),
        "parallax_at_median_depth": parallax_statistics(
            parallax_px(flat, syn["rotation"], syn["translation"], args.synthetic_resolution),
            args.levels, args.min_parallax_px),
        "parallax_rendered_depth": parallax_statistics(rendered[valid], args.levels, args.min_parallax_px),
    }

    table = markdown_table(results, args)
    notes = [
        f"One row = {GT_STEP / GT_RATE_HZ:.2f} s (4 camera frames at 25 Hz). Mid-Air: shipped splits "
        f"{', '.join(MIDAIR_SPLITS)}, {n_files} files = {n_flights} distinct flights (climates share flights).",
        f"Mid-Air has no depth here: parallax at an assumed depth of {args.midair_depth_m:g} m "
        "(Mid-Air depth is mostly 5-200 m; parallax scales about as 1/depth).",
        f"Synthetic depth: {len(depth)} frames rendered at {args.render_resolution}x{args.render_resolution} "
        f"(every {args.render_every}th row); median non-sky depth {median_depth:.3g} m used for the "
        "median-depth parallax.",
        "Parallax in pixels of the training resolution; level l divides it by 2**l "
        "(m4depthu.geometry.level_intrinsics: level 1 = 1/2, level 6 = 1/64).",
    ]
    print(f"machine: {bc.describe_cpu(machine)} ({machine['cpus_visible']} CPUs visible); date: {machine['date_utc']}")
    print("\n".join(f"- {n}" for n in notes))
    print()
    print(table)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        payload = {"machine": machine, "config": {k: (str(v) if isinstance(v, Path) else v)
                                                    for k, v in vars(args).items()},
                   "synthetic_median_depth_m": median_depth, "notes": notes, "results": results,
                   "table_markdown": table}
        args.out.write_text(json.dumps(payload, indent=2) + "\n")
        print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
