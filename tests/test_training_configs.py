"""Hydra as lightning-hydra-template users know it: debug=..., extras.*, hparams_search=beta_optuna."""

from __future__ import annotations

import logging
import math
import os
import subprocess
import sys
import warnings

import pytest
import torch
from omegaconf import OmegaConf

from m4depthu.errors import UserError
from m4depthu.training.extras import apply_extras
from m4depthu.training.run import fit_and_test
from tests.helpers import REPO, TINY, compose_config, compose_train

# The runs below: a 4-level network of few channels (64x64 frames, TINY), seconds a step on 2 shared cores.
SMALL_NET = ("model.net.levels=4", "+model.net.encoder_channels=[8,8,8,16]")

# debug=<name>: what each one sets (on top of debug/default, which every one starts from).
DEBUG = {
    "default": {"trainer.max_steps": 10, "trainer.detect_anomaly": True},
    "fdr": {"trainer.fast_dev_run": 5, "trainer.detect_anomaly": True},
    "overfit": {"trainer.overfit_batches": 3, "trainer.detect_anomaly": False},
    "limit": {"trainer.limit_train_batches": 5, "trainer.limit_val_batches": 16, "trainer.limit_test_batches": 16},
    "profiler": {"trainer.profiler": "simple", "trainer.detect_anomaly": False},
}


@pytest.mark.parametrize("name", sorted(DEBUG))
def test_debug_configs_compose(name):
    cfg = compose_config("train", [f"debug={name}"], return_hydra_config=True)
    assert cfg.task_name == "debug" and cfg.tags == ["debug"]  # its own folder: outputs/debug/runs/<time>
    # trainer=cpu, chosen through debug's defaults (trainer=... on the command line wins): Lightning's auto strategy
    assert (
        cfg.trainer.accelerator == "cpu" and cfg.trainer.devices == 1 and cfg.trainer.get("strategy", "auto") == "auto"
    )
    assert cfg.hydra.runtime.choices.trainer == "cpu"
    assert cfg.data.num_workers == 0 and not cfg.data.persistent_workers
    assert dict(cfg.logger) == {} and not cfg.test_baselines  # no logger run, no untrained-network test
    for key, value in DEBUG[name].items():
        assert OmegaConf.select(cfg, key) == value, key


def test_debug_wins_over_an_experiment_and_loses_to_the_command_line():
    cfg = compose_config("train", ["experiment=cpu_urho", "debug=fdr", "logger=csv", "trainer.max_steps=3"])
    assert cfg.task_name == "debug" and cfg.trainer.fast_dev_run == 5
    assert list(cfg.logger) == ["csv"] and cfg.trainer.max_steps == 3


@pytest.mark.slow
def test_debug_fdr_trains_validates_and_tests(tmp_path):
    cfg = compose_train(tmp_path, "debug=fdr", *SMALL_NET)
    assert cfg.trainer.fast_dev_run == 5 and cfg.trainer.detect_anomaly
    result = fit_and_test(cfg)
    assert (
        math.isfinite(result.test_metrics["AbsRel"]) and result.test_metrics["num_images"] == 4
    )  # 5 frames, the first unscored
    assert result.best_checkpoint is None and result.best_score is None  # fast_dev_run: no best checkpoint


@pytest.mark.slow
def test_debug_overfit_limit_and_profiler_run(tmp_path, capsys, caplog):
    """Lightning accepts what they set with this data module (overfit_batches replaces the samplers)."""
    for name in ("overfit", "limit", "profiler"):
        frames = () if name == "limit" else ("trainer.limit_val_batches=6",)  # limit: its own 16, the AuSE scored
        cfg = compose_train(
            tmp_path / name,
            f"debug={name}",
            *SMALL_NET,
            "trainer.max_steps=2",
            "trainer.val_check_interval=2",
            *frames,
            "test=false",
        )
        with caplog.at_level(logging.INFO):
            result = fit_and_test(cfg)
        assert result.best_score is not None, name
        if name == "limit":
            assert math.isfinite(result.best_score)
    assert "Profiler Report" in caplog.text + capsys.readouterr().out


def test_extras_default_to_todays_behaviour(tmp_path, capsys):
    cfg = compose_train(tmp_path)
    assert dict(cfg.extras) == {"print_config": False, "ignore_warnings": False, "enforce_tags": False}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        apply_extras(cfg)
        warnings.warn("still shown", UserWarning)
    assert [str(w.message) for w in caught] == ["still shown"]
    assert capsys.readouterr().out == ""


def test_extras_print_config_prints_the_tree(tmp_path, capsys):
    apply_extras(compose_train(tmp_path, "extras.print_config=true"))
    out = capsys.readouterr().out
    assert out.startswith("CONFIG")
    branches = [line.split()[-1] for line in out.splitlines() if line.startswith(("├── ", "└── "))]
    assert branches[:8] == ["data", "model", "loss", "callbacks", "logger", "trainer", "paths", "extras"]
    assert "_target_: m4depthu.data.datamodule.M4DepthDataModule" in out and "task_name" in branches


def test_extras_ignore_warnings(tmp_path, monkeypatch):
    monkeypatch.setenv("PYTHONWARNINGS", "default")  # restored after the test
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        apply_extras(compose_train(tmp_path, "extras.ignore_warnings=true"))
        warnings.warn("hidden", UserWarning)
    assert caught == [] and os.environ["PYTHONWARNINGS"] == "ignore"


