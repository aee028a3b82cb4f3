"""Where a trained network's depth errors are, and whether its uncertainty ranks them.

    python bench/studies/error_structure.py <checkpoint> [--split test_data] [--threads 2]

Streams the synthetic set's split (``data_cache/synthetic/splits/<split>``, as ``python train.py``
generates it) through the network rebuilt from the checkpoint, at its training resolution, and
pools the pixels the AuSE uses (every 4th frame, new-trajectory frames skipped, gt in (0.001, 80) m).
Prints the pooled AuSE of AbsRel, RMSE log and δ<1.25 for several orderings (the network's
evaluated uncertainty, its metric uncertainty, predicted depth, trajectory position, random), the
Spearman correlation of the uncertainty with the pixel AbsRel, the errors by ground-truth depth
range, and predicted against ground-truth parallax by parallax range (docs/training.md, "Where
the default run's errors are").
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/: bench_common and the maintained benches
import bench_common as bc
from m4depthu.data.datamodule import M4DepthDataModule
from m4depthu.losses.targets import ground_truth_parallax
from m4depthu.metrics.sparsification import pixel_errors, pooled_ause
from m4depthu.model.checkpoint import load_network, read_checkpoint
from m4depthu.model.stream import DepthStream, frame_at

REPO = Path(__file__).resolve().parents[2]


@torch.inference_mode()
def collect(checkpoint: Path, split: str) -> dict[str, torch.Tensor]:
    net = load_network(checkpoint).eval()
    size = tuple(read_checkpoint(checkpoint)["m4depthu"].get("input_size") or (128, 128))
    root = REPO / "data_cache" / "synthetic"
    data = M4DepthDataModule(kind="midair", root=root, train_split=None, val_split=None,
                             test_split=root / "splits" / split, image_size=size)
    data.setup("test")
    stream, position = DepthStream(net), 0
    columns: dict[str, list[torch.Tensor]] = {k: [] for k in ("gt", "est", "rel", "unc", "pos", "para", "gt_para")}
    for batch in data.test_dataloader():
        frame = frame_at(batch, 0)
        out, new = stream.step(frame)
        position = 0 if new else position + 1
        if new or position % 4:
            continue
        gt = batch["depth"][:, 0]
        valid = (gt > 1e-3) & (gt < 80)
        gt_para = ground_truth_parallax(gt, frame["rotation"], frame["translation"], frame["focal"], frame["principal"])
        for key, value in (("gt", gt), ("est", out["depth"].clamp(1e-3, 80)), ("rel", out["rel_uncertainty_depth"]),
                           ("unc", out["uncertainty_depth"]), ("pos", torch.full_like(gt, float(position))),
                           ("para", out["para"]), ("gt_para", gt_para)):
            columns[key].append(value[valid])
    return {k: torch.cat(v).double() for k, v in columns.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("--split", default="test_data")
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    info = bc.machine_info()
    print(f"machine: {bc.describe_cpu(info)}, torch {info['torch']}; {args.checkpoint}, split {args.split}")
    c = collect(args.checkpoint, args.split)
    errors = pixel_errors(c["gt"], c["est"])
    generator = torch.Generator().manual_seed(0)
    orderings = {
        "evaluated uncertainty (rel)": c["rel"], "uncertainty in metres": c["unc"], "predicted depth": c["est"],
        "trajectory position (early first)": -c["pos"] + 1e-6 * torch.rand(c["pos"].shape, generator=generator),
        "random": torch.rand(c["gt"].shape, generator=generator),
    }
    print(f"{c['gt'].numel()} pixels, AbsRel {float(errors['AbsRel'].mean()):.3f}")
    print("| ordering | AuSE AbsRel | AuSE RMSE log | AuSE δ |\n|---|---|---|---|")
    for name, order in orderings.items():
        values = [float(pooled_ause(errors[k], order, k != "Delta", torch.sqrt if k == "RMSE_log" else None)[0])
                  for k in ("AbsRel", "RMSE_log", "Delta")]
        print(f"| {name} | " + " | ".join(f"{v:.4f}" for v in values) + " |")
    rank = lambda x: torch.argsort(torch.argsort(x)).double()  # noqa: E731
    spearman = float(torch.corrcoef(torch.stack([rank(c["rel"]), rank(errors["AbsRel"])]))[0, 1])
    print(f"Spearman(evaluated uncertainty, pixel AbsRel) = {spearman:.3f}")
    log_ratio = (c["est"] / c["gt"]).log()
    for low, high in ((0, 10), (10, 20), (20, 40), (40, 80)):
        m = (c["gt"] >= low) & (c["gt"] < high)
        if m.any():
            print(f"gt {low}-{high} m: {float(m.double().mean()):.2f} of the pixels, AbsRel {float(errors['AbsRel'][m].mean()):.3f}, "
                  f"median log(est/gt) {float(log_ratio[m].median()):+.3f}, median uncertainty {float(c['rel'][m].median()):.2f}")
    for low, high in ((0, 2), (2, 5), (5, 10), (10, 20), (20, 1000)):
        m = (c["gt_para"] >= low) & (c["gt_para"] < high)
        if m.any():
            print(f"gt parallax {low}-{high} px: {float(m.double().mean()):.3f} of the pixels, median predicted "
                  f"{float(c['para'][m].median()):.2f} px vs gt {float(c['gt_para'][m].median()):.2f} px")


if __name__ == "__main__":
    main()
