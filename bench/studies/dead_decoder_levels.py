"""Does a finished run have decoder levels stuck beyond the heads' log clamp? (one-off study)

    python bench/studies/dead_decoder_levels.py <run folder> [--frames 8]

Streams the first validation flight through the run's best checkpoint and prints, per frame, the
median predicted depth against the ground truth's, and, per decoder level, the raw log-parallax of
its head (a forward hook on the level's refiner) and the share of its pixels below -LOG_CLIP: a
level whose every pixel is there outputs exp(-LOG_CLIP) and, with the plain clamp, gets no gradient
(docs/training.md, "The default run on 8 new seeds"). Run with the environment of the run
(M4DEPTHU_CACHE_DIR where its data was generated).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import hydra
import torch
from omegaconf import OmegaConf

from m4depthu.model.level import LOG_CLIP
from m4depthu.model.stream import DepthStream, frame_at
from m4depthu.training.finished_run import best_checkpoint
from m4depthu.training.run import build_module


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--frames", type=int, default=8)
    args = parser.parse_args()
    torch.set_num_threads(1)
    cfg = OmegaConf.load(args.run_dir / "config.yaml")
    datamodule = hydra.utils.instantiate(cfg.data)
    module = build_module(cfg)
    checkpoint = best_checkpoint(args.run_dir)
    module.load_state_dict(torch.load(checkpoint, map_location="cpu", weights_only=False)["state_dict"])
    net = module.net.eval()
    raw: dict[int, list[torch.Tensor]] = {level.level: [] for level in net.levels}
    for level in net.levels:
        level.refiner.register_forward_hook(
            lambda _m, _i, out, number=level.level: raw[number].append(out[0].detach().clone())
        )
    datamodule.setup("validate")
    stream = DepthStream(net)
    print(f"{checkpoint}: first validation flight, {args.frames} frames")
    seen = 0
    with torch.no_grad():
        for batch in datamodule.val_dataloader():
            for t in range(batch["image"].shape[1]):
                outputs, _ = stream.step(frame_at(batch, t))
                gt = batch["depth"][:, t]
                valid = (gt > 0) & (gt < 80)
                print(
                    f"frame {seen:2d}: depth median {outputs['depth'][valid].median():9.2f} m, "
                    f"ground truth {gt[valid].median():6.2f} m"
                )
                seen += 1
            if seen >= args.frames:
                break
    for number, values in sorted(raw.items()):
        if not values:  # a trajectory's first frame skips the refiners
            continue
        stacked = torch.cat([v.flatten() for v in values])
        below = (stacked < -LOG_CLIP).float().mean().item()
        print(
            f"level {number} ({tuple(values[0].shape[-2:])}): raw log-parallax min {stacked.min():.2f}, "
            f"median {stacked.median():.2f}, max {stacked.max():.2f}; below -{LOG_CLIP:g}: {100 * below:.0f} %"
        )


if __name__ == "__main__":
    main()
