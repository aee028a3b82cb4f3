"""predict.py's output folder: a manifest of what predict.py wrote, a staging folder, one commit.

* Every run writes into a hidden staging folder inside ``output_dir``
  (``.predict-partial-<pid>-<random>/``). Only when every frame is done are its files moved to
  their final names (:func:`commit`); a failure, Ctrl-C or a corrupt input removes the staging
  folder, so nothing of an unfinished run appears under the final names and a previous run's
  outputs are kept. A staging folder left by a killed run (its process is gone) is removed by the
  next run in that folder.
* ``predict_manifest.json`` lists every file predict.py wrote there (paths relative to
  ``output_dir``). ``overwrite=true`` replaces exactly those files and nothing else: a folder or
  file predict.py did not write (TUM RGB-D's ``depth/`` sensor folder beside ``rgb/``, a user's
  notes) is kept, and if it has a name predict.py needs, the run is refused before anything is
  written. While files are moved the manifest lists the old and the new files, so that it never
  lists less than what exists.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
from collections.abc import Iterable
from pathlib import Path, PurePosixPath

from m4depthu import result_files
from m4depthu.errors import UserError, is_hydra_bookkeeping

#: The manifest's file name in ``output_dir``.
MANIFEST: str = "predict_manifest.json"
#: Name prefix of the staging folders.
STAGING_PREFIX: str = ".predict-partial-"


class OutputFolderError(UserError, ValueError):
    """``output_dir`` cannot take this run's outputs (one line naming what is in the way)."""


def _valid_entry(name: object) -> bool:
    if not isinstance(name, str) or not name:
        return False
    path = PurePosixPath(name)
    return not path.is_absolute() and ".." not in path.parts and "\\" not in name


def read_manifest(folder: Path) -> frozenset[str]:
    """The files a previous predict.py run wrote into ``folder`` (empty if it has no manifest)."""
    path = folder / MANIFEST
    if not path.exists():
        return frozenset()
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        files = data["files"]
        if data.get("written_by") != "predict.py" or not isinstance(files, list) or not all(map(_valid_entry, files)):
            raise ValueError("unexpected content")
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise OutputFolderError(
            f"output_dir={folder}: {MANIFEST} is not a manifest predict.py wrote ({error}); "
            "predict.py cannot tell its files from others there: choose another output_dir"
        ) from error
    return frozenset(files)


def write_manifest(folder: Path, files: Iterable[str]) -> None:
    """Write ``folder/predict_manifest.json`` listing ``files`` (atomically)."""
    result_files.write_json(folder / MANIFEST, {"written_by": "predict.py", "files": sorted(set(files))})


def _staging_pid(entry: Path) -> int | None:
    if not entry.name.startswith(STAGING_PREFIX):
        return None
    try:
        return int(entry.name[len(STAGING_PREFIX) :].split("-")[0])
    except ValueError:
        return None


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    except OSError:
        return False
    return True


def check_output_dir(folder: Path, overwrite: bool, names: Iterable[str]) -> frozenset[str]:
    """Refuse an ``output_dir`` that would mix two runs, or whose entries named ``names`` (the
    top-level files and folders this run writes) predict.py did not write. Returns the files of the
    previous run that ``overwrite=true`` replaces (its manifest). Writes nothing, except that a
    killed run's staging folder is removed.

    Hydra's bookkeeping (``.hydra/``, ``*.log``) does not count as content.
    """
    if not folder.exists():
        return frozenset()
    if not folder.is_dir():
        raise OutputFolderError(f"output_dir={folder} is a file, not a folder")
    entries = []
    for entry in sorted(folder.iterdir(), key=lambda p: p.name):
        pid = _staging_pid(entry)
        if pid is not None:
            if pid != os.getpid() and _process_alive(pid):
                raise OutputFolderError(
                    f"output_dir={folder}: another predict.py (process {pid}) is writing there now "
                    f"({entry.name}; if no predict.py runs, delete that folder); choose another output_dir"
                )
            shutil.rmtree(entry, ignore_errors=True)  # left by a killed run
        elif not is_hydra_bookkeeping(entry):
            entries.append(entry)
    if not entries:
        return frozenset()
    if not overwrite:
        shown = [e.name for e in entries]
        raise OutputFolderError(
            f"output_dir={folder} is not empty (holds {shown[:5]}{' ...' if len(shown) > 5 else ''}): results of two "
            f"runs would mix; choose a new output_dir, or overwrite=true to replace the files predict.py wrote there "
            f"(those its {MANIFEST} lists; nothing else is touched)"
        )
    previous = read_manifest(folder)
    owned = {PurePosixPath(name).parts[0] for name in previous} | {MANIFEST}
    foreign = [e for e in entries if e.name in set(names) and e.name not in owned]
    if foreign:
        entry = foreign[0]
        why = f"its {MANIFEST} does not list it" if (folder / MANIFEST).exists() else f"there is no {MANIFEST}"
        raise OutputFolderError(
            f"output_dir={folder}: {entry.name}{'/' if entry.is_dir() else ''} was not written by predict.py ({why}), "
            f"and predict.py would write its own {entry.name} there; move it away or choose another output_dir"
        )
    return previous


def new_staging_folder(folder: Path) -> Path:
    """Create ``folder`` (if needed) and a new, empty staging folder inside it."""
    folder.mkdir(parents=True, exist_ok=True)
    staging = folder / f"{STAGING_PREFIX}{os.getpid()}-{secrets.token_hex(4)}"
    staging.mkdir()
    return staging


def _move(source: Path, target: Path) -> None:
    """Move ``source`` to ``target``: a whole folder where ``target`` does not exist, else file by
    file (each ``os.replace`` swaps one file atomically)."""
    if not target.exists() and not target.is_symlink():
        os.rename(source, target)
    elif source.is_dir() and target.is_dir() and not target.is_symlink():
        for child in sorted(source.iterdir()):
            _move(child, target / child.name)
    else:
        os.replace(source, target)


def commit(staging: Path, folder: Path, previous: frozenset[str]) -> list[str]:
    """Move the staged files to their final names in ``folder``, delete the previous run's files
    that this run did not write again, and leave the manifest listing this run's files. Returns them.
    """
    written = sorted(p.relative_to(staging).as_posix() for p in staging.rglob("*") if p.is_file() or p.is_symlink())
    write_manifest(folder, set(written) | set(previous))  # never less than what exists, at every step
    for entry in sorted(staging.iterdir()):
        _move(entry, folder / entry.name)
    stale = sorted(set(previous) - set(written))
    for name in stale:
        path = folder / name
        if path.is_file() or path.is_symlink():
            path.unlink()
    parents = sorted(
        {p for name in stale for p in PurePosixPath(name).parents if str(p) != "."}, key=lambda p: -len(p.parts)
    )
    for parent in parents:  # folders the previous run created and that are empty now
        try:
            (folder / parent).rmdir()
        except OSError:
            pass  # still holds files (this run's, or someone's): kept
    write_manifest(folder, written)
    shutil.rmtree(staging, ignore_errors=True)
    return written


def discard(staging: Path, folder: Path, created_folder: bool) -> None:
    """Remove a staging folder (and ``folder`` if this run created it and it is empty now)."""
    shutil.rmtree(staging, ignore_errors=True)
    if created_folder:
        try:
            folder.rmdir()
        except OSError:
            pass
