"""Training with the real configs: fast_dev_run, NaN safety, reproducibility, resume, checkpoints."""

from __future__ import annotations

import lightning as L
import pytest
import torch
from lightning.pytorch.callbacks import Callback

from m4depthu.model.checkpoint import load_network
from m4depthu.training.run import build_module, resolve_ckpt_path, train
from tests.helpers import compose_train


@pytest.mark.slow
def test_fast_dev_run_with_both_losses(tmp_path):
    import warnings

    for loss in ("urho", "uz"):
        cfg = compose_train(tmp_path / loss, f"loss={loss}", "trainer.fast_dev_run=1", "test=false")
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            train(cfg)
        # One validation batch holds no AuSE frame: its empty metrics are not a warning.
        assert not [w for w in caught if "before the ``update``" in str(w.message)]


def test_loss_and_network_modes_must_agree(tmp_path):
    # model.net has no uncertainty_mode key (the loss chooses the mode): only an added one can disagree
    cfg = compose_train(tmp_path, "loss=uz", "+model.net.uncertainty_mode=relative")
    with pytest.raises(Exception, match="probabilistic"):
        build_module(cfg)


class RecordLosses(Callback):
    def __init__(self):
        self.losses = []

    def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx):
        self.losses.append(float(outputs["loss"] if isinstance(outputs, dict) else outputs))


def _fit(cfg, max_steps, ckpt_path=None, callbacks=(), limit_val_batches=12):
    L.seed_everything(cfg.seed, workers=True)
    import hydra

    datamodule = hydra.utils.instantiate(cfg.data)
    module = build_module(cfg)
    checkpoint = hydra.utils.instantiate(cfg.callbacks.model_checkpoint)
    trainer = L.Trainer(
        accelerator="cpu",
        max_steps=max_steps,
        limit_train_batches=2,
        limit_val_batches=limit_val_batches,
        val_check_interval=1.0,
        check_val_every_n_epoch=1,
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        callbacks=[checkpoint, *callbacks],
        default_root_dir=cfg.paths.output_dir,
        num_sanity_val_steps=0,
    )
    trainer.fit(module, datamodule=datamodule, ckpt_path=ckpt_path)
    return trainer, module


@pytest.mark.slow
def test_validation_does_not_change_the_training(tmp_path):
    """How often a run validates only changes which checkpoints are candidates, never the weights
    (schedule/synthetic.yaml validates every 400 steps on the strength of runs validated every 200)."""
    with_validation, without = RecordLosses(), RecordLosses()
    _, module_a = _fit(compose_train(tmp_path / "a"), 4, callbacks=[with_validation])
    _, module_b = _fit(compose_train(tmp_path / "b"), 4, callbacks=[without], limit_val_batches=0)
    assert len(with_validation.losses) == 4 and with_validation.losses == without.losses
    for (name, a), (_, b) in zip(module_a.net.state_dict().items(), module_b.net.state_dict().items()):
        assert torch.equal(a, b), name