def test_extras_enforce_tags_refuses_a_run_without_tags_before_creating_anything(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(UserError, match=r"no tags .*tags=\["):
        fit_and_test(compose_train(out, "extras.enforce_tags=true", "tags=[]"))
    assert not out.exists()
    apply_extras(compose_train(out, "extras.enforce_tags=true", "tags=[beta_sweep]"))  # tags given: accepted


def test_hparams_search_beta_optuna_composes():
    cfg = compose_config("train", ["hparams_search=beta_optuna"], return_hydra_config=True)
    sweeper = cfg.hydra.sweeper
    assert sweeper._target_.endswith("OptunaSweeper") and sweeper.direction == "minimize"
    assert sweeper.params == {"loss.beta": "tag(log, interval(0.005, 0.5))"}
    assert cfg.hydra.mode.name == "MULTIRUN" and sweeper.sampler.seed == cfg.seed
    assert cfg.callbacks.model_checkpoint.mode == "min"  # what train.py returns: lower is better


@pytest.mark.slow
def test_beta_optuna_sweep_of_two_tiny_trials_in_a_subprocess(tmp_path):
    import yaml

    overrides = [o for o in TINY if not o.startswith("~")] + ["~callbacks.progress_bar"]
    command = [
        sys.executable,
        "train.py",
        "hparams_search=beta_optuna",
        "hydra.sweeper.n_trials=2",
        "hydra.sweeper.sampler.n_startup_trials=2",
        "trainer.max_steps=2",
        "trainer.val_check_interval=2",
        "trainer.limit_val_batches=6",
        "test=false",
        "test_baselines=false",
        f"paths.log_dir={tmp_path}",
        f"paths.cache_dir={REPO / 'data_cache'}",
        *overrides,
        *SMALL_NET,
    ]
    done = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "setup plugin alembic" not in done.stdout + done.stderr
    (sweep,) = (tmp_path / "train" / "multiruns").iterdir()
    results = yaml.safe_load((sweep / "optimization_results.yaml").read_text())
    jobs = sorted(p for p in sweep.iterdir() if p.is_dir() and p.name[0].isdigit())
    assert len(jobs) == 2 and not any("hparams_search" in job.name for job in jobs)  # the same for every trial
    scores = {}
    for job in jobs:  # what each trial's train() returned: its checkpoint callback's best score
        state = torch.load(job / "checkpoints" / "last.ckpt", weights_only=True)["callbacks"]
        best = next(v for k, v in state.items() if k.startswith("ModelCheckpoint"))["best_model_score"]
        scores[OmegaConf.load(job / "config.yaml").loss.beta] = float(best)
    assert len(scores) == 2 and all(0.005 <= beta <= 0.5 for beta in scores)
    best_beta = min(scores, key=scores.get)
    assert results["best_params"]["loss.beta"] == pytest.approx(best_beta)
    assert results["best_value"] == pytest.approx(scores[best_beta])


def documented_train_commands() -> list[list[str]]:
    """The ``python train.py ...`` lines of the code blocks of README.md and docs/configuration.md."""
    import re
    import shlex

    commands = []
    for doc in ("README.md", "docs/configuration.md"):
        for block in re.findall(r"```bash\n(.*?)```", (REPO / doc).read_text(), re.S):
            for line in block.splitlines():
                if line.startswith("python train.py"):
                    args = shlex.split(line.split("  #")[0])[2:]
                    if "-m" in args:  # a multirun: its first job (loss.beta=0.01,0.02 -> loss.beta=0.01)
                        args = [a.split(",")[0] if "=" in a and "[" not in a else a for a in args if a != "-m"]
                    commands.append(args)
    return commands


def test_documented_train_commands_compose():
    commands = documented_train_commands()
    assert any("debug=fdr" in c for c in commands) and any("hparams_search=beta_optuna" in c for c in commands)
    for overrides in commands:
        compose_config("train", overrides, return_hydra_config=True)  # raises on an unknown group or key


def test_default_run_augments_with_flips_and_colour_only_and_presets_do_not():
    import numpy as np

    from m4depthu.data.augmentation import draw_augmentation
    from m4depthu.data.base import AugmentationFlags

    cfg = compose_config("train")
    assert cfg.data.augment is True
    flags = AugmentationFlags(**cfg.data.augmentations)
    rng = np.random.default_rng(0)
    draws = [draw_augmentation(flags, rng, square=True) for _ in range(200)]
    assert 60 < sum(d.horizontal_flip for d in draws) < 140 and all(d.color for d in draws)
    assert not any(d.vertical_flip or d.transpose or d.invert for d in draws)  # the cues a short run needs
    for preset in ("cpu_urho", "cpu_uz"):  # the default run's recipe, longer (docs/training.md)
        preset_cfg = compose_config("train", [f"experiment={preset}"])
        assert preset_cfg.data.augment is True and dict(preset_cfg.data.augmentations) == dict(cfg.data.augmentations)
    assert compose_config("train", ["experiment=paper_midair_urho"]).data.augmentations is None  # the reference's set


@pytest.mark.parametrize("overrides", [[], ["experiment=cpu_urho"], ["experiment=paper_midair_urho"], ["data=midair"]])
def test_checkpoint_file_names_show_the_monitored_metric(overrides):
    """A best checkpoint's file name carries the value it was chosen by, not another metric's."""
    checkpoint = compose_config("train", overrides).callbacks.model_checkpoint
    assert "{" + checkpoint.monitor + ":" in checkpoint.filename, (checkpoint.monitor, checkpoint.filename)
