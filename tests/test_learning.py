"""The network learns on the synthetic flights: depth error falls, uncertainty becomes informative."""

from __future__ import annotations

import hydra
import lightning as L
import pytest
import torch
from torch.utils.data import DataLoader

from m4depthu.data.windows import TrainingWindowDataset
from m4depthu.evaluation.protocol import EvaluationProtocol
from m4depthu.model.stream import DepthStream
from m4depthu.training.run import build_module
from tests.helpers import compose_train


@torch.no_grad()
def evaluate(module, datamodule, generator):
    """Stream the training flights' 4-frame windows; metrics with the learned and a random uncertainty."""
    learned, random = EvaluationProtocol(ause_stride=1), EvaluationProtocol(ause_stride=1)
    windows = TrainingWindowDataset(
        datamodule.train_dataset.source, seq_len=4, db_seq_len=4, augment=False, evaluation=True
    )
    net = module.net.eval()
    stream = DepthStream(net)
    for batch in DataLoader(windows, batch_size=1):
        stream.reset()  # each window is its own stream
        for t, out, new_traj in stream.frames(batch):
            gt = batch["depth"][:, t]
            learned.update(out["depth"], stream.evaluated_uncertainty(out), gt, new_traj)
            random.update(out["depth"], torch.rand(gt.shape, generator=generator), gt, new_traj)
    net.train()
    return learned.compute(), random.compute()


@pytest.mark.slow
def test_training_fits_flights_and_learns_informative_uncertainty(tmp_path):
    """Fitting the training flights (no augmentation, evaluated on the same windows): the whole
    pipeline (data, geometry, network, loss, optimiser) must drive the error down. Generalisation
    to held-out flights is measured by the default run (README)."""
    # The recipe this test was measured with (the default run's until 2026-12-15): its warm-up +
    # cosine schedule spans 300 steps (of which 200 run below) and the reference's hard depth clip.
    # The default run's 800-step schedule would leave the lr near its peak at step 200.
    cfg = compose_train(
        tmp_path,
        "data.batch_size=3",
        "model.optimizer.lr=3e-4",
        "data.augment=false",
        # The 12 flights of train_data this test was measured on (the synthetic set had 9 flights per
        # climate then): the 4 that the 15-flight set adds are held out, and never validated on.
        "data.val_trajectories=[traj_0010,traj_0011,traj_0013,traj_0014]",
        "trainer.max_steps=300",
        "loss.straight_through_clip=false",
        "model.net.zero_init_heads=false",  # the reference's initialisation, as measured
        "trainer.gradient_clip_val=null",  # no gradient clip, as measured (the module applies this key)
    )
    L.seed_everything(0)
    datamodule = hydra.utils.instantiate(cfg.data)
    datamodule.setup("fit")
    module = build_module(cfg)
    generator = torch.Generator().manual_seed(0)
    untrained, _ = evaluate(module, datamodule, generator)

    trainer = L.Trainer(
        accelerator="cpu",
        max_steps=200,
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        enable_checkpointing=False,
        limit_val_batches=0,
    )
    trainer.fit(module, datamodule=datamodule)
    trained, random = evaluate(module, datamodule, generator)

    print(
        f"AbsRel untrained {float(untrained['AbsRel']):.3f} -> trained {float(trained['AbsRel']):.3f}; "
        f"RMSE_log {float(untrained['RMSE_log']):.3f} -> {float(trained['RMSE_log']):.3f}; "
        f"AuSE_AbsRel learned {float(trained['AuSE_AbsRel']):.4f} vs random {float(random['AuSE_AbsRel']):.4f}"
    )
    # Measured (2026-12-13, torch Adam, synthetic generator v1, 2 threads, lr 3e-4, 200 steps): AbsRel
    # 0.767 -> 0.504, RMSE_log 2.56 -> 0.57, AuSE_AbsRel 0.186 vs 0.324 for a random uncertainty (0.543
    # / 0.59 / 0.190 vs 0.361 before the hand-written backwards, which round differently). (The exact
    # values move with the generated data and the thread count; lr 1e-3 gave 0.43 or 0.69 on two data
    # versions.)
    assert trained["AbsRel"] < 0.8 * untrained["AbsRel"]
    assert trained["RMSE_log"] < 0.5 * untrained["RMSE_log"]
    assert trained["AuSE_AbsRel"] < 0.8 * random["AuSE_AbsRel"]
    assert trained["AuSE_RMSE_log"] < random["AuSE_RMSE_log"]
