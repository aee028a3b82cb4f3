"""ckpt_path=auto (or a file) resumes only the training it continues: a run whose configuration
differs outside the keys that may change on resume is refused with one line naming them, and a
checkpoint with non-finite weights or optimizer state is refused."""

from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf, open_dict

from m4depthu.model.network import M4DepthUConfig
from m4depthu.training.global_batch import apply_global_batch
from m4depthu.training.resume import ResumeError, config_changes, resolve_ckpt_path
from tests.helpers import TINY, compose_train
from tests.resume_kill import run_folder
from tests.test_scripts_user_errors import assert_user_error, run_script


def _run(tmp_path, name, *overrides):
    """(network config, resolved run config) of a run in ``run_folder(tmp_path, name)``, as train.py takes them."""
    cfg = compose_train(run_folder(tmp_path, name), *overrides)
    with open_dict(cfg):
        cfg.paths.log_dir = str(tmp_path / "logs")
    apply_global_batch(cfg)
    run_config = OmegaConf.to_container(cfg, resolve=True)
    net = {key: value for key, value in run_config["model"]["net"].items() if key not in ("_target_", "_partial_")}
    net.setdefault(
        "uncertainty_mode", run_config["loss"]["uncertainty_mode"]
    )  # the module builds it in its loss's mode
    return M4DepthUConfig(**net).to_dict(), run_config  # what the network of train.py stores, unbuilt


def _previous_run(tmp_path, *overrides, state_dict=None, optimizer_states=()):
    """The last.ckpt a finished run of ``overrides`` leaves (its weights: ``state_dict``)."""
    network, run_config = _run(tmp_path, "old", *overrides)
    last = run_folder(tmp_path, "old") / "checkpoints" / "last.ckpt"
    last.parent.mkdir(parents=True)
    torch.save(
        {
            "pytorch-lightning_version": "2.6.6",
            "optimizer_states": list(optimizer_states),
            "state_dict": state_dict or {},
            "m4depthu": {"format_version": 1, "network_config": network, "run_config": run_config},
        },
        last,
    )
    return last


def _resolve(tmp_path, *overrides, ckpt_path="auto"):
    network, run_config = _run(tmp_path, "new", f"ckpt_path={ckpt_path}", *overrides)
    return resolve_ckpt_path(ckpt_path, tmp_path / "logs", "train", network, run_config["loss"], run_config)


@pytest.mark.parametrize(
    ("override", "old", "new"),
    [
        ("seed=7", "seed=42", "seed=7"),
        ("model.optimizer.lr=0.01", "model.optimizer.lr=0.002", "model.optimizer.lr=0.01"),
        ("data.batch_size=3", "data.batch_size=2", "data.batch_size=3"),
        ("data.image_size=[128,128]", "data.image_size=[64, 64]", "data.image_size=[128, 128]"),
    ],
)
def test_a_changed_key_is_refused_with_one_line_naming_it(tmp_path, override, old, new):
    last = _previous_run(tmp_path)
    before = last.read_bytes()
    with pytest.raises(ResumeError) as caught:
        _resolve(tmp_path, override)
    message = str(caught.value)
    assert message.startswith(f"ckpt_path=auto: the checkpoint at {last} was trained with ") and "\n" not in message
    assert old in message.split("; this run has")[0] and new in message.split("; this run has")[1]
    assert "only trainer.max_steps/max_epochs" in message
    assert last.read_bytes() == before
    with pytest.raises(ResumeError, match=f"ckpt_path={last}: the checkpoint at {last} was trained with"):
        _resolve(tmp_path, override, ckpt_path=str(last))


def test_what_may_change_resumes(tmp_path):
    # max_steps extends the run (warmup_cosine's total_steps follows it); loader, logger and display options.
    last = _previous_run(tmp_path)
    assert _resolve(
        tmp_path,
        "trainer.max_steps=900",
        "data.num_workers=1",
        "logger=tensorboard",
        "trainer.log_every_n_steps=7",
        "cpu_threads=1",
    ) == str(last)
    assert _resolve(tmp_path) == str(last)


