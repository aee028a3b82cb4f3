"""Make the small real recording the tests carry (tests/data/tum_fr1_rpy_sample/) from TUM RGB-D.

    python tests/data/make_tum_sample.py <rgbd_dataset_freiburg1_rpy> tests/data/tum_fr1_rpy_sample

It keeps every ``--step``-th colour image of the first ``--frames`` x ``--step`` ones, each with the
depth map TUM's associate rule pairs it with (nearest stamp within 0.02 s), shrinks both by
``--shrink`` (colour: area average; depth: the top-left pixel of each block, never a blend of a
depth with a hole), and keeps the ground-truth poses whose stamps lie within 0.1 s of the kept
span. Stamps and file names are TUM's; the intrinsics shrink by the same factor (README.md there).
The recording's own files are read, never written.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from m4depthu.data.tum_recording import nearest_one_to_one, read_frame_list


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--frames", type=int, default=48)
    parser.add_argument("--step", type=int, default=3)
    parser.add_argument("--shrink", type=int, default=4)
    args = parser.parse_args()
    rgb = read_frame_list(args.recording / "rgb.txt")
    depth = read_frame_list(args.recording / "depth.txt")
    partner = nearest_one_to_one(rgb.stamps_ns, depth.stamps_ns, 20_000_000)
    paired = [i for i in range(len(rgb.files)) if partner[i] >= 0][: args.frames * args.step : args.step]
    (args.out / "rgb").mkdir(parents=True, exist_ok=False)
    (args.out / "depth").mkdir()
    rgb_lines, depth_lines = ["# color images (every 3rd of TUM fr1_rpy's first frames, 1/4 size)"], ["# depth maps"]
    for i in paired:
        colour = cv2.imread(str(args.recording / rgb.files[i]), cv2.IMREAD_COLOR)
        height, width = colour.shape[0] // args.shrink, colour.shape[1] // args.shrink
        cv2.imwrite(str(args.out / rgb.files[i]), cv2.resize(colour, (width, height), interpolation=cv2.INTER_AREA))
        d = cv2.imread(str(args.recording / depth.files[partner[i]]), cv2.IMREAD_UNCHANGED)
        cv2.imwrite(str(args.out / depth.files[partner[i]]), np.ascontiguousarray(d[:: args.shrink, :: args.shrink]))
        rgb_lines.append(f"{rgb.files[i].split('/')[-1][:-4]} {rgb.files[i]}")
        depth_lines.append(f"{depth.files[partner[i]].split('/')[-1][:-4]} {depth.files[partner[i]]}")
    (args.out / "rgb.txt").write_text("\n".join(rgb_lines) + "\n")
    (args.out / "depth.txt").write_text("\n".join(depth_lines) + "\n")
    first, last = rgb.stamps_ns[paired[0]] * 1e-9 - 0.1, rgb.stamps_ns[paired[-1]] * 1e-9 + 0.1
    kept = [
        line
        for line in (args.recording / "groundtruth.txt").read_text().splitlines()
        if line.startswith("#") or first <= float(line.split()[0]) <= last
    ]
    (args.out / "groundtruth.txt").write_text("\n".join(kept) + "\n")


if __name__ == "__main__":
    main()
