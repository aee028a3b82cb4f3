"""Streaming the test split through every evaluated model, frame by frame (B = 1, T = 1)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from m4depthu.data.base import DatasetRootError
from m4depthu.data.decode import DecodeError
from m4depthu.evaluation.models import CapturedSample, EvaluatedModel, EvaluationError, _short, trajectory_key
from m4depthu.evaluation.plots import SampleEstimate
from m4depthu.model.stream import frame_at


def sample_targets(num_frames: int, num_samples: int) -> list[int]:
    """``num_samples`` frame positions spread evenly inside ``[0, num_frames)`` (ends excluded)."""
    if num_samples <= 0 or num_frames <= 0:
        return []
    positions = np.linspace(0, num_frames, num_samples + 2)[1:-1]
    return sorted({min(int(p), num_frames - 1) for p in positions})


def _frames(loader: torch.utils.data.DataLoader, max_frames: int | None) -> Iterator[dict[str, Any]]:
    for index, batch in enumerate(loader):
        if max_frames is not None and index >= max_frames:
            return
        yield batch


def stream(
    models: list[EvaluatedModel],
    loader: torch.utils.data.DataLoader,
    num_frames: int,
    device: torch.device,
    num_samples: int = 0,
    progress: bool = True,
    metrics_device: torch.device | None = None,
) -> tuple[int, list[CapturedSample]]:
    """Feed the frames of ``loader`` (B = 1, T = 1, streaming order) to every model.

    The networks run on ``device``; the protocols get the maps on ``metrics_device`` (None = the
    same device). Each model keeps its own temporal state (reset on ``new_traj``) and protocol;
    every frame updates the protocol with ``traj_key`` = its CSV file and ``return_frame_metrics``. The
    first evaluated frame at or after each of ``num_samples`` evenly spread positions is kept for
    the sample pictures (so ``new_traj`` frames, and KITTI's non-evaluated frames, are skipped).

    Returns:
        (number of frames streamed, captured samples).
    """
    targets = sample_targets(num_frames, num_samples)
    samples: list[CapturedSample] = []
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[fps]} frames/s"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )
    count = 0
    with Progress(*columns, disable=not progress) as bar, torch.inference_mode():
        task = bar.add_task("evaluating", total=num_frames, fps="–")
        try:
            for batch in _frames(loader, num_frames):
                if batch["image"].shape[:2] != (1, 1):
                    raise ValueError(
                        f"the test stream must yield B = 1, T = 1 batches, got image {tuple(batch['image'].shape)}"
                    )
                frame = frame_at(batch, 0, device)
                gt_metrics = batch["depth"][:, 0].to(metrics_device or device, non_blocking=True)
                sample_id = str(batch["sample_id"][0])
                key = trajectory_key(sample_id)
                frame_rows = []
                outputs_per_model = []
                for model in models:
                    started = time.perf_counter()
                    outputs, new_traj = model.stream.step(frame)
                    if device.type == "cuda":  # the step's own time, not the queue's
                        torch.cuda.synchronize(device)
                    if not new_traj:  # a trajectory's first frame skips the refiner: another kind of work
                        model.step_seconds.append(time.perf_counter() - started)
                    depth, uncertainty = outputs["depth"], model.stream.evaluated_uncertainty(outputs)
                    if metrics_device is not None:
                        depth, uncertainty = depth.to(metrics_device), uncertainty.to(metrics_device)
                        outputs = {k: v.to(metrics_device) for k, v in outputs.items()}
                    (row,) = model.protocol.update(
                        depth,
                        uncertainty,
                        gt_metrics,
                        new_traj,
                        traj_key=key,
                        return_frame_metrics=True,
                        outputs=outputs,
                    )
                    if row is not None:
                        model.frame_rows.append({"frame": count, "sample_id": sample_id, "trajectory": key, **row})
                    frame_rows.append(row)
                    outputs_per_model.append((depth, uncertainty))
                if targets and count >= targets[0] and frame_rows[0] is not None:
                    targets.pop(0)
                    samples.append(
                        CapturedSample(
                            count,
                            sample_id,
                            batch["image"][0, 0].numpy(),
                            batch["depth"][0, 0, 0].numpy(),
                            [
                                SampleEstimate(
                                    m.label,
                                    d[0, 0].float().cpu().numpy(),
                                    u[0, 0].float().cpu().numpy(),
                                    m.net.uncertainty_mode,
                                )
                                for m, (d, u) in zip(models, outputs_per_model)
                            ],
                        )
                    )
                count += 1
                speed = bar.tasks[0].speed
                bar.update(task, advance=1, fps=f"{speed:.1f}" if speed else "–")
        except (DatasetRootError, DecodeError, FileNotFoundError) as error:
            raise EvaluationError(f"reading frame {count} of the test split failed: {_short(error)}") from error
    return count, samples
