"""Network checkpoints that rebuild the exact model: weights plus the network configuration.

One format for training checkpoints (Lightning's, with our entry added by the LightningModule) and
for exported/converted networks: a dict with ``state_dict`` (parameter names prefixed ``net.``) and
``m4depthu = {"format_version", "network_config"}`` (optionally ``"uncertainty_calibration"``, a
post-hoc calibration that ``load_network`` applies: ``write_calibrated_checkpoint``). Only plain
Python types and tensors are stored, so every checkpoint loads with ``torch.load(..., weights_only=True)``.
"""

from __future__ import annotations

import dataclasses
import pickle
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch

from m4depthu import result_files
from m4depthu.calibration.uncertainty_map import CalibrationError, UncertaintyCalibration
from m4depthu.errors import UserError
from m4depthu.model.network import M4DepthU, M4DepthUConfig

FORMAT_VERSION = 1
STATE_PREFIX = "net."


class CheckpointError(UserError, ValueError):
    """A file is not a usable m4depthu checkpoint."""


def checkpoint_metadata(net: M4DepthU) -> dict[str, Any]:
    """The entry stored under ``"m4depthu"`` in every checkpoint."""
    return {"format_version": FORMAT_VERSION, "network_config": net.config.to_dict()}


def save_network(net: M4DepthU, path: str | Path, extra: dict[str, Any] | None = None) -> None:
    """Write a network-only checkpoint (loadable by ``load_network``, eval.py and predict.py)."""
    state = {STATE_PREFIX + k: v.detach().cpu() for k, v in net.state_dict().items()}
    meta = checkpoint_metadata(net)
    if extra:
        meta.update(extra)
    result_files.save_torch({"state_dict": state, "m4depthu": meta}, path)  # atomic: never half a file


def _unsupported_global(message: str) -> str | None:
    """The class or function torch's weights-only unpickler refused (``GLOBAL pathlib.Path``)."""
    match = re.search(r"GLOBAL ([\w.]+)", message)
    return match.group(1) if match else None


def load_failure_reason(path: str | Path, error: BaseException) -> str:
    """Why ``torch.load(path, weights_only=True)`` failed, in one line and without torch's advice to
    load with ``weights_only=False`` (which would run whatever code the file holds)."""
    path = Path(path)
    try:
        size = path.stat().st_size
    except OSError:
        size = None
    if size == 0:
        return "it is empty (0 bytes; a save that never completed, or a copy cut short)"
    message = " ".join(str(error).split())
    if isinstance(error, pickle.UnpicklingError) or "Weights only load failed" in message:
        refused = _unsupported_global(message)
        what = f" (e.g. {refused})" if refused else ""
        return (
            f"it holds Python objects{what}, not only tensors and plain values: m4depthu never unpickles "
            "objects (opening the file could run code) and its own checkpoints hold none, so this file "
            "was written by other code or modified"
        )
    if isinstance(error, EOFError) or not message:
        return f"it ends before its content does ({size} bytes: cut short?)" if size else type(error).__name__
    # The first sentence of torch's reason, never its advice to load with weights_only=False.
    sentences = [part for part in message.split(". ") if "weights_only" not in part]
    first = sentences[0].rstrip(".") if sentences else ""
    return first[:200] or type(error).__name__


