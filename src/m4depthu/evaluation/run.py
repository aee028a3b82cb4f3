"""``evaluate(cfg)``: what ``python eval.py`` does, callable from tests with a composed config.

One or two checkpoints are rebuilt from their stored network configuration and stream the data
module's test split frame by frame (T = 1, B = 1, temporal state reset on ``new_traj``) into one
:class:`EvaluationProtocol` each — the same code as the validation/test of training. Results are
written into ``cfg.paths.output_dir`` (docs/evaluation.md lists the files), each file atomically.
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import hydra
import numpy as np
import pandas as pd
import torch
from omegaconf import DictConfig, OmegaConf
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from m4depthu.uncertainty_mode import UncertaintyMode
from m4depthu.errors import UserError
from m4depthu.data.base import DatasetRootError
from m4depthu.data.csv_split import SplitError
from m4depthu.data.decode import DecodeError
from m4depthu.evaluation.plots import CURVE_METRICS, SampleEstimate, plot_curves, plot_sample
from m4depthu.evaluation.protocol import EvaluationProtocol
from m4depthu.inference.precision import set_refiner_precision
from m4depthu.metrics.depth import EIGEN_METRIC_NAMES
from m4depthu.model.checkpoint import CheckpointError, load_network, read_checkpoint
from m4depthu.model.network import M4DepthU
from m4depthu.model.stream import DepthStream, frame_at
from m4depthu.result_files import write_json, write_text as write_text_atomic
from m4depthu.metrics.tables import markdown_table, plain_metrics, print_table

#: Table I labels of the two uncertainty strategies.
METHOD_LABELS: dict[str, str] = {mode.value: mode.method_label for mode in UncertaintyMode}


class EvaluationError(UserError, RuntimeError):
    """A problem the user must fix (checkpoint, dataset, option); eval.py prints only the message."""


@dataclass
class EvaluatedModel:
    """One checkpoint being evaluated: its network, protocol and stream (temporal state)."""

    label: str
    ckpt_path: Path
    net: M4DepthU
    protocol: EvaluationProtocol
    run_config: dict[str, Any] | None
    precision: str = "float32"
    frame_rows: list[dict[str, Any]] = field(default_factory=list)
    stream: DepthStream = field(init=False)

    def __post_init__(self) -> None:
        self.stream = DepthStream(self.net)


@dataclass
class CapturedSample:
    """A frame kept for the sample pictures (CPU arrays)."""

    frame_index: int
    sample_id: str
    image: np.ndarray  # (3, H, W) [0, 1]
    depth_gt: np.ndarray  # (H, W) m
    estimates: list[SampleEstimate]


# ------------------------------------------------------------------------------------ helpers
def resolve_device(name: str) -> torch.device:
    """``"auto"`` → cuda if available else cpu; otherwise a torch device string (checked)."""
    if name in (None, "", "auto"):
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except RuntimeError as error:
        raise EvaluationError(f"device={name!r} is not a device (use auto, cpu, cuda or cuda:N)") from error
    if device.type == "cuda" and not torch.cuda.is_available():
        raise EvaluationError(f"device={name!r} but CUDA is not available on this machine (use device=cpu or auto)")
    return device


def trajectory_key(sample_id: str) -> str:
    """The CSV file of a frame: ``"<csv path>:<row>"`` → ``"<csv path>"``."""
    csv_path, sep, row = sample_id.rpartition(":")
    if not sep or not row.isdigit():
        raise ValueError(f"sample_id {sample_id!r} is not '<csv path>:<row>'")
    return csv_path


def method_labels(modes: list[str], paths: list[Path], precisions: list[str] | None = None) -> list[str]:
    """Table I labels from the uncertainty modes (plus the precision when it is not float32),
    made unique with the file name if needed."""
    labels = [METHOD_LABELS.get(m, f"M4Depth+U ({m})") for m in modes]
    if precisions is not None:
        labels = [label if p == "float32" else f"{label} {p}" for label, p in zip(labels, precisions)]
    if len(set(labels)) < len(labels):
        labels = [f"{label} ({p.stem})" for label, p in zip(labels, paths)]
    if len(set(labels)) < len(labels):
        labels = [f"{label} #{k + 1}" for k, label in enumerate(labels)]
    return labels


def sample_targets(num_frames: int, num_samples: int) -> list[int]:
    """``num_samples`` frame positions spread evenly inside ``[0, num_frames)`` (ends excluded)."""
    if num_samples <= 0 or num_frames <= 0:
        return []
    positions = np.linspace(0, num_frames, num_samples + 2)[1:-1]
    return sorted({min(int(p), num_frames - 1) for p in positions})


def _short(error: BaseException) -> str:
    """The message of a data error, without the worker traceback a DataLoader worker adds."""
    text = str(error).strip()
    if "Original Traceback" in text:
        text = text.splitlines()[-1]
    return text


def _hydra_choice(group: str) -> str | None:
    try:
        from hydra.core.hydra_config import HydraConfig

        return HydraConfig.get().runtime.choices.get(group)
    except Exception:  # noqa: BLE001 - not under @hydra.main (e.g. compose API in tests)
        return None


def _training_split(run_config: dict[str, Any] | None) -> str | None:
    """``data.train_split`` of the training run stored in a training checkpoint (None otherwise)."""
    data = (run_config or {}).get("data")
    return str(data.get("train_split")) if isinstance(data, dict) and data.get("train_split") else None


# ---------------------------------------------------------------------------------- loading
def load_models(cfg: DictConfig, device: torch.device, dataset_name: str, metrics_device: torch.device | None = None) -> list[EvaluatedModel]:
    """Rebuild the network(s) of ``ckpt_path`` (and ``compare_ckpt_path``) on ``device``, with
    their protocols on ``metrics_device`` (default ``device``)."""
    if OmegaConf.is_missing(cfg, "ckpt_path") or cfg.get("ckpt_path") in (None, ""):
        raise EvaluationError("ckpt_path is not set: python eval.py ckpt_path=<checkpoint file> [data=<set>]")
    paths = [Path(str(cfg.ckpt_path))]
    if cfg.get("compare_ckpt_path"):
        paths.append(Path(str(cfg.compare_ckpt_path)))
    protocol_cfg = cfg.get("protocol")
    protocol_kwargs = OmegaConf.to_container(protocol_cfg, resolve=True) if isinstance(protocol_cfg, DictConfig) else {}
    if protocol_cfg is not None and not isinstance(protocol_cfg, DictConfig):
        raise EvaluationError(f"protocol must be a mapping of EvaluationProtocol options, got {protocol_cfg!r}")
    precision = str(cfg.get("precision") or "float32")
    precisions = [precision, str(cfg.get("compare_precision") or precision)][: len(paths)]
    nets, run_configs = [], []
    for key, path, net_precision in zip(("ckpt_path", "compare_ckpt_path"), paths, precisions):
        try:
            checkpoint = read_checkpoint(path)
            net = load_network(path, map_location=device)
        except CheckpointError as error:
            raise EvaluationError(f"{key}={path}: {error}") from error
        try:
            nets.append(set_refiner_precision(net, net_precision))
        except ValueError as error:
            raise EvaluationError(f"{'precision' if key == 'ckpt_path' else 'compare_precision'}: {error}") from error
        run_configs.append(checkpoint["m4depthu"].get("run_config"))
    labels = method_labels([n.uncertainty_mode for n in nets], paths, precisions)
    models = []
    for label, path, net, run_config, net_precision in zip(labels, paths, nets, run_configs, precisions):
        try:
            protocol = EvaluationProtocol.from_dataset_name(dataset_name, **protocol_kwargs)
        except TypeError as error:
            raise EvaluationError(f"protocol={protocol_kwargs}: {error}") from error
        models.append(EvaluatedModel(label, path, net, protocol.to(metrics_device or device), run_config, net_precision))
    return models


def build_test_dataset(data_cfg: DictConfig) -> Any:
    """Instantiate the data module of ``data_cfg`` and set up its test stream (dataset)."""
    try:
        datamodule = hydra.utils.instantiate(data_cfg)
        datamodule.setup("test")
    except (DatasetRootError, SplitError, DecodeError, FileNotFoundError) as error:
        raise EvaluationError(f"dataset not available ({data_cfg.get('kind')}, test split {data_cfg.get('test_split')}): {_short(error)}") from error
    except ValueError as error:
        raise EvaluationError(f"invalid data configuration: {error}") from error
    return datamodule


def _frames(loader: torch.utils.data.DataLoader, max_frames: int | None) -> Iterator[dict[str, Any]]:
    for index, batch in enumerate(loader):
        if max_frames is not None and index >= max_frames:
            return
        yield batch


# -------------------------------------------------------------------------------- streaming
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
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
        TextColumn("{task.fields[fps]} frames/s"), TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
    )
    count = 0
    with Progress(*columns, disable=not progress) as bar, torch.inference_mode():
        task = bar.add_task("evaluating", total=num_frames, fps="–")
        try:
            for batch in _frames(loader, num_frames):
                if batch["image"].shape[:2] != (1, 1):
                    raise ValueError(f"the test stream must yield B = 1, T = 1 batches, got image {tuple(batch['image'].shape)}")
                frame = frame_at(batch, 0, device)
                gt_metrics = batch["depth"][:, 0].to(metrics_device or device, non_blocking=True)
                sample_id = str(batch["sample_id"][0])
                key = trajectory_key(sample_id)
                frame_rows = []
                outputs_per_model = []
                for model in models:
                    outputs, new_traj = model.stream.step(frame)
                    depth, uncertainty = outputs["depth"], model.stream.evaluated_uncertainty(outputs)
                    if metrics_device is not None:
                        depth, uncertainty = depth.to(metrics_device), uncertainty.to(metrics_device)
                    (row,) = model.protocol.update(depth, uncertainty, gt_metrics, new_traj, traj_key=key, return_frame_metrics=True)
                    if row is not None:
                        model.frame_rows.append({"frame": count, "sample_id": sample_id, "trajectory": key, **row})
                    frame_rows.append(row)
                    outputs_per_model.append((depth, uncertainty))
                if targets and count >= targets[0] and frame_rows[0] is not None:
                    targets.pop(0)
                    samples.append(CapturedSample(
                        count, sample_id, batch["image"][0, 0].numpy(), batch["depth"][0, 0, 0].numpy(),
                        [SampleEstimate(m.label, d[0, 0].float().cpu().numpy(), u[0, 0].float().cpu().numpy(), m.net.uncertainty_mode)
                         for m, (d, u) in zip(models, outputs_per_model)],
                    ))
                count += 1
                speed = bar.tasks[0].speed
                bar.update(task, advance=1, fps=f"{speed:.1f}" if speed else "–")
        except (DatasetRootError, DecodeError, FileNotFoundError) as error:
            raise EvaluationError(f"reading frame {count} of the test split failed: {_short(error)}") from error
    return count, samples


# ---------------------------------------------------------------------------------- writing
def _csv_text(rows: list[dict[str, Any]], columns: list[str]) -> str:
    buffer = io.StringIO()
    pd.DataFrame(rows, columns=columns).to_csv(buffer, index=False, float_format="%.8g")
    return buffer.getvalue()


def per_trajectory_rows(models: list[EvaluatedModel]) -> list[dict[str, Any]]:
    """One row per (method, trajectory CSV) with its Eigen metrics and ``num_images``."""
    rows = []
    for model in models:
        for key, metrics in model.protocol.compute_per_trajectory().items():
            rows.append({"method": model.label, "trajectory": key, **plain_metrics(metrics)})
    return rows


def write_results(
    output_dir: Path,
    models: list[EvaluatedModel],
    results: Mapping[str, Mapping[str, float]],
    meta: dict[str, Any],
    samples: list[CapturedSample],
    per_frame: bool,
    plots: bool,
    title: str,
) -> list[Path]:
    """Write every result file (atomically); returns the paths written."""
    written: list[Path] = []

    def text(name: str, content: str) -> None:
        write_text_atomic(output_dir / name, content)
        written.append(output_dir / name)

    summary = dict(meta)
    summary["methods"] = {
        m.label: {
            "checkpoint": str(m.ckpt_path),
            "uncertainty_mode": m.net.uncertainty_mode,
            "precision": m.precision,
            "trained_on": _training_split(m.run_config),
            "metrics": dict(results[m.label]),
        }
        for m in models
    }
    write_json(output_dir / "metrics.json", summary)
    written.append(output_dir / "metrics.json")
    text("metrics.md", f"## {title}\n\n" + markdown_table(results))

    metric_columns = [*EIGEN_METRIC_NAMES, "num_images"]
    text("per_trajectory.csv", _csv_text(per_trajectory_rows(models), ["method", "trajectory", *metric_columns]))
    if per_frame:
        rows = [{"method": m.label, **r} for m in models for r in m.frame_rows]
        text("per_frame.csv", _csv_text(rows, ["method", "frame", "sample_id", "trajectory", *EIGEN_METRIC_NAMES, "ause"]))

    curves = {m.label: m.protocol.sparsification_curves() for m in models}
    curve_rows = []
    for label, per_metric in curves.items():
        for metric, c in per_metric.items():
            frac, unc, ora = (c[k].double().cpu().numpy() for k in ("fraction", "uncertainty", "oracle"))
            curve_rows += [
                {"method": label, "metric": metric, "fraction": f, "uncertainty": u, "oracle": o, "error": u - o}
                for f, u, o in zip(frac, unc, ora)
            ]
    text("sparsification_curves.csv", _csv_text(curve_rows, ["method", "metric", "fraction", "uncertainty", "oracle", "error"]))

    if plots:
        for metric, (_, _, ause_key) in CURVE_METRICS.items():
            usable = {label: c[metric] for label, c in curves.items() if not math.isnan(results[label].get(ause_key, math.nan))}
            if not usable:
                print(f"note: no sparsification plot for {metric} (fewer than 999 AuSE pixels)")
                continue
            path = output_dir / f"sparsification_{metric}.png"
            plot_curves(usable, {label: results[label][ause_key] for label in usable}, metric, path, title)
            written.append(path)
        for k, sample in enumerate(samples):
            path = output_dir / "samples" / f"sample_{k:02d}_frame{sample.frame_index:06d}.png"
            plot_sample(sample.image, sample.depth_gt, sample.estimates, path, f"{title} — frame {sample.frame_index}: {sample.sample_id}")
            written.append(path)
    return written


# ------------------------------------------------------------------------------------- main
def evaluate(cfg: DictConfig) -> dict[str, dict[str, float]]:
    """Evaluate ``cfg.ckpt_path`` (and ``cfg.compare_ckpt_path``) on ``cfg.data``'s test split.

    Returns:
        ``{method label: {metric: value}}`` (the rows of metrics.md).

    Raises:
        EvaluationError: missing/invalid checkpoint, missing dataset, invalid option.
    """
    max_frames = cfg.get("max_frames")
    if max_frames is not None and (not isinstance(max_frames, int) or max_frames < 1):
        raise EvaluationError(f"max_frames must be a positive integer or null, got {max_frames!r}")
    device = resolve_device(str(cfg.get("device", "auto")))
    metrics_device = resolve_device(str(cfg.metrics_device)) if cfg.get("metrics_device") else None
    if metrics_device == device:
        metrics_device = None
    dataset_name = str(cfg.get("dataset_name") or cfg.data.get("kind") or _hydra_choice("data") or "")
    if not dataset_name:
        raise EvaluationError("cannot tell the protocol rules: set dataset_name (e.g. midair, kitti, tartanair)")
    models = load_models(cfg, device, dataset_name, metrics_device)
    datamodule = build_test_dataset(cfg.data)
    dataset = datamodule.test_dataset
    height, width = dataset.source.size
    for model in models:
        multiple = 2 ** model.net.config.levels
        if height % multiple or width % multiple:
            raise EvaluationError(
                f"data.image_size={[height, width]} is not a multiple of 2^levels = {multiple} "
                f"required by the network of {model.ckpt_path}"
            )
    loader = datamodule.test_dataloader()
    num_frames = len(dataset) if max_frames is None else min(len(dataset), max_frames)
    set_name = _hydra_choice("data") or dataset_name
    title = f"{set_name} — {cfg.data.get('test_split')}"
    print(f"evaluating {', '.join(f'{m.label} ({m.ckpt_path})' for m in models)} on {title}: "
          f"{num_frames} of {len(dataset)} frames, {height}x{width}, device {device}")

    streamed, samples = stream(models, loader, num_frames, device, int(cfg.get("num_samples") or 0), bool(cfg.get("progress", True)), metrics_device)
    results = {m.label: plain_metrics(m.protocol.compute()) for m in models}
    meta = {
        "data": set_name,
        "protocol_rules": "kitti" if models[0].protocol.kitti_like else "dense",
        "dataset_kind": cfg.data.get("kind"),
        "test_split": str(cfg.data.get("test_split")),
        "image_size": [height, width],
        "frames_streamed": streamed,
        "frames_in_split": len(dataset),
        "device": str(device),
    }
    output_dir = Path(cfg.paths.output_dir)
    print_table(results, title=f"Evaluation on {title}")
    write_text_atomic(output_dir / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
    written = write_results(output_dir, models, results, meta, samples, bool(cfg.get("per_frame_metrics", True)), bool(cfg.get("plots", True)), title)
    print(f"results: {output_dir} ({len(written) + 1} files)")
    return results
