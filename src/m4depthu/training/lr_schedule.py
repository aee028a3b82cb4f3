"""Learning-rate schedules, as factories of ``torch.optim.lr_scheduler.LambdaLR`` stepped once per optimizer step.

The reference trains at a constant learning rate (:func:`constant`). :func:`warmup_cosine` is for
short CPU runs, where a few hundred steps must get far: a linear warm-up to the peak rate, then a
cosine decay that ends the run at ``final_factor`` times the peak (a calm last checkpoint).
"""

from __future__ import annotations

import math

import torch
from torch.optim.lr_scheduler import LambdaLR


def constant(optimizer: torch.optim.Optimizer) -> LambdaLR:
    """The optimizer's own learning rate at every step (the reference)."""
    return LambdaLR(optimizer, lambda step: 1.0)


def warmup_cosine_factor(step: int, warmup_steps: int, total_steps: int, final_factor: float) -> float:
    """Multiplier of the peak learning rate before optimizer step ``step`` (0-based).

    Linear from ``1 / (warmup_steps + 1)`` to 1 over the first ``warmup_steps`` steps, then a
    half cosine from 1 down to ``final_factor`` at ``total_steps``; ``final_factor`` after it.
    """
    if step < warmup_steps:
        return (step + 1) / (warmup_steps + 1)
    if step >= total_steps:
        return final_factor
    progress = (step - warmup_steps) / max(total_steps - warmup_steps, 1)
    return final_factor + (1.0 - final_factor) * 0.5 * (1.0 + math.cos(math.pi * progress))


def warmup_cosine(
    optimizer: torch.optim.Optimizer, warmup_steps: int, total_steps: int, final_factor: float = 0.05
) -> LambdaLR:
    """Linear warm-up then cosine decay (see :func:`warmup_cosine_factor`).

    Args:
        optimizer: the optimizer whose learning rate is the peak rate.
        warmup_steps: steps of linear warm-up (>= 0).
        total_steps: the step at which the decay reaches ``final_factor`` (usually ``trainer.max_steps``);
            a run shorter than the warm-up (a quick ``trainer.max_steps=2``) warms up over
            ``total_steps - 1`` steps instead.
        final_factor: the last learning rate as a fraction of the peak, in [0, 1].
    """
    if warmup_steps < 0 or total_steps < 1:
        raise ValueError(
            f"warmup_cosine: need warmup_steps >= 0 and total_steps >= 1, got {warmup_steps}, {total_steps}"
        )
    warmup_steps = min(warmup_steps, total_steps - 1)
    if not 0.0 <= final_factor <= 1.0:
        raise ValueError(f"warmup_cosine: final_factor must lie in [0, 1], got {final_factor}")
    return LambdaLR(optimizer, lambda step: warmup_cosine_factor(step, warmup_steps, total_steps, final_factor))
