"""trainer.gradient_clip_val / gradient_clip_algorithm and trainer.accumulate_grad_batches with the
manually optimising module; Trainer options that cannot work are refused up front."""

from __future__ import annotations

import copy
from functools import partial

import lightning as L
import pandas as pd
import pytest
import torch
from lightning.pytorch.callbacks import Callback

from m4depthu.losses import RelativeParallaxLoss
from m4depthu.training.module import M4DepthULitModule
from m4depthu.training.run import train
from m4depthu.training.trainer_options import TrainerOptionError, check_trainer_options, lightning_trainer_config
from tests.helpers import compose_train, tiny_net

SMALL_NET = ("model.net.levels=4", "+model.net.encoder_channels=[8,8,8,16]")


@pytest.fixture(scope="module")
def two_windows():
    """A batch of 2 random 3-frame windows at 32x32 (dense depth, small forward motions)."""
    generator = torch.Generator().manual_seed(0)
    batch, frames, size = 2, 3, 32
    rotation = torch.zeros(batch, frames, 4)
    rotation[..., 0] = 1.0
    rotation[..., 1:] = 0.01 * torch.randn(batch, frames, 3, generator=generator)
    rotation = rotation / rotation.norm(dim=-1, keepdim=True)
    translation = 0.1 * torch.randn(batch, frames, 3, generator=generator)
    translation[..., 2] += 0.5
    return {
        "image": torch.rand(batch, frames, 3, size, size, generator=generator),
        "depth": 2.0 + 48.0 * torch.rand(batch, frames, 1, size, size, generator=generator),
        "rotation": rotation,
        "translation": translation,
        "focal": torch.full((batch, 2), size / 2.0),
        "principal": torch.full((batch, 2), size / 2.0),
        "new_traj": torch.tensor([[True] + [False] * (frames - 1)] * batch),
    }


def split(batch, index):
    return {k: v[index : index + 1].clone() if torch.is_tensor(v) else v for k, v in batch.items()}


class Record(Callback):
    """The gradients before the module's hook (unclipped) and after the step (what was applied)."""

    def __init__(self):
        self.before_hook, self.applied, self.weights, self.batches = None, None, [], 0

    def on_train_start(self, trainer, module):
        self.weights.append([p.detach().clone() for p in module.net.parameters()])

    def on_before_optimizer_step(self, trainer, module, optimizer):
        self.before_hook = [None if p.grad is None else p.grad.clone() for p in module.net.parameters()]

    def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx):
        self.batches += 1
        self.applied = [None if p.grad is None else p.grad.clone() for p in module.net.parameters()]
        self.weights.append([p.detach().clone() for p in module.net.parameters()])


def fit(batches, max_steps, optimizer=None, precision_plugin=None, precision="32-true", **module_kwargs):
    """Train a seeded tiny network on ``batches`` (in this order); returns the record, module, trainer."""
    net = tiny_net(levels=3, seed=0).train()
    module = M4DepthULitModule(
        net,
        RelativeParallaxLoss(),
        optimizer or partial(torch.optim.SGD, lr=1.0),
        picture_every_n_steps=0,
        **module_kwargs,
    )
    record = Record()
    trainer = L.Trainer(
        accelerator="cpu",
        devices=1,
        max_steps=max_steps,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        limit_val_batches=0,
        num_sanity_val_steps=0,
        callbacks=[record],
        precision=None if precision_plugin else precision,
        plugins=[precision_plugin] if precision_plugin else None,
    )
    loader = torch.utils.data.DataLoader(copy.deepcopy(batches), batch_size=None, shuffle=False)
    trainer.fit(module, train_dataloaders=loader)
    return record, module, trainer


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["norm", "value"])
def test_clipping_applies_what_torch_clip_grad_gives_on_the_same_gradients(two_windows, algorithm):
    record, _, _ = fit([two_windows], 1)  # unclipped, for the size of the gradients
    unclipped = [g for g in record.applied if g is not None]
    norm = float(torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(g) for g in unclipped])))
    peak = max(float(g.abs().max()) for g in unclipped)
    limit = norm / 4 if algorithm == "norm" else peak / 4

    clipped, _, _ = fit([two_windows], 1, gradient_clip_val=limit, gradient_clip_algorithm=algorithm)
    for before, unclipped_grad in zip(clipped.before_hook, record.applied):
        torch.testing.assert_close(before, unclipped_grad)  # same gradients reach the hook
    params = [torch.nn.Parameter(torch.zeros_like(g)) for g in clipped.before_hook if g is not None]
    for p, g in zip(params, [g for g in clipped.before_hook if g is not None]):
        p.grad = g.clone()
    if algorithm == "norm":
        torch.nn.utils.clip_grad_norm_(params, limit)
    else:
        torch.nn.utils.clip_grad_value_(params, limit)
    applied = [g for g in clipped.applied if g is not None]
    for got, want in zip(applied, [p.grad for p in params]):
        torch.testing.assert_close(got, want)
    # The step (SGD, lr 1) is the clipped gradient, not the unclipped one.
    step = [w0 - w1 for w0, w1 in zip(clipped.weights[0], clipped.weights[-1])]
    for delta, got in zip(step, clipped.applied):
        torch.testing.assert_close(delta, got if got is not None else torch.zeros_like(delta), rtol=1e-4, atol=1e-7)
    if algorithm == "norm":
        assert float(torch.linalg.vector_norm(torch.cat([d.flatten() for d in step]))) == pytest.approx(limit, rel=1e-3)
    else:
        assert max(float(d.abs().max()) for d in step) == pytest.approx(limit, rel=1e-3)
    unclipped_step = [w0 - w1 for w0, w1 in zip(record.weights[0], record.weights[-1])]
    assert not all(torch.allclose(a, b) for a, b in zip(step, unclipped_step))


