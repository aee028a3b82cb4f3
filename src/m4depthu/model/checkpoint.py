"""Network checkpoints that rebuild the exact model: weights plus the network configuration.

One format for training checkpoints (Lightning's, with our entry added by the LightningModule) and
for exported/converted networks: a dict with ``state_dict`` (parameter names prefixed ``net.``) and
``m4depthu = {"format_version", "network_config"}`` (optionally ``"uncertainty_calibration"``, a
post-hoc calibration that ``load_network`` applies: ``write_calibrated_checkpoint``). Only plain
Python types and tensors are stored, so every checkpoint loads with ``torch.load(..., weights_only=True)``.
"""

from __future__ import annotations

import dataclasses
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


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # noqa: BLE001 - report any unpickling failure with the file name
        raise CheckpointError(f"cannot read checkpoint {path}: {error}") from error
    if not isinstance(checkpoint, dict) or "m4depthu" not in checkpoint or "state_dict" not in checkpoint:
        raise CheckpointError(
            f"{path} is not an m4depthu checkpoint (no 'm4depthu' network configuration inside); "
            "a TensorFlow checkpoint must first be converted with python -m m4depthu.model.convert_tf_checkpoint"
        )
    return checkpoint


def network_config_from_checkpoint(checkpoint: dict[str, Any]) -> M4DepthUConfig:
    meta = checkpoint["m4depthu"]
    if meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"unsupported checkpoint format_version {meta.get('format_version')!r} (expected {FORMAT_VERSION})")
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
    wrong = [f"{k} {tuple(v.shape)} (network: {tuple(expected[k].shape)})" for k, v in state.items()
             if k in expected and tuple(v.shape) != tuple(expected[k].shape)]
    if wrong:
        raise CheckpointError(f"{path}: {len(wrong)} weights have the wrong shape for the stored configuration, e.g. {wrong[:3]}")
    missing, unexpected = net.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise CheckpointError(f"{path}: weights do not fit the stored configuration (missing {missing[:3]}, unexpected {unexpected[:3]})")
    stored = checkpoint["m4depthu"].get("uncertainty_calibration")
    if stored is not None:
        try:
            net.set_uncertainty_calibration(UncertaintyCalibration.from_dict(stored))
        except (CalibrationError, ValueError) as error:
            raise CheckpointError(f"{path}: {error}") from error
    return net.to(map_location).eval()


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
        raise CheckpointError(f"{source}: a {calibration.mode.value!r} calibration does not fit its {config.uncertainty_mode!r} network")
    checkpoint["m4depthu"] = {**checkpoint["m4depthu"], "uncertainty_calibration": calibration.to_dict()}
    result_files.save_torch(checkpoint, target)
    return target
