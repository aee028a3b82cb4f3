"""OmegaConf resolvers used by conf/ (imported by every entry point before Hydra composes)."""

from __future__ import annotations

import os

from omegaconf import OmegaConf

from m4depthu.run_folders import unique_run_dir


def folder_name(text: str, limit: int = 120) -> str:
    """A safe, bounded folder name for a sweep job (resolver ``m4depthu_dirname``)."""
    return text.replace("/", "_")[:limit] or "default"


def _multirun_job():
    """Hydra's config of the running job if it is one job of a multirun (``-m``), else None
    (a single run, or no Hydra at all: tests composing configs, the Python API)."""
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        hydra_cfg = HydraConfig.get()
    except (ImportError, ValueError):
        return None
    return hydra_cfg if hydra_cfg.mode == RunMode.MULTIRUN else None


def run_name(task_name: str) -> str:
    """The logger's run name (resolver ``m4depthu_run_name``): the task for a single run; for each
    job of a multirun, ``<task>/<job number>_<its overrides>``, the name of its sweep folder, so
    that every job of a sweep is a run of its own (``train/1_loss.beta=0.02``)."""
    job = _multirun_job()
    if job is None:
        return task_name
    return f"{task_name}/{job.job.num}_{folder_name(job.job.override_dirname)}"


def run_group(task_name: str) -> str | None:
    """The logger's run group (resolver ``m4depthu_run_group``): the jobs of one multirun share
    ``<task>/<sweep time>``; a single run has none."""
    job = _multirun_job()
    if job is None:
        return None
    from pathlib import Path

    return f"{task_name}/{Path(job.sweep.dir).name}"


#: ``WANDB_MODE`` values that mean offline (``dryrun``: wandb's older name, which Lightning sets).
WANDB_OFFLINE_MODES = ("offline", "dryrun")


def wandb_offline() -> bool:
    """``logger.wandb.offline``'s default (resolver ``m4depthu_wandb_offline``): offline unless the
    user's ``WANDB_MODE`` says otherwise (``online``; ``disabled``, which then turns wandb off).
    An explicit ``logger.wandb.offline=true|false`` replaces it (m4depthu.loggers.configure_wandb_mode)."""
    return os.environ.get("WANDB_MODE", "offline").strip().lower() in WANDB_OFFLINE_MODES


#: The schedule of a training set whose data option declares none (``data.schedule``): the reference's
#: constant learning rate with trainer/default.yaml's steps (conf/schedule/default.yaml).
DEFAULT_SCHEDULE: str = "default"


def declared_schedule(data_option: str) -> str:
    """The schedule a data option declares in its ``schedule`` key (resolver ``m4depthu_data_schedule``,
    train.yaml's defaults list: ``schedule: ${m4depthu_data_schedule:${data}}``).

    :data:`DEFAULT_SCHEDULE` where the option declares none, or names one that ``conf/schedule/`` does
    not have (train.py then says which schedule it runs: training/startup.py). Outside a Hydra
    composition it returns the default.
    """
    from hydra.core.global_hydra import GlobalHydra

    hydra = GlobalHydra.instance()
    if not hydra.is_initialized():
        return DEFAULT_SCHEDULE
    loader = hydra.config_loader()
    try:
        loaded = loader.repository.load_config(f"data/{data_option}")  # type: ignore[attr-defined]
    except Exception:  # noqa: BLE001 - a missing option is reported by Hydra itself, with the options
        return DEFAULT_SCHEDULE
    declared = None if loaded is None else loaded.config.get("schedule")
    if declared is None or str(declared) not in loader.get_group_options("schedule"):
        return DEFAULT_SCHEDULE
    return str(declared)


def value_or(value: object, fallback: str) -> object:
    """``value`` unless it is null or empty, else ``fallback`` (resolver ``m4depthu_or``: predict.py's
    ``hydra.run.dir`` is its ``output_dir``, or outputs/predict/<date>/<time> where that is null)."""
    return fallback if value is None or value == "" else value


OmegaConf.register_new_resolver("m4depthu_dirname", folder_name, replace=True)
OmegaConf.register_new_resolver("m4depthu_run_name", run_name, replace=True)
OmegaConf.register_new_resolver("m4depthu_run_group", run_group, replace=True)
OmegaConf.register_new_resolver("m4depthu_wandb_offline", wandb_offline, replace=True)
OmegaConf.register_new_resolver("m4depthu_data_schedule", declared_schedule, replace=True)
OmegaConf.register_new_resolver("m4depthu_or", value_or, replace=True)
OmegaConf.register_new_resolver("m4depthu_unique_dir", unique_run_dir, replace=True)