@pytest.mark.slow
def test_two_accumulated_batches_of_one_give_the_update_of_one_batch_of_two(two_windows):
    # The network normalises per sample (DINL over each image's pixels, feature groups per pixel),
    # never across the batch, and the loss is a mean over pixels whose count is the same for every
    # dense sample: the mean of two per-sample means is the mean of the batch of 2. (Sparse ground
    # truth, KITTI, weighs the samples' pixels differently: there the two only approximately agree.)
    # In float64: in float32 the batched and the single-sample kernels round differently, and the
    # random network amplifies it to ~1e-4 of the gradient's norm.
    one_batch, _, one_trainer = fit([two_windows], 1, precision="64-true")
    accumulated, module, trainer = fit(
        [split(two_windows, 0), split(two_windows, 1)], 1, precision="64-true", accumulate_grad_batches=2
    )
    assert accumulated.batches == 2 and trainer.global_step == 1 and one_trainer.global_step == 1
    scale = max(float(g.abs().max()) for g in one_batch.applied)
    for got, want in zip(accumulated.applied, one_batch.applied):
        torch.testing.assert_close(got, want, rtol=0, atol=1e-9 * scale)
    for got, want in zip(accumulated.weights[-1], one_batch.weights[-1]):
        torch.testing.assert_close(got, want, rtol=0, atol=1e-9 * scale)
    alone, _, _ = fit([split(two_windows, 1)], 1, precision="64-true")  # what dropping the first batch would give
    assert max(float((a - b).abs().max()) for a, b in zip(alone.applied, one_batch.applied)) > 1e-3 * scale
    assert all(torch.equal(a, b) for a, b in zip(accumulated.weights[0], accumulated.weights[1]))  # none after batch 1
    # max_steps counts optimizer steps: 2 steps take 4 accumulated batches.
    longer, _, trainer = fit([split(two_windows, i % 2) for i in range(6)], 2, accumulate_grad_batches=2)
    assert trainer.global_step == 2 and longer.batches == 4


class NaNInBatch(Callback):
    def __init__(self, index):
        self.index = index

    def on_train_batch_start(self, trainer, module, batch, batch_idx):
        if batch_idx == self.index:
            batch["image"][0, 1, 0, 0, 0] = float("nan")


@pytest.mark.slow
def test_an_accumulated_step_with_a_non_finite_batch_is_skipped_and_counted(two_windows):
    from m4depthu.training.keras_adam import KerasAdam

    batches = [split(two_windows, i % 2) for i in range(4)]
    net = tiny_net(levels=3, seed=0).train()
    module = M4DepthULitModule(
        net, RelativeParallaxLoss(), partial(KerasAdam, lr=1e-3), picture_every_n_steps=0, accumulate_grad_batches=2
    )
    record = Record()
    trainer = L.Trainer(
        accelerator="cpu",
        max_steps=2,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        limit_val_batches=0,
        callbacks=[record, NaNInBatch(0)],
    )
    trainer.fit(module, train_dataloaders=torch.utils.data.DataLoader(copy.deepcopy(batches), batch_size=None))
    assert trainer.global_step == 2 and record.batches == 4 and int(module.skipped_steps) == 1
    for before, after in zip(record.weights[0], record.weights[2]):  # the first step (batches 0 and 1) is skipped
        assert torch.equal(before, after)
    assert not all(torch.equal(a, b) for a, b in zip(record.weights[2], record.weights[4]))  # the second is applied
    state = module.optimizers().optimizer.state_dict()["state"]
    assert state and all(int(s["step"]) == 1 for s in state.values())