@pytest.mark.slow
def test_seeded_runs_are_reproducible_and_resume_continues_exactly(tmp_path):
    record_a, record_b = RecordLosses(), RecordLosses()
    trainer_a, module_a = _fit(compose_train(tmp_path / "a"), 4, callbacks=[record_a])
    # Checkpoint selection (the synthetic default): the lowest AbsRel + pooled AuSE on AbsRel.
    selection = trainer_a.checkpoint_callback
    assert selection.monitor == "val/AbsRel_plus_AuSE" and selection.mode == "min"
    scores = {path: float(score) for path, score in selection.best_k_models.items()}
    assert len(scores) == 2 and all(torch.isfinite(torch.tensor(list(scores.values()))))
    assert selection.best_model_path == min(scores, key=scores.get)
    logged = trainer_a.callback_metrics
    assert float(logged["val/AbsRel_plus_AuSE"]) == pytest.approx(
        float(logged["val/AbsRel"]) + float(logged["val/AuSE_AbsRel"])
    )
    _, module_b = _fit(compose_train(tmp_path / "b"), 4, callbacks=[record_b])
    assert len(record_a.losses) == 4
    assert record_a.losses == record_b.losses  # same seed -> same loss curve on CPU

    # Interrupted after epoch 0 (2 steps), resumed from last.ckpt up to 4 steps.
    cfg_c = compose_train(tmp_path / "c")
    trainer_c, _ = _fit(cfg_c, 2)
    last = tmp_path / "c" / "checkpoints" / "last.ckpt"
    assert last.is_file()
    saved = torch.load(last, weights_only=True)  # loads without arbitrary unpickling
    assert saved["global_step"] == 2 and saved["m4depthu"]["network_config"]["uncertainty_mode"] == "relative"
    record_c = RecordLosses()
    trainer_c2, module_c = _fit(cfg_c, 4, ckpt_path=str(last), callbacks=[record_c])
    assert trainer_c2.global_step == 4 and trainer_c2.current_epoch == 2
    assert record_c.losses == record_a.losses[2:]  # same data epoch, same optimizer state
    for (name, a), (_, c) in zip(module_a.net.state_dict().items(), module_c.net.state_dict().items()):
        torch.testing.assert_close(a, c, msg=name)
    state = module_c.optimizers().optimizer.state_dict()["state"]
    assert all(int(s["step"]) == 4 for s in state.values())
    # The checkpoint rebuilds the trained network for eval/predict, at its training resolution.
    net = load_network(last)
    assert net.config == module_c.net.config
    from m4depthu.inference import Predictor

    assert saved["m4depthu"]["input_size"] == [64, 64]
    assert Predictor.from_checkpoint(last).input_size == (64, 64)


def _training_checkpoint(path, mode="relative", levels=6, loss_target="m4depthu.losses.RelativeParallaxLoss"):
    """A minimal Lightning training checkpoint as this framework writes it (what resume reads)."""
    from m4depthu.model.network import M4DepthUConfig

    path.parent.mkdir(parents=True, exist_ok=True)
    network = M4DepthUConfig(levels=levels, uncertainty_mode=mode).to_dict()
    loss = {"_target_": loss_target, "uncertainty_mode": mode, "beta": 0.05}
    torch.save(
        {
            "pytorch-lightning_version": "2.6.6",
            "optimizer_states": [],
            "state_dict": {},
            "m4depthu": {"format_version": 1, "network_config": network, "run_config": {"loss": loss}},
        },
        path,
    )
    return network, loss


def test_ckpt_path_auto_picks_the_newest_matching_last_checkpoint(tmp_path):
    import os

    from m4depthu.model.network import M4DepthUConfig

    assert resolve_ckpt_path("auto", tmp_path, "train") is None
    runs = tmp_path / "train" / "runs"
    network, loss = _training_checkpoint(runs / "1" / "checkpoints" / "last.ckpt")
    _training_checkpoint(runs / "2" / "checkpoints" / "last.ckpt")
    _training_checkpoint(
        runs / "3" / "checkpoints" / "last.ckpt",
        mode="probabilistic",
        loss_target="m4depthu.losses.ProbabilisticDepthLoss",
    )  # a U_z run, newest
    _training_checkpoint(runs / "4" / "checkpoints" / "last.ckpt", levels=5)  # another network
    (runs / "5" / "checkpoints").mkdir(parents=True)
    (runs / "5" / "checkpoints" / "last.ckpt").write_bytes(b"x")  # a file cut short
    for age, run in enumerate(("1", "2", "3", "4", "5")):
        os.utime(runs / run / "checkpoints" / "last.ckpt", (1000 + age, 1000 + age))
    assert resolve_ckpt_path("auto", tmp_path, "train", network, loss) == str(runs / "2" / "checkpoints" / "last.ckpt")
    uz = M4DepthUConfig(uncertainty_mode="probabilistic").to_dict()
    assert resolve_ckpt_path("auto", tmp_path, "train", uz, None).endswith("3/checkpoints/last.ckpt")
    other_loss = dict(loss, beta=0.02)
    assert resolve_ckpt_path("auto", tmp_path, "train", network, other_loss) is None  # nothing matches: start fresh


