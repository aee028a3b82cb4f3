"""Evaluate a finished training run on its validation or test flights, beside its untrained network.

A recipe is chosen on the validation flights and reported on the test flights, read once at the end
(docs/training.md, "Model selection never sees the test set"). ``train.py test=false`` trains without
reading the test flights; :func:`evaluate_finished_run` then scores the run's best checkpoint and the
untrained network of the run's seed on either split, with the test protocol and the AuSE of a random
ordering of each model's own predictions (the table ``train.py test_baselines=true`` writes).

    python -m m4depthu.training.finished_run <run folder> --split val
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import hydra
import lightning as L
import torch
from omegaconf import DictConfig, OmegaConf

import m4depthu.config_resolvers  # noqa: F401 - resolvers of the stored config
from m4depthu.errors import UserError
from m4depthu.metrics.tables import plain_metrics
from m4depthu.training.run import build_module

SPLITS = ("val", "test")


def best_checkpoint(run_dir: str | Path) -> Path:
    """The best checkpoint (by the monitored validation metric) that ``last.ckpt`` of ``run_dir`` names.

    Raises:
        UserError: no ``checkpoints/last.ckpt``, or it names no best checkpoint that exists.
    """
    last = Path(run_dir) / "checkpoints" / "last.ckpt"
    if not last.is_file():
        raise UserError(f"{last}: no last.ckpt (is {run_dir} a finished train.py run folder?)")
    state = torch.load(last, map_location="cpu", weights_only=False)
    for key, callback_state in state.get("callbacks", {}).items():
        if "ModelCheckpoint" in key and callback_state.get("best_model_path"):
            path = Path(callback_state["best_model_path"])
            if not path.is_absolute() or not path.exists():
                path = last.parent / path.name  # the run folder was moved
            if not path.is_file():
                raise UserError(
                    f"{last} names the best checkpoint {callback_state['best_model_path']}, which does not exist"
                )
            return path
    raise UserError(f"{last}: no best checkpoint recorded (the run never validated)")


def _loader(datamodule: Any, split: str) -> Any:
    if split == "val":
        if (datamodule.val_kind or datamodule.kind) != datamodule.kind:
            raise UserError(
                f"split=val: the validation kind {datamodule.val_kind!r} differs from the test kind "
                f"{datamodule.kind!r}; the test protocol would apply the wrong rules"
            )
        if datamodule.val_seq_len is not None:
            raise UserError("split=val needs streamed validation flights (data.val_seq_len=null)")
        datamodule.setup("validate")
        return datamodule.val_dataloader()
    datamodule.setup("test")
    return datamodule.test_dataloader()


def evaluate_finished_run(
    run_dir: str | Path, split: str = "val", checkpoint: str | Path | None = None, threads: int | None = None
) -> dict[str, dict[str, float]]:
    """Metrics of a run's best checkpoint and of its seed's untrained network on ``split``.

    Args:
        run_dir: a ``train.py`` run folder (its ``config.yaml`` and ``checkpoints/``).
        split: ``"val"`` (the validation flights, the run's held-out training flights) or ``"test"``.
        checkpoint: the checkpoint to score; None = the best one (:func:`best_checkpoint`).
        threads: torch CPU threads; None = leave torch's setting. Scoring runs on the CPU.

    Returns:
        ``{"trained": metrics, "untrained": metrics, "checkpoint": path}`` where metrics hold the
        test protocol's values (``AbsRel``, ``AuSE_AbsRel``, ..., ``RandomAuSE_*``). The untrained
        network is rebuilt from the run's seed in the order ``train.py`` builds it, so its weights
        are the run's initial weights.
    """
    if split not in SPLITS:
        raise UserError(f"split={split!r}: expected one of {', '.join(SPLITS)}")
    run_dir = Path(run_dir)
    config_file = run_dir / "config.yaml"
    if not config_file.is_file():
        raise UserError(f"{config_file}: missing (is {run_dir} a train.py run folder?)")
    cfg: DictConfig = OmegaConf.load(config_file)  # type: ignore[assignment]
    checkpoint = Path(checkpoint) if checkpoint is not None else best_checkpoint(run_dir)
    if threads is not None:
        torch.set_num_threads(int(threads))
    cfg.model.test_random_ause = True
    L.seed_everything(cfg.seed, workers=True, verbose=False)
    datamodule = hydra.utils.instantiate(cfg.data)
    module = build_module(cfg)
    initial_weights = {k: v.clone() for k, v in module.net.state_dict().items()}
    loader = _loader(datamodule, split)
    # The run's own limit on the evaluated flights (trainer.limit_val_batches / limit_test_batches).
    limit = cfg.trainer.get(f"limit_{split}_batches")
    trainer = L.Trainer(
        accelerator="cpu",
        devices=1,
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        enable_checkpointing=False,
        limit_test_batches=1.0 if limit is None else limit,
    )
    trained = trainer.test(module, dataloaders=loader, ckpt_path=str(checkpoint), verbose=False)
    module.net.load_state_dict(initial_weights)
    untrained = trainer.test(module, dataloaders=loader, verbose=False)
    return {
        "trained": plain_metrics(trained[0], prefix="test/"),
        "untrained": plain_metrics(untrained[0], prefix="test/"),
        "checkpoint": str(checkpoint),
    }


def main(argv: list[str] | None = None) -> int:
    """Command line of :func:`evaluate_finished_run`: prints its table as JSON; exit status 2 on a user error."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--split", choices=SPLITS, default="val")
    parser.add_argument("--checkpoint", type=Path, default=None)
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args(argv)
    try:
        table = evaluate_finished_run(args.run_dir, args.split, args.checkpoint, args.threads)
    except UserError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(json.dumps(table, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
