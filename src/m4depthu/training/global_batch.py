"""The global batch of a run: samples per optimizer step over every device, and the learning rate it implies.

``global batch = data.batch_size (per device) x devices x nodes x trainer.accumulate_grad_batches``.
``data.global_batch_size=N`` keeps N whatever the device count (each device gets its share);
``model.lr_scaling`` (``none`` | ``linear`` | ``sqrt``) scales ``model.optimizer.lr`` by the ratio
of the global batch to ``model.lr_reference_batch_size`` (3, the paper's batch). The world size is
read from ``cfg.trainer`` before the Trainer exists, so that the resolved numbers enter the run's
configuration (and its record) before anything is created.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from omegaconf import DictConfig, open_dict

from m4depthu.errors import UserError

#: ``model.lr_scaling`` options: the learning-rate factor as a function of global / reference batch.
LR_SCALINGS = {"none": lambda ratio: 1.0, "linear": lambda ratio: ratio, "sqrt": math.sqrt}


class GlobalBatchError(UserError, ValueError):
    """``data.global_batch_size``, ``data.batch_size``, ``trainer.devices`` or ``model.lr_scaling`` disagree."""


def _count_devices(devices: Any, accelerator: str) -> int:
    """Devices one node runs for Lightning's ``devices`` value: N, [ids], "0,1", -1 / "-1" / "auto" (all visible)."""
    if isinstance(devices, str):
        text = devices.strip()
        if text in ("auto", "-1"):
            return _visible_devices(accelerator, all_of_them=text == "-1")
        if "," in text:
            return len([d for d in text.split(",") if d.strip()])
        if text.lstrip("-").isdigit():
            devices = int(text)
        else:
            raise GlobalBatchError(
                f"trainer.devices={devices!r}: expected an integer, a list of device ids, -1 or auto"
            )
    if isinstance(devices, bool):
        raise GlobalBatchError(f"trainer.devices={devices!r}: expected an integer, a list of device ids, -1 or auto")
    if isinstance(devices, int):
        if devices == -1:
            return _visible_devices(accelerator, all_of_them=True)
        if devices < 1:
            raise GlobalBatchError(f"trainer.devices={devices}: expected at least 1 device, -1 (all) or auto")
        return devices
    try:
        return len(list(devices))
    except TypeError:
        raise GlobalBatchError(
            f"trainer.devices={devices!r}: expected an integer, a list of device ids, -1 or auto"
        ) from None


def _visible_devices(accelerator: str, all_of_them: bool) -> int:
    """How many devices Lightning's ``devices=-1`` (``all_of_them``) or ``devices="auto"`` takes."""
    from lightning.pytorch.accelerators import CUDAAccelerator, MPSAccelerator

    if accelerator == "auto":
        accelerator = "cuda" if CUDAAccelerator.is_available() else "mps" if MPSAccelerator.is_available() else "cpu"
    elif accelerator == "gpu":
        accelerator = "mps" if MPSAccelerator.is_available() else "cuda"
    if accelerator == "cpu":
        if all_of_them:
            raise GlobalBatchError("trainer.devices=-1 with the CPU: give the number of processes (trainer.devices=N)")
        return 1  # Lightning's CPU "auto"
    counter = {"cuda": CUDAAccelerator, "mps": MPSAccelerator}.get(accelerator)
    if counter is None:
        raise GlobalBatchError(
            f"trainer.devices=-1/auto with trainer.accelerator={accelerator}: give the number of devices "
            "(trainer.devices=N)"
        )
    count = counter.auto_device_count() if counter.is_available() else 0
    if count < 1:
        raise GlobalBatchError(
            f"trainer.devices=-1/auto with trainer.accelerator={accelerator}: no {accelerator} device is visible"
        )
    return count


def world_size(trainer_cfg: DictConfig | dict) -> int:
    """Processes the Trainer of ``trainer_cfg`` will train with: devices per node x ``num_nodes``."""
    accelerator = str(trainer_cfg.get("accelerator", "auto") or "auto")
    devices = _count_devices(trainer_cfg.get("devices", "auto"), accelerator)
    nodes = int(trainer_cfg.get("num_nodes", 1) or 1)
    if nodes < 1:
        raise GlobalBatchError(f"trainer.num_nodes={nodes}: expected at least 1")
    return devices * nodes


