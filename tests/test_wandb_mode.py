"""wandb offline by default, online when asked (``logger.wandb.offline=false`` or ``WANDB_MODE``).
No run is started: ``wandb.init`` is replaced by a recorder of the mode it would start in."""

from __future__ import annotations

import os

import hydra
import pytest

from m4depthu.training.run import offline_by_default
from tests.helpers import compose_config


@pytest.fixture
def wandb_init(monkeypatch):
    """Records ``WANDB_MODE`` and the keyword arguments of each ``wandb.init`` call."""
    import wandb

    calls = []

    def init(**kwargs):
        calls.append((os.environ.get("WANDB_MODE"), kwargs))
        return object()

    monkeypatch.setattr(wandb, "init", init)
    monkeypatch.setattr(wandb, "run", None)
    return calls


def started_mode(overrides: list[str], calls, output_dir) -> str | None:
    """Compose train.yaml, set the mode as train.py does, build the wandb logger and touch its
    experiment: the ``WANDB_MODE`` that wandb.init would read (no mode is passed explicitly)."""
    cfg = compose_config("train", [*overrides, f"paths.output_dir={output_dir}"])
    offline_by_default(cfg)
    logger = hydra.utils.instantiate(cfg.logger.wandb)
    logger.experiment  # noqa: B018 - what wandb.init sees
    mode, kwargs = calls[-1]
    assert "mode" not in kwargs
    return mode


# "dryrun": what Lightning's WandbLogger(offline=True) sets, wandb's name for offline.
@pytest.mark.parametrize(
    ("env", "overrides", "expected"),
    [
        (None, [], "dryrun"),  # the default: offline, nothing leaves the machine
        (None, ["logger.wandb.offline=false"], None),  # online (wandb's own default)
        ("offline", ["logger.wandb.offline=false"], "online"),  # the command line wins over WANDB_MODE
        ("online", [], "online"),  # the user's WANDB_MODE
        ("disabled", [], "disabled"),  # likewise
        ("online", ["logger.wandb.offline=true"], "dryrun"),  # the command line wins
    ],
)
def test_wandb_starts_in_the_mode_asked_for(monkeypatch, tmp_path, wandb_init, env, overrides, expected):
    if env is None:
        monkeypatch.delenv("WANDB_MODE", raising=False)
    else:
        monkeypatch.setenv("WANDB_MODE", env)
    assert started_mode(overrides, wandb_init, tmp_path) == expected


def test_without_a_wandb_logger_wandb_is_still_kept_offline(monkeypatch):
    monkeypatch.delenv("WANDB_MODE", raising=False)
    offline_by_default(compose_config("train", ["logger=csv"]))
    assert os.environ["WANDB_MODE"] == "offline"


def test_the_default_config_says_offline_and_an_override_online(monkeypatch):
    monkeypatch.delenv("WANDB_MODE", raising=False)
    assert compose_config("train").logger.wandb.offline is True
    assert compose_config("train", ["logger.wandb.offline=false"]).logger.wandb.offline is False
    monkeypatch.setenv("WANDB_MODE", "online")
    assert compose_config("train").logger.wandb.offline is False
