"""Where does each seed's untrained network start? (one-off study)

    python bench/studies/untrained_outputs.py --seeds 81686 5622 29542 [-- train.py overrides]

For each seed, builds the network exactly as ``python train.py seed=S data.seed=S`` does (seeded,
then the data module, then the module), streams its first three training batches without updating
anything, and prints the training depth loss of each batch and, per decoder level, the median of the
raw log-parallax of its head (a forward hook on the level's refiner; 0 is a parallax of one level-3
pixel). A seed whose finest level starts far from the others' is one the first steps push hard
(docs/training.md, "Zero-initialised heads and a gradient clip, chosen on validation"). Compare
with ``-- model.net.zero_init_heads=false`` (the reference's initialisation) and without it (the
default run's). Run with the environment of the runs (M4DEPTHU_CACHE_DIR where their data was
generated).
"""

from __future__ import annotations

import argparse

import hydra
import lightning as L
import torch
from hydra import compose, initialize_config_module

import m4depthu.config_resolvers  # noqa: F401 - resolvers of the configs
from m4depthu.training.run import build_module

BATCHES = 3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", required=True)
    parser.add_argument("overrides", nargs="*", help="train.py overrides (after --)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    with initialize_config_module(config_module="m4depthu.conf", version_base="1.3"):
        for seed in args.seeds:
            cfg = compose("train", overrides=[f"seed={seed}", f"data.seed={seed}", "logger=csv", *args.overrides])
            L.seed_everything(seed, workers=True, verbose=False)  # as training/run.py: seed, data, module
            datamodule = hydra.utils.instantiate(cfg.data)
            module = build_module(cfg)
            datamodule.setup("fit")
            raw: dict[int, list[torch.Tensor]] = {}
            for level in module.net.levels:
                level.refiner.register_forward_hook(
                    lambda _m, _i, out, number=level.level: raw.setdefault(number, []).append(out[0].detach())
                )
            losses = []
            with torch.no_grad():
                for index, batch in enumerate(datamodule.train_dataloader()):
                    losses.append(float(module.loss(module(batch), batch)["depth_loss"]))
                    if index + 1 == BATCHES:
                        break
            medians = {n: float(torch.cat([v.flatten() for v in values]).median()) for n, values in sorted(raw.items())}
            print(
                f"seed {seed}: depth loss of the first {BATCHES} batches {', '.join(f'{x:.2f}' for x in losses)}; "
                "raw log-parallax median per level (1 = finest): "
                + ", ".join(f"{n}: {m:+.2f}" for n, m in medians.items()),
                flush=True,
            )


if __name__ == "__main__":
    main()
