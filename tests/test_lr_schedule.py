"""Learning-rate schedules: hand-computed factors, the configs, and stepping inside training."""

from __future__ import annotations

import math

import pytest
import torch

from m4depthu.training.lr_schedule import constant, warmup_cosine, warmup_cosine_factor


def test_warmup_cosine_factors_by_hand():
    f = lambda s: warmup_cosine_factor(s, warmup_steps=3, total_steps=13, final_factor=0.1)  # noqa: E731
    assert [f(s) for s in range(3)] == [0.25, 0.5, 0.75]
    assert f(3) == pytest.approx(1.0)
    assert f(8) == pytest.approx(0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * 0.5)))  # halfway: 0.55
    assert f(8) == pytest.approx(0.55)
    assert f(13) == f(50) == 0.1


def rates(lr: float, make_scheduler, steps: int) -> list[float]:
    """The learning rate of each of ``steps`` optimizer steps under ``make_scheduler(optimizer)``."""
    opt = torch.optim.SGD([torch.nn.Parameter(torch.zeros(1))], lr=lr)
    sched = make_scheduler(opt)
    out = []
    for _ in range(steps):
        out.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    return out


def test_schedulers_drive_the_optimizer_rate():
    schedule = rates(2.0, lambda opt: warmup_cosine(opt, warmup_steps=1, total_steps=3, final_factor=0.0), 4)
    assert schedule == pytest.approx([1.0, 2.0, 1.0, 0.0])
    assert rates(0.3, constant, 3) == [0.3, 0.3, 0.3]


def test_bad_schedule_arguments_are_refused():
    opt = torch.optim.SGD([torch.nn.Parameter(torch.zeros(1))], lr=1.0)
    with pytest.raises(ValueError, match="warmup_steps"):
        warmup_cosine(opt, warmup_steps=-1, total_steps=10)
    with pytest.raises(ValueError, match="total_steps"):
        warmup_cosine(opt, warmup_steps=3, total_steps=0)
    with pytest.raises(ValueError, match="final_factor"):
        warmup_cosine(opt, warmup_steps=1, total_steps=10, final_factor=1.5)


def test_a_run_shorter_than_the_warm_up_still_reaches_the_peak():
    schedule = rates(1.0, lambda opt: warmup_cosine(opt, warmup_steps=30, total_steps=2, final_factor=0.0), 2)
    assert schedule == pytest.approx([0.5, 1.0])