def test_ckpt_path_refuses_what_it_cannot_resume(tmp_path):
    from m4depthu.model.checkpoint import save_network
    from m4depthu.model.network import M4DepthU, M4DepthUConfig
    from m4depthu.training.resume import ResumeError

    urho = tmp_path / "urho" / "last.ckpt"
    network, loss = _training_checkpoint(urho)
    assert resolve_ckpt_path(str(urho), tmp_path, "train", network, loss) == str(urho)
    uz = M4DepthUConfig(uncertainty_mode="probabilistic").to_dict()
    with pytest.raises(
        ResumeError,
        match=r"network configuration differs \(uncertainty_mode: checkpoint 'relative' vs run 'probabilistic'\)",
    ):
        resolve_ckpt_path(str(urho), tmp_path, "train", uz, None)
    with pytest.raises(ResumeError, match=r"loss differs \(beta: checkpoint 0.05 vs run 0.02\)"):
        resolve_ckpt_path(str(urho), tmp_path, "train", network, dict(loss, beta=0.02))
    exported = tmp_path / "net.ckpt"
    save_network(M4DepthU(levels=2), exported)
    with pytest.raises(ResumeError, match="holds a network only"):
        resolve_ckpt_path(str(exported), tmp_path, "train", network, loss)
    foreign = tmp_path / "foreign.ckpt"
    torch.save({"model": 1}, foreign)
    with pytest.raises(ResumeError, match="is not an m4depthu checkpoint"):
        resolve_ckpt_path(str(foreign), tmp_path, "train")
    with pytest.raises(ResumeError, match="nope.ckpt does not exist"):
        resolve_ckpt_path(str(tmp_path / "nope.ckpt"), tmp_path, "train")


class InjectNonFinite(Callback):
    """Makes batch 1 non-finite and records the weights around it."""

    def __init__(self):
        self.before = self.after = None

    def on_train_batch_start(self, trainer, module, batch, batch_idx):
        if batch_idx == 1:
            batch["image"][0, 1, 0, 0, 0] = float("nan")
            self.before = {k: v.clone() for k, v in module.net.state_dict().items()}

    def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx):
        if batch_idx == 1:
            self.after = {k: v.clone() for k, v in module.net.state_dict().items()}


@pytest.mark.slow
def test_non_finite_batch_skips_the_step_but_counts_it(tmp_path):
    inject = InjectNonFinite()
    trainer, module = _fit(compose_train(tmp_path), 3, callbacks=[inject])
    for name, value in inject.before.items():
        torch.testing.assert_close(inject.after[name], value, msg=name)  # never reached the weights
    assert int(module.skipped_steps) == 1
    assert trainer.global_step == 3  # the skipped batch counts toward max_steps and the schedule
    assert all(torch.isfinite(p).all() for p in module.net.parameters())
    state = module.optimizers().optimizer.state_dict()["state"]
    assert all(int(s["step"]) == 2 for s in state.values())  # two real updates


class AllNonFinite(Callback):
    def on_train_batch_start(self, trainer, module, batch, batch_idx):
        batch["image"][:, 1, 0, 0, 0] = float("nan")


@pytest.mark.slow
def test_a_diverged_run_still_ends_and_keeps_writing_last_ckpt(tmp_path):
    # Every step non-finite (as with model.optimizer.lr=1.0): before, global_step never moved and
    # the run never ended. Now it ends at max_steps, and last.ckpt follows the steps.
    cfg = compose_train(tmp_path, "model.max_consecutive_skipped_steps=0")
    trainer, module = _fit(cfg, 4, callbacks=[AllNonFinite()])
    assert trainer.global_step == 4 and int(module.skipped_steps) == 4
    last = tmp_path / "checkpoints" / "last.ckpt"
    assert torch.load(last, weights_only=True)["global_step"] == 4
    assert module.optimizers().optimizer.state_dict()["state"] == {}  # no update ever applied


@pytest.mark.slow
def test_too_many_consecutive_non_finite_steps_stop_with_a_clear_error(tmp_path):
    from m4depthu.training.module import TrainingDiverged

    cfg = compose_train(tmp_path, "model.max_consecutive_skipped_steps=3")
    with pytest.raises(TrainingDiverged, match=r"3 consecutive steps had a non-finite.*max_consecutive_skipped_steps"):
        _fit(cfg, 10, callbacks=[AllNonFinite()])
