"""What ran: the record every training run gives its loggers, its checkpoints and ``run_record.json``.

The record is one flat mapping of plain values (str, int, float, bool, None), so that every
logger takes it as it is (wandb's config, TensorBoard's hparams, the CSV logger's hparams.yaml)
and checkpoints keep it loadable with ``torch.load(..., weights_only=True)``:

* the resolved configuration, flattened to ``a.b.c`` keys (``loss.beta``, ``model.optimizer.lr``).
  A list is one value, its JSON text (``data.image_size: "[64, 64]"``), so that each config key is
  one column of a sweep's table whatever the list's length; an empty mapping is ``"{}"``
  (``logger: "{}"`` for ``logger=none``).
* under ``run.``: the network's parameter count, the git commit and dirty flag of the m4depthu
  source tree that runs (None when m4depthu is not a git checkout, e.g. installed from a wheel),
  the Python, torch, lightning and m4depthu versions, the CPU, the GPUs, the world size.

Nothing here raises on a missing fact: an unknown one is None.
"""

from __future__ import annotations

import importlib.metadata
import json
import platform
import subprocess
from collections.abc import Mapping
from pathlib import Path
from typing import Any

#: The prefix of the facts that are not configuration keys.
RUN_PREFIX = "run."

Scalar = str | int | float | bool | None


def plain(value: Any) -> Scalar:
    """``value`` as a built-in scalar (``torch.__version__`` is a ``str`` subclass that
    ``torch.load(..., weights_only=True)`` refuses); anything else as its text."""
    if value is None or type(value) in (str, bool, int, float):
        return value
    for kind in (bool, int, float, str):
        if isinstance(value, kind):
            return kind(value)
    return str(value)


def flatten_config(config: Mapping[str, Any], prefix: str = "") -> dict[str, Scalar]:
    """``{"a": {"b": 1, "c": [2, 3]}}`` -> ``{"a.b": 1, "a.c": "[2, 3]"}`` (see the module docstring)."""
    flat: dict[str, Scalar] = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            if value:
                flat.update(flatten_config(value, f"{name}."))
            else:
                flat[name] = "{}"
        elif isinstance(value, (list, tuple)):
            flat[name] = json.dumps(list(value), default=str)
        else:
            flat[name] = plain(value)
    return flat


def _git(folder: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["git", "-C", str(folder), *args], capture_output=True, text=True, timeout=20, check=False)


def git_state(folder: str | Path) -> tuple[str | None, bool | None]:
    """``(commit, dirty)`` of the git checkout whose tracked files include ``folder``'s
    ``__init__.py``; ``(None, None)`` when there is none (a wheel, even one installed inside some
    other repository), git is missing or fails. Dirty: a tracked file changed or a file neither
    tracked nor ignored exists (``git status --porcelain`` is not empty)."""
    folder = Path(folder)
    try:
        if _git(folder, "ls-files", "--error-unmatch", "__init__.py").returncode != 0:
            return None, None
        head = _git(folder, "rev-parse", "HEAD")
        status = _git(folder, "status", "--porcelain")
    except (OSError, subprocess.SubprocessError):
        return None, None
    if head.returncode != 0:
        return None, None
    commit = head.stdout.strip() or None
    dirty = bool(status.stdout.strip()) if status.returncode == 0 else None
    return commit, dirty


def package_version(name: str) -> str | None:
    """The installed distribution's version, or None."""
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def cpu_name() -> str | None:
    """The CPU model (``model name`` of /proc/cpuinfo on Linux, else ``platform.processor()``)."""
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace").splitlines():
            key, _, value = line.partition(":")
            if key.strip() in ("model name", "Model") and value.strip():
                return value.strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or None


def gpu_names() -> list[str]:
    """The names of the CUDA devices this process sees (empty without CUDA)."""
    try:
        import torch

        if not torch.cuda.is_available():
            return []
        return [torch.cuda.get_device_name(i) for i in range(torch.cuda.device_count())]
    except Exception:  # noqa: BLE001 - a broken driver must not stop a run from recording
        return []


def count_parameters(net: Any) -> int:
    """The number of values in ``net``'s parameters."""
    return int(sum(p.numel() for p in net.parameters()))


def run_facts(net: Any, world_size: int = 1) -> dict[str, Scalar]:
    """The ``run.*`` entries of the record (see the module docstring)."""
    import lightning
    import torch

    import m4depthu

    commit, dirty = git_state(Path(m4depthu.__file__).resolve().parent)
    gpus = gpu_names()
    return {
        f"{RUN_PREFIX}num_parameters": count_parameters(net),
        f"{RUN_PREFIX}git_commit": commit,
        f"{RUN_PREFIX}git_dirty": dirty,
        f"{RUN_PREFIX}python_version": platform.python_version(),
        f"{RUN_PREFIX}torch_version": torch.__version__,
        f"{RUN_PREFIX}lightning_version": lightning.__version__,
        f"{RUN_PREFIX}m4depthu_version": package_version("m4depthu"),
        f"{RUN_PREFIX}cpu": cpu_name(),
        f"{RUN_PREFIX}gpus": ", ".join(gpus) or None,
        f"{RUN_PREFIX}gpu_count": len(gpus),
        f"{RUN_PREFIX}world_size": int(world_size),
    }


def build_run_record(run_config: Mapping[str, Any] | None, net: Any, world_size: int = 1) -> dict[str, Scalar]:
    """The record of a run: ``run_config`` (the resolved configuration as plain containers)
    flattened, then the ``run.*`` facts of ``net`` and this process."""
    record = flatten_config(run_config or {})
    record.update(run_facts(net, world_size))
    return {str(key): plain(value) for key, value in record.items()}
