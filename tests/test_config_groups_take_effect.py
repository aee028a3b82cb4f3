"""Every group choice on the command line takes effect: composed with every ``experiment=`` (and
none) and every ``data=``, each option of ``model/optimizer``, ``model/scheduler``, ``loss``,
``logger`` and ``trainer`` is what gets instantiated, not a block a preset wrote inline."""

from __future__ import annotations

import functools
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import get_class, get_method, instantiate
from omegaconf import DictConfig, OmegaConf, open_dict

from tests.helpers import CONF, compose_config

GROUPS = ("model/optimizer", "model/scheduler", "loss", "logger", "trainer")


def options(group: str) -> list[str]:
    """The options of a config group: the YAML files of its folder."""
    return sorted(p.stem for p in (CONF / group).glob("*.yaml"))


def option_file(group: str, name: str) -> DictConfig:
    """What ``group/name.yaml`` itself says, with the options of the same group it starts from
    (``trainer/cpu.yaml``: ``defaults: [default]``) merged underneath."""
    cfg = OmegaConf.load(CONF / group / f"{name}.yaml")
    with open_dict(cfg):
        parents = [p for p in cfg.pop("defaults", []) if isinstance(p, str) and p != "_self_"]
    return OmegaConf.merge(*(option_file(group, p) for p in parents), cfg) if parents else cfg


# Each context is composed once per trainer option (the largest group): composition i chooses
# option i (cyclically) of every group, so every option of every group meets every context.
CONTEXTS = [(f"experiment={e}",) for e in options("experiment")] + [(f"data={d}",) for d in options("data")] + [()]
ROUNDS = max(len(options(g)) for g in GROUPS)


def choices(i: int) -> dict[str, str]:
    return {group: options(group)[i % len(options(group))] for group in GROUPS}


def compose_with(tmp_path: Path, overrides: list[str]) -> DictConfig:
    cfg = compose("train", overrides=overrides, return_hydra_config=True)
    with open_dict(cfg):  # what Hydra sets for a run (tests have no run folder)
        cfg.paths.output_dir = str(tmp_path)
        cfg.paths.log_dir = str(tmp_path / "logs")
    return cfg


def check_optimizer(cfg: DictConfig, name: str) -> None:
    expected = get_class(option_file("model/optimizer", name)._target_)
    optimizer = instantiate(cfg.model.optimizer)([torch.nn.Parameter(torch.zeros(2))])
    assert type(optimizer) is expected, (name, type(optimizer))


def check_scheduler(cfg: DictConfig, name: str) -> None:
    expected = get_method(option_file("model/scheduler", name)._target_)
    factory = instantiate(cfg.model.scheduler)
    assert isinstance(factory, functools.partial) and factory.func is expected, (name, factory)
    factory(torch.optim.SGD([torch.nn.Parameter(torch.zeros(2))], lr=1.0))  # no key of another option left over


def check_loss(cfg: DictConfig, name: str) -> None:
    expected = get_class(option_file("loss", name)._target_)
    assert type(instantiate(cfg.loss)) is expected, name


def check_logger(cfg: DictConfig, name: str) -> None:
    expected = option_file("logger", name)
    assert sorted(cfg.logger) == sorted(expected), name  # logger=none: no logger at all
    for key, logger_cfg in cfg.logger.items():
        assert type(instantiate(logger_cfg)) is get_class(expected[key]._target_), (name, key)


def check_trainer(cfg: DictConfig, name: str) -> None:
    """The option's accelerator, strategy and devices are the composed ones; the Trainer is built
    where this machine can run it (a GPU option without a GPU: Lightning refuses to build it, so
    only the composed values are checked)."""
    import lightning as L
    from lightning.pytorch.accelerators import CPUAccelerator
    from lightning.pytorch.strategies import DDPStrategy

    expected = option_file("trainer", name)
    assert cfg.trainer._target_ == expected._target_ == "lightning.Trainer"
    for key in ("accelerator", "strategy", "devices"):
        if key in expected:
            assert cfg.trainer[key] == expected[key], (name, key, cfg.trainer[key])
    if expected.accelerator == "gpu" and not torch.cuda.is_available():
        return
    trainer = instantiate(cfg.trainer, logger=False, enable_checkpointing=False, callbacks=[])
    assert isinstance(trainer, L.Trainer)
    if expected.accelerator == "cpu":
        assert isinstance(trainer.accelerator, CPUAccelerator), name
    if str(expected.get("strategy", "")).startswith("ddp"):
        assert isinstance(trainer.strategy, DDPStrategy) and trainer.num_devices == expected.devices, name


CHECKS = {
    "model/optimizer": check_optimizer,
    "model/scheduler": check_scheduler,
    "loss": check_loss,
    "logger": check_logger,
    "trainer": check_trainer,
}


@pytest.mark.slow
@pytest.mark.parametrize("context", CONTEXTS, ids=lambda c: c[0] if c else "default")
def test_every_group_option_is_what_gets_instantiated(context, tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        for i in range(ROUNDS):
            chosen = choices(i)
            cfg = compose_with(tmp_path / str(i), [*context, *(f"{g}={o}" for g, o in chosen.items())])
            for group, option in chosen.items():
                assert OmegaConf.select(cfg, f"hydra.runtime.choices.{group}") == option, (context, group)
                CHECKS[group](cfg, option)


@pytest.mark.parametrize(
    "context", [(), ("experiment=cpu_urho",), ("data=midair",)], ids=["default", "cpu_urho", "midair"]
)
def test_the_command_line_scheduler_wins_over_the_training_sets_schedule(context):
    """data=synthetic's schedule chooses warmup_cosine and data=midair's constant; the command line
    replaces either, with none of the other option's keys left behind."""
    for name in options("model/scheduler"):
        cfg = compose_config("train", [*context, f"model/scheduler={name}"])
        check_scheduler(cfg, name)
        assert set(cfg.model.scheduler) == set(option_file("model/scheduler", name)), name


def test_each_training_set_brings_its_scheduler():
    assert compose_config("train").model.scheduler._target_.endswith(".warmup_cosine")  # the default run's
    assert compose_config("train", ["experiment=cpu_uz"]).model.scheduler._target_.endswith(".warmup_cosine")
    for paper in (["data=midair"], ["experiment=paper_midair_urho"], ["data=kitti"]):  # kitti: schedule/default.yaml
        assert compose_config("train", paper).model.scheduler._target_.endswith(".constant"), paper


def test_the_default_run_clips_gradients_and_the_paper_and_cpu_presets_do_not():
    def clip(overrides: list[str]):
        return compose_config("train", overrides).trainer.gradient_clip_val

    assert clip([]) == 10.0  # schedule/synthetic.yaml: chosen with the zero-initialised heads
    assert clip(["trainer.gradient_clip_val=null"]) is None
    for unclipped in (["data=midair"], ["experiment=paper_midair_urho"], ["experiment=cpu_uz"]):
        assert clip(unclipped) is None, unclipped


def test_debug_keeps_the_trainer_the_command_line_chooses():
    cfg = compose_config("train", ["debug=default", "trainer=ddp_cpu"])
    assert cfg.trainer.strategy == "ddp_spawn" and cfg.trainer.devices == 2 and cfg.trainer.max_steps == 10
    assert compose_config("train", ["experiment=paper_midair_urho", "debug=default"]).trainer.accelerator == "cpu"
