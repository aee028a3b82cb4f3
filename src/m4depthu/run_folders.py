"""Run folders: one of its own for every run, and what a run that stops on a user error may remove.

* ``m4depthu_unique_dir`` (the resolver of conf/hydra/default.yaml's ``hydra.run.dir``): the folder
  ``<time>`` is created with ``os.mkdir``, which is atomic; if it exists (another run started in the
  same second), ``<time>_1``, ``<time>_2``, ... is taken instead. The result is kept for the process,
  so the many times Hydra and Lightning read ``hydra.run.dir`` all name the same folder. The folder
  is claimed only when a run starts (:class:`RecordRunFolder`): ``--cfg hydra --resolve`` creates
  nothing.
* :class:`RecordRunFolder` (a Hydra callback) notes, before Hydra creates the run folder, whether it
  existed and what it held; :func:`created_entries` tells which entries this run added, so that a
  user error removes only those (``m4depthu.errors.remove_if_only_bookkeeping``).
"""

from __future__ import annotations

import itertools
import os
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

#: ``{base path: folder claimed for it}`` in this process.
_claimed: dict[str, str] = {}
#: ``{absolute folder: names it held before this run}``; None = it did not exist.
_before: dict[str, frozenset[str] | None] = {}
_claiming = False


def unique_run_dir(base: str) -> str:
    """``base``, or ``base_1``, ``base_2``, ...: the first that this call could create (resolver
    ``m4depthu_unique_dir``). Outside a starting run it only returns the folder already claimed
    (or ``base``) and creates nothing."""
    if base in _claimed:
        return _claimed[base]
    if not _claiming:
        # A later read in a later second (a copy of the config without the ``now`` cache): the
        # folder this process claimed in the same parent folder.
        same_parent = [folder for claimed, folder in _claimed.items() if Path(claimed).parent == Path(base).parent]
        return same_parent[0] if len(same_parent) == 1 else base
    Path(base).parent.mkdir(parents=True, exist_ok=True)
    for number in itertools.count():
        candidate = base if number == 0 else f"{base}_{number}"
        try:
            os.mkdir(candidate)
        except FileExistsError:
            continue
        _claimed[base] = candidate
        _before[os.path.abspath(candidate)] = None
        return candidate
    raise AssertionError("unreachable")


def claim_run_dir(config: DictConfig, key: str = "hydra.run.dir") -> str | None:
    """Resolve ``key`` of ``config`` with the resolver allowed to create the folder."""
    global _claiming
    _claiming = True
    try:
        value = OmegaConf.select(config, key)
    finally:
        _claiming = False
    return None if value is None else str(value)


def record_before(folder: str | Path) -> None:
    """Note what ``folder`` holds now (nothing is noted twice: the first record counts)."""
    path = os.path.abspath(folder)
    if path not in _before:
        _before[path] = frozenset(os.listdir(path)) if os.path.isdir(path) else None


def forget_records() -> None:
    """Drop what this process noted (tests)."""
    _claimed.clear()
    _before.clear()


class _Unknown:
    """No record of the folder: what this run created cannot be told."""


UNKNOWN = _Unknown()


def entries_before(folder: str | Path) -> frozenset[str] | None | _Unknown:
    """The names ``folder`` held before this run, None if it did not exist, or :data:`UNKNOWN`.

    A folder inside one that did not exist before (a multirun job inside a new sweep folder), or
    whose name its recorded parent did not hold, is new as well."""
    path = Path(os.path.abspath(folder))
    if str(path) in _before:
        return _before[str(path)]
    child = path
    for parent in path.parents:
        if str(parent) in _before:
            held = _before[str(parent)]
            return None if held is None or child.name not in held else UNKNOWN
        child = parent
    return UNKNOWN


def created_entries(folder: str | Path) -> list[Path] | None:
    """The entries of ``folder`` that this run created (all of them if the folder is new), or None
    when there is no record of the folder."""
    folder = Path(folder)
    before = entries_before(folder)
    if before is UNKNOWN:
        return None
    return [entry for entry in folder.iterdir() if before is None or entry.name not in before]


class RecordRunFolder(Callback):
    """Hydra callback (conf/hydra/default.yaml): claims and records the run folder before Hydra
    creates it, and the sweep folder of a multirun."""

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        from hydra.core.hydra_config import HydraConfig

        HydraConfig.instance().set_config(config)  # as Hydra's run_job does next: ${hydra:...} resolves
        folder = claim_run_dir(config)
        if folder is not None:
            record_before(folder)

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        folder = OmegaConf.select(config, "hydra.sweep.dir")
        if folder is not None:
            record_before(str(folder))