def _count(n: int, noun: str) -> str:
    """``1 device``, ``2 devices``, ``2 accumulated batches``."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}{'es' if noun.endswith('ch') else 's'}"


@dataclass(frozen=True)
class GlobalBatch:
    """The resolved batch of a run and the learning-rate factor it implies."""

    per_device: int
    devices: int  # the world size: devices x nodes
    accumulate: int
    lr_factor: float = 1.0

    @property
    def size(self) -> int:
        """Samples per optimizer step over every device."""
        return self.per_device * self.devices * self.accumulate

    def describe(self) -> str:
        """``global batch: 12 = 3 per device x 4 devices`` (and ``x N accumulated batches`` when N > 1)."""
        text = f"global batch: {self.size} = {self.per_device} per device x {_count(self.devices, 'device')}"
        if self.accumulate > 1:
            text += f" x {_count(self.accumulate, 'accumulated batch')}"
        return text


def lr_factor(scaling: str, global_batch_size: int, reference_batch_size: int) -> float:
    """The factor ``model.lr_scaling`` applies to the learning rate at ``global_batch_size``."""
    if scaling not in LR_SCALINGS:
        raise GlobalBatchError(f"model.lr_scaling={scaling!r}: expected one of {', '.join(LR_SCALINGS)}")
    if not isinstance(reference_batch_size, int) or isinstance(reference_batch_size, bool) or reference_batch_size < 1:
        raise GlobalBatchError(f"model.lr_reference_batch_size={reference_batch_size!r}: expected a positive integer")
    return float(LR_SCALINGS[scaling](global_batch_size / reference_batch_size))


def resolve_global_batch(cfg: DictConfig, command_line_batch_size: int | None = None) -> GlobalBatch:
    """The run's batch from ``cfg`` (pure: ``cfg`` is not changed).

    Args:
        cfg: the composed train config (``data``, ``trainer``, ``model``).
        command_line_batch_size: the ``data.batch_size`` given on the command line, if any: refused
            when ``data.global_batch_size`` is set and implies another per-device batch.

    Raises:
        GlobalBatchError: the devices x accumulation do not divide ``data.global_batch_size``, the
            two batch sizes disagree, or ``model.lr_scaling`` is unknown.
    """
    devices = world_size(cfg.trainer)
    accumulate = int(cfg.trainer.get("accumulate_grad_batches", 1) or 1)
    requested = cfg.data.get("global_batch_size")
    if requested is None:
        per_device = int(cfg.data.batch_size)
    else:
        if isinstance(requested, bool) or not isinstance(requested, int) or requested < 1:
            raise GlobalBatchError(
                f"data.global_batch_size={requested!r}: expected a positive integer, or null (= data.batch_size per "
                "device)"
            )
        share = devices * accumulate
        split = f"{_count(devices, 'device')} x {_count(accumulate, 'accumulated batch')}"
        if requested % share:
            raise GlobalBatchError(
                f"data.global_batch_size={requested} is not a multiple of {split} = {share}: choose a multiple of "
                f"{share}, or data.global_batch_size=null to set data.batch_size per device"
            )
        per_device = requested // share
        if command_line_batch_size is not None and int(command_line_batch_size) != per_device:
            raise GlobalBatchError(
                f"data.batch_size={command_line_batch_size} contradicts data.global_batch_size={requested} "
                f"({per_device} per device on {split}): give only one of them"
            )
    batch = GlobalBatch(per_device, devices, accumulate)
    model = cfg.get("model") or {}
    factor = lr_factor(str(model.get("lr_scaling", "none")), batch.size, model.get("lr_reference_batch_size", 3))
    return GlobalBatch(per_device, devices, accumulate, factor)


def command_line_value(key: str) -> str | None:
    """The value of ``key=value`` among this Hydra job's command-line overrides, or None (also outside Hydra)."""
    try:
        from hydra.core.hydra_config import HydraConfig

        overrides = list(HydraConfig.get().overrides.task)
    except Exception:  # noqa: BLE001 - not running under Hydra (tests, the Python API)
        return None
    for override in overrides:
        name, _, value = override.lstrip("+~").partition("=")
        if name == key and value:
            return value
    return None


def apply_global_batch(cfg: DictConfig) -> GlobalBatch:
    """Resolve the batch (:func:`resolve_global_batch`) and write it into ``cfg``: ``data.batch_size`` (per
    device) and ``data.global_batch_size`` (the total), so that the run's config records what runs."""
    given = command_line_value("data.batch_size")
    try:
        given_int = None if given is None else int(given)
    except ValueError:
        given_int = None
    batch = resolve_global_batch(cfg, given_int)
    with open_dict(cfg):
        cfg.data.batch_size = batch.per_device
        cfg.data.global_batch_size = batch.size
    return batch


def startup_lines(batch: GlobalBatch, cfg: DictConfig) -> list[str]:
    """What a run prints about its batch at the start (the learning rate too when it is scaled)."""
    lines = [batch.describe()]
    model = cfg.get("model") or {}
    scaling = str(model.get("lr_scaling", "none"))
    if scaling != "none":
        base = float(model.optimizer.lr)
        lines.append(
            f"learning rate: {base:g} x {batch.lr_factor:g} = {base * batch.lr_factor:g} "
            f"(model.lr_scaling={scaling}, global batch {batch.size} / model.lr_reference_batch_size="
            f"{model.get('lr_reference_batch_size', 3)})"
        )
    return lines