@pytest.mark.slow
def test_a_skipped_step_under_a_grad_scaler_changes_nothing_and_lowers_the_scale(two_windows):
    from contextlib import nullcontext

    from lightning.pytorch.plugins import MixedPrecision

    class ScalerOnly(MixedPrecision):
        """Lightning's 16-mixed GradScaler steps around a float32 forward (the skip is the module's)."""

        def forward_context(self):
            return nullcontext()

    scaler = torch.amp.GradScaler("cpu", init_scale=2.0**10)
    plugin = ScalerOnly("16-mixed", "cpu", scaler=scaler)
    net = tiny_net(levels=3, seed=0).train()
    module = M4DepthULitModule(
        net, RelativeParallaxLoss(), partial(torch.optim.SGD, lr=1e-3), picture_every_n_steps=0, gradient_clip_val=1.0
    )
    record = Record()
    trainer = L.Trainer(
        accelerator="cpu",
        max_steps=1,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        limit_val_batches=0,
        callbacks=[record, NaNInBatch(0)],
        plugins=[plugin],
    )
    trainer.fit(module, train_dataloaders=torch.utils.data.DataLoader([copy.deepcopy(two_windows)], batch_size=None))
    assert trainer.global_step == 1 and int(module.skipped_steps) == 1
    assert scaler.get_scale() < 2.0**10  # backed off, as for an overflow
    for before, after in zip(record.weights[0], record.weights[1]):
        assert torch.equal(before, after)


class CountValidations(Callback):
    def __init__(self):
        self.at_steps = []

    def on_validation_start(self, trainer, module):
        self.at_steps.append(trainer.global_step)


@pytest.mark.slow
def test_train_py_accumulates_clips_and_counts_optimizer_steps(tmp_path):
    cfg = compose_train(
        tmp_path,
        *SMALL_NET,
        "data.batch_size=1",
        "trainer.accumulate_grad_batches=2",
        "trainer.gradient_clip_val=0.5",
        "trainer.max_steps=2",
        "trainer.val_check_interval=1",
        "trainer.limit_val_batches=4",
        "test=false",
        "callbacks.model_checkpoint.monitor=null",
        "callbacks.model_checkpoint.save_top_k=1",
    )
    train(cfg)
    last = torch.load(tmp_path / "checkpoints" / "last.ckpt", weights_only=True)
    assert last["global_step"] == 2
    metrics = pd.read_csv(next((tmp_path / "csv").glob("**/metrics.csv")))
    assert (metrics["train/global_batch_size"].dropna() == 2).all()  # 1 per device x 1 device x 2 batches
    # val_check_interval counts optimizer steps: one validation per step (2 batches), not per batch.
    assert len(metrics.dropna(subset=["val/AbsRel"])) == 2


def test_trainer_config_keeps_counting_optimizer_steps(tmp_path):
    cfg = compose_train(
        tmp_path,
        "trainer.accumulate_grad_batches=4",
        "trainer.gradient_clip_val=1.0",
        "trainer.val_check_interval=25",
        "trainer.log_every_n_steps=5",
    )
    trainer_cfg = lightning_trainer_config(cfg.trainer)
    assert "accumulate_grad_batches" not in trainer_cfg and "gradient_clip_val" not in trainer_cfg
    assert (
        trainer_cfg.val_check_interval == 100
        and trainer_cfg.log_every_n_steps == 20
        and trainer_cfg.max_steps == cfg.trainer.max_steps
    )
    fraction = compose_train(tmp_path, "trainer.accumulate_grad_batches=4", "trainer.val_check_interval=0.5")
    assert lightning_trainer_config(fraction.trainer).val_check_interval == 0.5  # a fraction of an epoch stays


@pytest.mark.parametrize(
    "override, message",
    [
        ("+trainer.barebones=true", r"^trainer\.barebones=true cannot work here: the module logs"),
        ("+trainer.gradient_clip_vall=1.0", r"^trainer\.gradient_clip_vall is not an argument of lightning\.Trainer$"),
        ("trainer.gradient_clip_algorithm=l2", r"^trainer\.gradient_clip_algorithm='l2': expected norm or value$"),
        ("trainer.accumulate_grad_batches=0", r"^trainer\.accumulate_grad_batches=0: expected an integer >= 1"),
        ("trainer.gradient_clip_val=-1", r"^trainer\.gradient_clip_val=-1: expected a number >= 0"),
    ],
)
def test_trainer_options_that_cannot_work_are_refused_before_anything_is_created(tmp_path, override, message):
    cfg = compose_train(tmp_path / "run", override)
    with pytest.raises(TrainerOptionError, match=message):
        check_trainer_options(cfg.trainer)
    with pytest.raises(TrainerOptionError, match=message):
        train(copy.deepcopy(cfg))
    assert not (tmp_path / "run").exists()  # no config.yaml, no logger run


def test_the_distributed_sampler_is_refused_beyond_one_process(tmp_path):
    cfg = compose_train(tmp_path, "trainer.use_distributed_sampler=true")
    check_trainer_options(cfg.trainer, world_size=1)  # one process: Lightning replaces no sampler
    with pytest.raises(
        TrainerOptionError, match=r"^trainer\.use_distributed_sampler=true with 2 processes would shard"
    ):
        check_trainer_options(cfg.trainer, world_size=2)
