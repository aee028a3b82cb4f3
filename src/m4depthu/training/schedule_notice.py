"""What train.py says about the schedule a run trains with, when its data option declares none."""

from __future__ import annotations

from omegaconf import DictConfig

from m4depthu.config_resolvers import DEFAULT_SCHEDULE


def hydra_choices() -> dict[str, str]:
    """The options of this Hydra run (``runtime.choices``), empty outside one."""
    from hydra.core.hydra_config import HydraConfig

    return dict(HydraConfig.get().runtime.choices) if HydraConfig.initialized() else {}


def schedule_notice(cfg: DictConfig, chosen: str | None = None, data: str | None = None) -> str | None:
    """One line when the training set declares no schedule (``data.schedule``) and the run trains
    with schedule/default.yaml; None when it declares one or another schedule was chosen.

    Args:
        chosen, data: the ``schedule`` and ``data`` options the composition chose (train.py: Hydra's
            ``runtime.choices``, :func:`hydra_choices`); None = unknown (the default schedule).
    """
    declared = (cfg.get("data") or {}).get("schedule")
    if declared is not None or chosen not in (None, DEFAULT_SCHEDULE):
        return None
    data = data or (cfg.get("data") or {}).get("kind")
    steps = (cfg.get("trainer") or {}).get("max_steps")
    lr = ((cfg.get("model") or {}).get("optimizer") or {}).get("lr")
    return (
        f"data={data} declares no schedule (data.schedule): training with schedule/{DEFAULT_SCHEDULE}.yaml, "
        f"the reference's constant learning rate ({lr:g}) for trainer.max_steps={steps} "
        "(docs/training.md, 'Schedules'; schedule=<name> or data.schedule in the data option chooses another)"
        if isinstance(lr, (int, float))
        else f"data={data} declares no schedule (data.schedule): training with schedule/{DEFAULT_SCHEDULE}.yaml"
    )
