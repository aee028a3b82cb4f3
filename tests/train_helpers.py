"""Composing the real configs with tiny overrides for training tests."""

from __future__ import annotations

from pathlib import Path

from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, open_dict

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
    "model.picture_every_n_steps=0",
]


def compose_train(tmp_path: Path, *overrides: str, name: str = "train") -> DictConfig:
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(name, overrides=[*TINY, *overrides])
    with open_dict(cfg):
        cfg.paths.output_dir = str(tmp_path)
        cfg.paths.log_dir = str(tmp_path / "logs")
        cfg.paths.cache_dir = str(REPO / "data_cache")
    return cfg
