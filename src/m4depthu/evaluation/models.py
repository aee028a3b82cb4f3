"""What eval.py evaluates: checkpoints rebuilt from their stored configuration (with their
protocols), the test data module, and the errors a user must fix."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import hydra
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from m4depthu import devices
from m4depthu.data.base import DatasetRootError
from m4depthu.data.csv_split import SplitError
from m4depthu.data.decode import DecodeError
from m4depthu.data.registry import SourceModuleError, UnknownDatasetKind, import_source_module, is_registered
from m4depthu.errors import UserError
from m4depthu.evaluation.plots import SampleEstimate
from m4depthu.evaluation.protocol import EvaluationProtocol, EvaluationRules
from m4depthu.inference.precision import refiner_precision, set_refiner_precision
from m4depthu.model.checkpoint import CheckpointError, load_network, read_checkpoint
from m4depthu.model.network import M4DepthU
from m4depthu.model.stream import DepthStream
from m4depthu.uncertainty_mode import UncertaintyMode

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
    trained_size: tuple[int, int] | None = None  # the checkpoint's stored input_size (training resolution)
    frame_rows: list[dict[str, Any]] = field(default_factory=list)
    step_seconds: list[float] = field(
        default_factory=list
    )  # network step wall time of each frame that continues a trajectory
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
    try:
        return devices.resolve_device(name)
    except devices.DeviceError as error:
        raise EvaluationError(str(error)) from error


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


def protocol_options(cfg: DictConfig) -> dict[str, Any]:
    """``cfg.protocol`` as EvaluationProtocol keyword arguments (checked to be a mapping)."""
    protocol_cfg = cfg.get("protocol")
    if protocol_cfg is not None and not isinstance(protocol_cfg, DictConfig):
        raise EvaluationError(f"protocol must be a mapping of EvaluationProtocol options, got {protocol_cfg!r}")
    return OmegaConf.to_container(protocol_cfg, resolve=True) if protocol_cfg is not None else {}


def evaluation_rules(cfg: DictConfig) -> EvaluationRules:
    """The protocol rules eval.py applies to the test split: those the frame source of
    ``data.kind`` declares (after importing ``data.source_module``), or, when ``dataset_name`` is
    set (an override), those of the kind it names, else the reference's name rule (KITTI's iff
    it contains "kitti").

    Raises:
        EvaluationError: no kind and no override, an unknown kind, a source module that does not import.
    """
    try:
        import_source_module(cfg.data.get("source_module"))
        override = cfg.get("dataset_name")
        if override:
            name = str(override)
            return EvaluationRules.of_source(name) if is_registered(name) else EvaluationRules.from_dataset_name(name)
        kind = cfg.data.get("kind")
        if not kind:
            raise EvaluationError(
                "cannot tell the protocol rules: data.kind is not set (set it, or the override "
                "dataset_name, e.g. midair, kitti, tartanair)"
            )
        return EvaluationRules.of_source(str(kind))
    except (UnknownDatasetKind, SourceModuleError) as error:
        raise EvaluationError(str(error)) from error


def load_models(
    cfg: DictConfig, device: torch.device, rules: EvaluationRules | str, metrics_device: torch.device | None = None
) -> list[EvaluatedModel]:
    """Rebuild the network(s) of ``ckpt_path`` (and ``compare_ckpt_path``) on ``device``, with
    their protocols on ``metrics_device`` (default ``device``): the evaluation ``rules``
    (:func:`evaluation_rules`, or a registered dataset kind) with ``cfg.protocol``'s options."""
    if OmegaConf.is_missing(cfg, "ckpt_path") or cfg.get("ckpt_path") in (None, ""):
        raise EvaluationError("ckpt_path is not set: python eval.py ckpt_path=<checkpoint file> [data=<set>]")
    paths = [Path(str(cfg.ckpt_path))]
    if cfg.get("compare_ckpt_path"):
        paths.append(Path(str(cfg.compare_ckpt_path)))
    protocol_kwargs = protocol_options(cfg)
    precision = str(cfg.get("precision") or "float32")
    precisions = [precision, str(cfg.get("compare_precision") or precision)][: len(paths)]
    nets, run_configs, sizes = [], [], []
    for key, path, net_precision in zip(("ckpt_path", "compare_ckpt_path"), paths, precisions):
        try:
            checkpoint = read_checkpoint(path)
            net = load_network(path, map_location=device)
        except CheckpointError as error:
            raise EvaluationError(f"{key}={path}: {error}") from error
        try:
            nets.append(set_refiner_precision(net, net_precision))
            precisions[len(nets) - 1] = refiner_precision(net)  # "auto" resolved: labels and results say which
        except ValueError as error:
            raise EvaluationError(f"{'precision' if key == 'ckpt_path' else 'compare_precision'}: {error}") from error
        run_configs.append(checkpoint["m4depthu"].get("run_config"))
        stored = checkpoint["m4depthu"].get("input_size")
        sizes.append(tuple(int(v) for v in stored) if stored else None)
    labels = method_labels([n.uncertainty_mode for n in nets], paths, precisions)
    models = []
    for label, path, net, run_config, net_precision, size in zip(labels, paths, nets, run_configs, precisions, sizes):
        try:
            protocol = EvaluationProtocol.for_source(rules, uncertainty_mode=net.uncertainty_mode, **protocol_kwargs)
        except TypeError as error:
            raise EvaluationError(f"protocol={protocol_kwargs}: {error}") from error
        models.append(
            EvaluatedModel(label, path, net, protocol.to(metrics_device or device), run_config, net_precision, size)
        )
    return models


def build_datamodule(data_cfg: DictConfig, stage: str = "test") -> Any:
    """Instantiate the data module of ``data_cfg`` and set up its ``stage`` ("test" or
    "validate") stream."""
    split = data_cfg.get("test_split") if stage == "test" else data_cfg.get("val_split")
    try:
        datamodule = hydra.utils.instantiate(data_cfg)
        datamodule.setup(stage)
    except (DatasetRootError, SplitError, DecodeError, FileNotFoundError) as error:
        what = "test" if stage == "test" else "validation"
        raise EvaluationError(
            f"dataset not available ({data_cfg.get('kind')}, {what} split {split}): {_short(error)}"
        ) from error
    except ValueError as error:
        raise EvaluationError(f"invalid data configuration: {error}") from error
    return datamodule


def build_test_dataset(data_cfg: DictConfig) -> Any:
    """Instantiate the data module of ``data_cfg`` and set up its test stream (dataset)."""
    return build_datamodule(data_cfg, "test")
