"""The constant-depth baseline: the Eigen metrics of one depth, the test split's median, everywhere.

A model that does not beat it has learned nothing about the scene that a single number does not
hold. The constant is the median of the ground truth the protocol scores (the frames it scores,
pixels inside (min_depth, max_depth)), taken on at most :data:`MEDIAN_PIXELS_PER_FRAME` pixels
of each frame (a regular subsample); the metrics are then those of the same protocol, on every
scored pixel. It has no uncertainty: its AuSE is not defined and not reported. The constant uses
the ground truth of the split it is scored on, so it is an optimistic baseline.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch

from m4depthu.evaluation.protocol import EvaluationProtocol, EvaluationRules
from m4depthu.metrics.tables import plain_metrics

#: Ground-truth pixels of each scored frame that the median is taken on, at most.
MEDIAN_PIXELS_PER_FRAME: int = 4096
#: ``constant_baseline=auto`` computes the baseline for test streams of at most this many frames (it
#: reads the split's ground truth twice more).
AUTO_MAX_FRAMES: int = 5000
#: The metrics the baseline reports (those of a depth map without uncertainty).
CONSTANT_METRICS: tuple[str, ...] = ("AbsRel", "SqRel", "RMSE", "RMSE_log", "Delta1", "Delta2", "Delta3", "num_images")


def wants_constant_baseline(setting: object, num_frames: int) -> bool:
    """``constant_baseline``: true, false, or ``auto`` (streams up to :data:`AUTO_MAX_FRAMES` frames)."""
    if setting in (True, False):
        return bool(setting)
    if setting == "auto" or setting is None:
        return num_frames <= AUTO_MAX_FRAMES
    raise ValueError(f"constant_baseline={setting!r}: expected true, false or auto")


def constant_label(depth_m: float) -> str:
    """The table row of the baseline."""
    return f"constant depth {depth_m:.3g} m (the split's median)"


def constant_depth_baseline(
    depths: Iterable[tuple[torch.Tensor, bool]] | list[tuple[torch.Tensor, bool]], rules: EvaluationRules
) -> dict[str, float]:
    """The metrics of the median ground-truth depth predicted everywhere.

    Args:
        depths: the stream's ground truth in order, ``(depth (1, 1, H, W) metres, new_traj)`` per
            frame; iterated twice (a list, or a re-iterable such as :func:`stream_depths`).
        rules: the split's evaluation rules (which frames and pixels are scored).

    Returns:
        ``{"depth_m": the constant, "AbsRel": ..., ...}`` (:data:`CONSTANT_METRICS`); ``depth_m`` NaN
        and no metrics when no pixel is scored.
    """
    protocol = EvaluationProtocol.for_source(rules)  # its frame selection and depth range, then its metrics
    samples = []
    for i, (depth, new_traj) in enumerate(depths):
        scored, _ = protocol._select_frame(i, bool(new_traj))
        if scored:
            values = depth[(depth > protocol.min_depth) & (depth < protocol.max_depth)]
            samples.append(values[:: max(1, values.numel() // MEDIAN_PIXELS_PER_FRAME)].float())
    pooled = torch.cat(samples) if samples else torch.empty(0)
    if pooled.numel() == 0:
        return {"depth_m": float("nan")}
    constant = float(pooled.median())
    for depth, new_traj in depths:
        protocol.update(torch.full_like(depth, constant), torch.ones_like(depth), depth, bool(new_traj))
    metrics = plain_metrics(protocol.compute())
    return {"depth_m": constant, **{k: metrics[k] for k in CONSTANT_METRICS if k in metrics}}


class stream_depths:  # noqa: N801 - a re-iterable view, used like a function
    """The ground truth of a :class:`~m4depthu.data.windows.StreamingDataset`, re-iterable:
    ``(depth (1, 1, H, W), new_traj)`` per frame, in the stream's order (up to ``max_frames``)."""

    def __init__(self, dataset, max_frames: int | None = None) -> None:
        self.dataset = dataset
        self.count = len(dataset) if max_frames is None else min(len(dataset), int(max_frames))

    def __iter__(self):
        source = self.dataset.source
        for trajectory, row in self.dataset.rows[: self.count]:
            _, depth = source.frame(trajectory, row, evaluation=self.dataset.evaluation)
            yield torch.from_numpy(depth.copy())[None, None], source.new_traj(trajectory, row)