@pytest.mark.slow
def test_auto_takes_the_newest_run_trained_as_this_one(tmp_path):
    import os

    seed_7 = _previous_run(tmp_path / "a", "seed=7")
    (tmp_path / "logs" / "train" / "runs").mkdir(parents=True)
    os.rename(seed_7.parents[1], tmp_path / "logs" / "train" / "runs" / "seed7")
    seed_42 = _previous_run(tmp_path)  # newer
    assert _resolve(tmp_path, "seed=7") == str(
        tmp_path / "logs" / "train" / "runs" / "seed7" / "checkpoints" / "last.ckpt"
    )
    assert _resolve(tmp_path) == str(seed_42)


def test_a_checkpoint_from_before_a_network_key_existed_resumes_as_that_keys_default(tmp_path):
    before_the_keys = ("model.net.zero_init_heads=false", "trainer.gradient_clip_val=null")
    last = _previous_run(tmp_path, *before_the_keys)
    checkpoint = torch.load(last, weights_only=False)
    for predated in ("zero_init_heads", "straight_through_log_clip"):
        del checkpoint["m4depthu"]["network_config"][predated]
        del checkpoint["m4depthu"]["run_config"]["model"]["net"][predated]
    torch.save(checkpoint, last)
    assert _resolve(tmp_path, *before_the_keys, ckpt_path=str(last)) == str(last)
    with pytest.raises(ResumeError, match="zero_init_heads: checkpoint False vs run True"):
        _resolve(tmp_path, "trainer.gradient_clip_val=null", ckpt_path=str(last))  # today's default run: zeroed


def test_the_selection_keys_must_match():
    stored = {"callbacks": {"model_checkpoint": {"monitor": "val/a", "dirpath": "/x"}, "progress_bar": {"leave": True}}}
    current = {
        "callbacks": {"model_checkpoint": {"monitor": "val/b", "dirpath": "/y"}, "progress_bar": {"leave": False}}
    }
    assert config_changes(stored, current) == [("callbacks.model_checkpoint.monitor", "val/a", "val/b")]


@pytest.mark.slow
def test_non_finite_weights_or_optimizer_state_are_refused(tmp_path):
    weights = {"net.a": torch.zeros(3), "net.b": torch.tensor([0.0, float("nan")])}
    last = _previous_run(tmp_path, state_dict=weights)
    for ckpt_path in ("auto", str(last)):
        with pytest.raises(
            ResumeError, match=rf"checkpoint {last} holds non-finite values \(NaN or inf\) in state_dict: net.b"
        ):
            _resolve(tmp_path, ckpt_path=ckpt_path)
    moments = [{"state": {0: {"exp_avg": torch.tensor([float("inf")])}}, "param_groups": []}]
    last.unlink()
    last = _previous_run(tmp_path / "2", state_dict={"net.a": torch.zeros(3)}, optimizer_states=moments)
    with pytest.raises(ResumeError, match="in optimizer_states: 0.state.0.exp_avg"):
        _resolve(tmp_path / "2")


@pytest.mark.slow
def test_train_py_refuses_a_changed_seed_with_one_line_and_exit_2(tmp_path):
    last = _previous_run(tmp_path)
    before = {p: p.read_bytes() for p in last.parents[1].rglob("*") if p.is_file()}
    run_dir = tmp_path / "run"
    result = run_script(
        "train.py", *TINY, "seed=7", "ckpt_path=auto", f"paths.log_dir={tmp_path / 'logs'}", f"hydra.run.dir={run_dir}"
    )
    assert_user_error(
        result,
        "train.py",
        f"ckpt_path=auto: the checkpoint at {last} was trained with seed=42",
        "this run has seed=7",
        "may change on resume",
    )
    assert {p: p.read_bytes() for p in last.parents[1].rglob("*") if p.is_file()} == before
    assert not run_dir.exists()


def test_a_schedule_that_follows_max_steps_may_be_stretched_but_not_changed_on_its_own():
    def config(max_steps, total_steps):
        return {"trainer": {"max_steps": max_steps}, "model": {"scheduler": {"total_steps": total_steps}}}

    assert config_changes(config(800, 800), config(1600, 1600)) == []
    assert config_changes(config(800, 800), config(800, 400)) == [("model.scheduler.total_steps", 800, 400)]
