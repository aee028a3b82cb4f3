"""The constant-depth baseline: the scored ground truth's median everywhere, by hand."""

from __future__ import annotations

import math

import pytest
import torch

from m4depthu.evaluation.constant_baseline import constant_depth_baseline, wants_constant_baseline
from m4depthu.evaluation.protocol import EvaluationRules


def test_the_median_of_the_scored_frames_and_its_metrics_by_hand():
    first = torch.full((1, 1, 2, 2), 9.0)  # new_traj: not scored, must not move the median
    second = torch.tensor([[[[1.0, 2.0], [0.0, 4.0]]]])  # 0: a hole
    third = torch.tensor([[[[2.0, 2.0], [4.0, 100.0]]]])  # 100 m: beyond the 80 m cap, not scored
    stream = [(first, True), (second, False), (third, False)]
    result = constant_depth_baseline(stream, EvaluationRules(sparse=False))
    assert result["depth_m"] == 2.0  # scored: 1, 2, 4, 2, 2, 4 -> lower median 2
    # AbsRel per image, then averaged: (1/1 + 0 + 2/4) / 3 and (0 + 0 + 2/4) / 3
    assert result["AbsRel"] == pytest.approx(((1 + 0 + 0.5) / 3 + (0 + 0 + 0.5) / 3) / 2)
    delta = ((1 / 3) + (2 / 3)) / 2  # within 1.25: 1 of (1, 2, 4), 2 of (2, 2, 4)
    assert result["Delta1"] == pytest.approx(delta)
    assert result["num_images"] == 2 and "AuSE_AbsRel" not in result


def test_no_scored_pixel_gives_no_metrics_and_the_switch_is_checked():
    result = constant_depth_baseline([(torch.zeros(1, 1, 2, 2), False)], EvaluationRules(sparse=False))
    assert math.isnan(result["depth_m"]) and "AbsRel" not in result
    assert wants_constant_baseline("auto", 100) and not wants_constant_baseline("auto", 10**6)
    assert wants_constant_baseline(True, 10**6) and not wants_constant_baseline(False, 1)
    with pytest.raises(ValueError, match="constant_baseline='yes'"):
        wants_constant_baseline("yes", 1)
