"""Shared test helpers: repository paths, composing the real configs with tiny overrides, a tiny network."""

from __future__ import annotations

from pathlib import Path

from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, open_dict

import m4depthu.config_resolvers  # noqa: F401 - resolvers that train.yaml's defaults list uses

REPO = Path(__file__).resolve().parents[1]
CONF = REPO / "conf"

# Small and fast: 64x64 synthetic frames, CSV logs, no progress bars.
TINY = [
    "logger=csv",
    "data.image_size=[64,64]",
    "data.num_workers=0",
    "data.batch_size=2",
    "trainer.enable_progress_bar=false",
    "trainer.enable_model_summary=false",
    "trainer.log_every_n_steps=1",
    "~callbacks.progress_bar",
    "~callbacks.model_summary",
    "model.picture_every_n_steps=0",
]


def compose_config(name: str, overrides: list[str] | tuple[str, ...] = (), **kwargs) -> DictConfig:
    """conf/<name>.yaml (train, eval, predict) composed with ``overrides``, as the script would."""
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(name, overrides=list(overrides), **kwargs)


def compose_train(tmp_path: Path, *overrides: str, name: str = "train") -> DictConfig:
    """``compose_config(name)`` with the TINY overrides and every output under ``tmp_path``."""
    cfg = compose_config(name, [*TINY, *overrides])
    with open_dict(cfg):
        cfg.paths.output_dir = str(tmp_path)
        cfg.paths.log_dir = str(tmp_path / "logs")
        cfg.paths.cache_dir = str(REPO / "data_cache")
    return cfg


def tiny_net(levels: int = 4, mode: str = "relative", seed: int = 0):
    """A small random M4DepthU in eval mode: 4 levels take 64x64 inputs (encoder channels 8, 8, 8, 16...)."""
    import torch

    from m4depthu.model import M4DepthU

    torch.manual_seed(seed)
    channels = (8, 8, 8, 16, 16, 16)[:levels]
    return M4DepthU(levels=levels, encoder_channels=channels, uncertainty_mode=mode).eval()
