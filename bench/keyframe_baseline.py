"""AbsRel and AuSE against the keyframe baseline (``predict.py min_baseline=``) on synthetic flights at 25 Hz.

Usage: python bench/keyframe_baseline.py --ckpt <checkpoint> [--name keyframe_baseline]
       [--baselines 0,0.25,...] [--trajectories 1,4,4001,4004] [--resolution 128]
       # -> results/<name>--<machine>.json

The synthetic set's validation flights (conf/data/synthetic.yaml: traj_0001, traj_0004 of the
sunny and fall climates; never the test flights) are rendered at the camera's full 25 Hz (the
training set keeps every 4th frame: about 1.5 m apart), at the set's resolution. For each
baseline, the frames predict.py would estimate (m4depthu.poses.keyframes.select_keyframes on
the camera centres) are fed to the Predictor, and every estimated frame (all but each flight's
first) is scored with the test protocol (valid gt in (0.001, 80) m, both clipped to it):
pixel-pooled AbsRel and the paper's pooled AuSE of AbsRel (relative uncertainty for a relative
network, depth uncertainty for a probabilistic one). Rendered frames are cached in --cache.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import bench_common as bc
import numpy as np
import torch

from m4depthu.data.synthetic.climate import CLIMATES
from m4depthu.data.synthetic.generate import trajectory_scene
from m4depthu.data.synthetic.render import render
from m4depthu.data.synthetic.trajectory import GT_PER_FRAME
from m4depthu.inference import Predictor
from m4depthu.metrics import SparsificationAuSE
from m4depthu.poses.keyframes import select_keyframes
from m4depthu.poses.rigid import make_pose, quaternion_to_matrix, to_opencv_camera

MIN_DEPTH, MAX_DEPTH = 0.001, 80.0


def climate_of(number: int):
    """The climate whose trajectories start at the thousand of ``number`` (0: sunny, 4000: fall)."""
    return next(c for c in CLIMATES.values() if c.first_traj == number // 1000 * 1000)


def flight_frames(number: int, seed: int, n_gt: int, resolution: int, cache: Path):
    """RGB (N, R, R, 3) uint8, z-depth (N, R, R) float32 and world-from-camera (N, 4, 4) (OpenCV
    axes) of every 25 Hz camera frame of trajectory ``number``."""
    path = cache / f"traj{number:04d}_seed{seed}_gt{n_gt}_r{resolution}.npz"
    if path.exists():
        data = np.load(path)
        return data["rgb"], data["depth"], data["pose"]
    scene, flight = trajectory_scene(seed, climate_of(number), number, n_gt)
    samples = np.arange(0, n_gt // GT_PER_FRAME) * GT_PER_FRAME
    rgb, depth = zip(*(render(scene, flight.position[g], flight.attitude[g], resolution) for g in samples))
    body = make_pose(
        quaternion_to_matrix(flight.attitude[samples]), flight.position[samples]
    )  # NED body, camera along x
    pose = to_opencv_camera(body, "ned")
    cache.mkdir(parents=True, exist_ok=True)
    np.savez(path, rgb=np.stack(rgb), depth=np.stack(depth), pose=pose)
    return np.stack(rgb), np.stack(depth), pose


def score(predictor: Predictor, rgb, depth, pose, keep, focal: float, ause: SparsificationAuSE, sums: dict) -> None:
    """Feed the kept frames to the predictor (a fresh trajectory) and pool their errors."""
    predictor.reset()
    k = (focal, focal, rgb.shape[2] / 2.0, rgb.shape[1] / 2.0)
    for i in np.flatnonzero(keep):
        result = predictor.step(rgb[i], k, pose=pose[i])
        if not result.valid:
            continue
        gt = depth[i].astype(np.float64)
        valid = (gt > MIN_DEPTH) & (gt < MAX_DEPTH)
        e = np.clip(result.depth.astype(np.float64), MIN_DEPTH, MAX_DEPTH)
        g = np.clip(gt, MIN_DEPTH, MAX_DEPTH)
        sums["abs_rel"] += float((np.abs(e - g) / g)[valid].sum())
        sums["pixels"] += int(valid.sum())
        sums["frames"] += 1
        u = result.rel_uncertainty if predictor.uncertainty_mode == "relative" else result.uncertainty
        as_tensor = lambda a: torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))[None, None]  # noqa: E731
        ause.update(as_tensor(e), as_tensor(g), as_tensor(u), torch.from_numpy(valid)[None, None])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ckpt", required=True)
    ap.add_argument("--name", default="keyframe_baseline", help="suite name of the result file")
    ap.add_argument("--baselines", default="0,0.25,0.5,0.75,1.0,1.25,1.5,2.0,3.0")
    ap.add_argument("--trajectories", default="1,4,4001,4004", help="validation flights (conf/data/synthetic.yaml)")
    ap.add_argument("--seed", type=int, default=0, help="the synthetic set's generator seed")
    ap.add_argument("--duration", type=float, default=10.0, help="seconds per flight (the set's 10 s)")
    ap.add_argument(
        "--resolution", type=int, default=128, help="rendered side (the set's 128; the network reads its input_size)"
    )
    ap.add_argument("--cache", default="data_cache/keyframe_baseline_frames")
    args = ap.parse_args()
    torch.set_num_threads(2)
    machine = bc.machine_info()
    print(
        f"machine: {bc.describe_cpu(machine)}, load "
        f"{machine['load_average_start']} (the per-row seconds are not the bench: "
        f"the metrics are)"
    )
    baselines = [float(v) for v in args.baselines.split(",")]
    trajectories = [int(v) for v in args.trajectories.split(",")]
    n_gt = int(round(100 * args.duration))
    predictor = Predictor.from_checkpoint(args.ckpt, device="cpu", cpu_threads="torch")
    flights = {n: flight_frames(n, args.seed, n_gt, args.resolution, Path(args.cache)) for n in trajectories}
    rows = []
    for baseline in baselines:
        start = time.perf_counter()
        ause = SparsificationAuSE()
        sums = {"abs_rel": 0.0, "pixels": 0, "frames": 0}
        kept, spacing = 0, []
        for rgb, depth, pose in flights.values():
            keep = select_keyframes(pose[:, :3, 3], np.ones(len(pose), dtype=bool), baseline)
            spacing.append(np.linalg.norm(np.diff(pose[keep, :3, 3], axis=0), axis=1))
            kept += int(keep.sum())
            score(predictor, rgb, depth, pose, keep, args.resolution / 2.0, ause, sums)
        metrics = ause.compute()
        row = {
            "min_baseline_m": baseline,
            "mean_spacing_m": float(np.concatenate(spacing).mean()),
            "estimated_fraction": kept / sum(len(p) for _, _, p in flights.values()),
            "frames_scored": sums["frames"],
            "AbsRel": sums["abs_rel"] / max(sums["pixels"], 1),
            "AuSE_AbsRel": float(metrics["AuSE_AbsRel"]),
            "seconds": time.perf_counter() - start,
        }
        rows.append(row)
        print(json.dumps(row))
    result = {
        "checkpoint": str(args.ckpt),
        "uncertainty_mode": predictor.uncertainty_mode,
        "network_input_size": list(predictor.input_size),
        "trajectories": trajectories,
        "camera_rate_hz": 25,
        "resolution": args.resolution,
        "seed": args.seed,
        "duration_s": args.duration,
        "machine": machine,
        "rows": rows,
    }
    print(f"wrote {bc.write_result(args.name, result)}")
    print("| min_baseline (m) | mean spacing (m) | frames estimated | AbsRel | AuSE AbsRel |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['min_baseline_m']:g} | {r['mean_spacing_m']:.2f} | {100 * r['estimated_fraction']:.0f} % | "
            f"{r['AbsRel']:.3f} | {r['AuSE_AbsRel']:.3f} |"
        )


if __name__ == "__main__":
    main()
