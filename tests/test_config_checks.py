"""Values that cannot work are refused before a run creates anything, in one line naming the key;
``trainer.enable_progress_bar``, ``enable_model_summary`` and ``enable_checkpointing`` set to false take effect."""

from __future__ import annotations

import pytest
from lightning.pytorch.callbacks import ModelCheckpoint, ModelSummary, ProgressBar

from m4depthu.loggers import instantiate_list
from m4depthu.training.config_checks import ConfigError, check_training_config
from m4depthu.training.trainer_options import honour_display_switches
from tests.helpers import compose_config, compose_train
from tests.test_scripts_user_errors import assert_user_error, run_script


@pytest.mark.parametrize(
    "override, needle",
    [
        ("loss.beta=-0.1", "loss.beta=-0.1"),
        ("loss.uncertainty_weight=-1", "loss.uncertainty_weight=-1"),
        ("data.batch_size=0", "data.batch_size=0"),
        ("data.image_size=[32,32]", "data.image_size=[32, 32] is not a multiple of 2^levels = 64"),
        ("data.image_size=[65,64]", "data.image_size=[65, 64] is not a multiple of 2^levels = 64"),
        ("data.image_size=[64]", "data.image_size=[64]"),
        ("data.val_image_size=[96,64]", "data.val_image_size=[96, 64]"),
        ("data.seq_len=1", "data.seq_len=1"),
        ("data.seq_len=9", "data.seq_len=9 is longer than data.db_seq_len=8"),
        ("trainer.max_steps=0", "trainer.max_steps=0"),
        ("trainer.max_steps=-2", "trainer.max_steps=-2"),
        ("data.num_workers=-1", "data.num_workers=-1"),
        (
            "data.kind=midiar",
            "data.kind='midiar': unknown dataset kind 'midiar'; registered kinds: ",
        ),
        ("data.val_kind=lidar", "data.val_kind='lidar': unknown dataset kind"),
        ("+data.source_module=no_such_module_here", "data.source_module"),
    ],
)
def test_a_value_that_cannot_work_is_refused_naming_its_key(tmp_path, override, needle):
    cfg = compose_train(tmp_path, override)
    with pytest.raises(ConfigError) as error:
        check_training_config(cfg)
    assert needle in str(error.value) and "\n" not in str(error.value)


@pytest.mark.parametrize(
    "override", ["data.image_size=[128,64]", "model.net.levels=5", "trainer.max_steps=-1", "data.seq_len=2"]
)
def test_values_that_work_pass(tmp_path, override):
    check_training_config(compose_train(tmp_path, override))


@pytest.mark.parametrize(
    "switch, dropped, kept",
    [
        ("trainer.enable_progress_bar=false", ProgressBar, ModelSummary),
        ("trainer.enable_model_summary=false", ModelSummary, ProgressBar),
        ("+trainer.enable_checkpointing=false", ModelCheckpoint, ProgressBar),
    ],
)
def test_display_switches_take_effect(tmp_path, switch, dropped, kept):
    cfg = compose_config("train", [switch, f"paths.output_dir={tmp_path}"])
    callbacks = honour_display_switches(cfg.trainer, instantiate_list(cfg.callbacks))
    assert not any(isinstance(c, dropped) for c in callbacks)
    assert any(isinstance(c, kept) for c in callbacks)
    # the Trainer takes them (Lightning refuses a progress-bar callback with the bar switched off)
    import lightning as L

    L.Trainer(
        callbacks=callbacks,
        logger=False,
        **{
            key: cfg.trainer.get(key, True)
            for key in ("enable_progress_bar", "enable_model_summary", "enable_checkpointing")
        },
    )


@pytest.mark.slow
def test_train_refuses_a_bad_value_in_one_line_and_creates_nothing(tmp_path):
    run_dir = tmp_path / "run"
    result = run_script(
        "train.py", "data.seq_len=1", f"hydra.run.dir={run_dir}", "logger=wandb", f"paths.log_dir={tmp_path / 'logs'}"
    )
    assert_user_error(result, "train.py", "data.seq_len=1")
    assert not run_dir.exists()
    assert not (tmp_path / "logs").exists() and not list(tmp_path.rglob("wandb"))