def load_checkpoint_file(path: str | Path, *, mmap: bool = False) -> Any:
    """``torch.load(path, weights_only=True)`` on the CPU (``mmap``: memory-mapped).

    Raises:
        CheckpointError: the file is missing or cannot be read, with the reason (an empty file,
            Python objects this project does not load, a corrupt archive).
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    try:
        return torch.load(path, map_location="cpu", weights_only=True, mmap=mmap)
    except Exception as error:  # noqa: BLE001 - report any unpickling failure with the file name
        raise CheckpointError(f"cannot read checkpoint {path}: {load_failure_reason(path, error)}") from error


def _tensors(value: Any, prefix: str) -> Iterator[tuple[str, torch.Tensor]]:
    """Every tensor inside nested dicts and lists, with its ``a.b.0`` name."""
    if torch.is_tensor(value):
        yield prefix, value
    elif isinstance(value, dict):
        for key, item in value.items():
            yield from _tensors(item, f"{prefix}.{key}" if prefix else str(key))
    elif isinstance(value, (list, tuple)):
        for index, item in enumerate(value):
            yield from _tensors(item, f"{prefix}.{index}" if prefix else str(index))


def first_non_finite(checkpoint: dict[str, Any], sections: tuple[str, ...] = ("state_dict",)) -> str | None:
    """The name of the first floating-point tensor of ``checkpoint[section]`` holding NaN or inf
    (``state_dict: net.encoder.conv_s1.0.weight``), or None if every one is finite."""
    for section in sections:
        for name, tensor in _tensors(checkpoint.get(section), ""):
            if tensor.is_floating_point() or tensor.is_complex():
                if not bool(torch.isfinite(tensor).all()):
                    return f"{section}: {name}"
    return None


def check_finite(checkpoint: dict[str, Any], path: str | Path, sections: tuple[str, ...] = ("state_dict",)) -> None:
    """Refuse a checkpoint whose weights (or other ``sections``) hold NaN or inf values.

    Raises:
        CheckpointError: naming the file and the first non-finite tensor.
    """
    if (name := first_non_finite(checkpoint, sections)) is not None:
        raise CheckpointError(
            f"checkpoint {path} holds non-finite values (NaN or inf) in {name}: "
            "its weights cannot give a depth; use an earlier checkpoint of the run"
        )


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """The m4depthu checkpoint at ``path`` as torch loads it (weights-only).

    Raises:
        CheckpointError: missing, unreadable (with the reason) or not an m4depthu checkpoint.
    """
    path = Path(path)
    checkpoint = load_checkpoint_file(path)
    if not isinstance(checkpoint, dict) or "m4depthu" not in checkpoint or "state_dict" not in checkpoint:
        raise CheckpointError(
            f"{path} is not an m4depthu checkpoint (no 'm4depthu' network configuration inside); "
            "a TensorFlow checkpoint must first be converted with python -m m4depthu.model.convert_tf_checkpoint"
        )
    return checkpoint


def network_config_from_checkpoint(checkpoint: dict[str, Any]) -> M4DepthUConfig:
    """The ``M4DepthUConfig`` stored in a loaded checkpoint; ``CheckpointError`` on a wrong format or unknown keys."""
    meta = checkpoint["m4depthu"]
    if meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"unsupported checkpoint format_version {meta.get('format_version')!r} (expected {FORMAT_VERSION})"
        )
    stored = meta.get("network_config")
    if not isinstance(stored, dict):
        raise CheckpointError("the checkpoint's m4depthu entry has no network_config table")
    known = {f.name for f in dataclasses.fields(M4DepthUConfig)}
    unknown = sorted(set(stored) - known)
    if unknown:
        raise CheckpointError(
            f"network_config holds keys this version of m4depthu does not know: {unknown} "
            f"(written by a newer or modified m4depthu?); known keys: {sorted(known)}"
        )
    try:
        return M4DepthUConfig(**stored)
    except (TypeError, ValueError) as error:
        raise CheckpointError(f"network_config {stored}: {error}") from error


def load_network(path: str | Path, map_location: str | torch.device = "cpu") -> M4DepthU:
    """Rebuild the network stored in ``path`` (training or exported checkpoint), in eval mode."""
    checkpoint = read_checkpoint(path)
    check_finite(checkpoint, path)
    try:
        config = network_config_from_checkpoint(checkpoint)
    except CheckpointError as error:
        raise CheckpointError(f"{path}: {error}") from error
    try:
        net = M4DepthU(**config.to_dict())
    except (TypeError, ValueError) as error:
        raise CheckpointError(f"{path}: its network_config does not build a network: {error}") from error
    state = {k[len(STATE_PREFIX) :]: v for k, v in checkpoint["state_dict"].items() if k.startswith(STATE_PREFIX)}
    expected = net.state_dict()
    wrong = [
        f"{k} {tuple(v.shape)} (network: {tuple(expected[k].shape)})"
        for k, v in state.items()
        if k in expected and tuple(v.shape) != tuple(expected[k].shape)
    ]
    if wrong:
        raise CheckpointError(
            f"{path}: {len(wrong)} weights have the wrong shape for the stored configuration, e.g. {wrong[:3]}"
        )
    missing, unexpected = net.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise CheckpointError(
            f"{path}: weights do not fit the stored configuration (missing {missing[:3]}, unexpected {unexpected[:3]})"
        )
    stored = checkpoint["m4depthu"].get("uncertainty_calibration")
    if stored is not None:
        try:
            net.set_uncertainty_calibration(UncertaintyCalibration.from_dict(stored))
        except (CalibrationError, ValueError) as error:
            raise CheckpointError(f"{path}: {error}") from error
    return net.to(map_location).eval()


def trained_frame_spacing(checkpoint: dict[str, Any]) -> dict[str, Any] | None:
    """The frame spacing a run trained with (``{"min_baseline": metres, "frame_stride": N or None}``),
    stored by training on a recording (``data.min_baseline`` / ``data.frame_stride``), or None.
    predict.py's ``min_baseline=auto``, the Predictor's and the ROS node's ``min_translation=auto``
    follow it."""
    spacing = checkpoint.get("m4depthu", {}).get("frame_spacing")
    return dict(spacing) if isinstance(spacing, dict) else None


def stored_calibration(checkpoint: dict[str, Any]) -> dict[str, Any] | None:
    """The post-hoc calibration stored in a checkpoint read by ``read_checkpoint`` (or None)."""
    return checkpoint["m4depthu"].get("uncertainty_calibration")


def write_calibrated_checkpoint(source: str | Path, target: str | Path, calibration: UncertaintyCalibration) -> Path:
    """A copy of checkpoint ``source`` with ``calibration`` stored in it, written atomically to
    ``target`` (``source`` is never modified; a calibration already in it is replaced)."""
    source, target = Path(source), Path(target)
    if source.resolve() == target.resolve():
        raise CheckpointError(f"the calibrated copy must not overwrite its source {source}")
    checkpoint = read_checkpoint(source)
    config = network_config_from_checkpoint(checkpoint)
    if calibration.mode != config.uncertainty_mode:
        raise CheckpointError(
            f"{source}: a {calibration.mode.value!r} calibration does not fit its {config.uncertainty_mode!r} network"
        )
    checkpoint["m4depthu"] = {**checkpoint["m4depthu"], "uncertainty_calibration": calibration.to_dict()}
    result_files.save_torch(checkpoint, target)
    return target
