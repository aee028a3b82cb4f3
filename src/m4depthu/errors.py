"""The user-error contract of the scripts.

A ``UserError`` is a problem with what the user gave (a file, a config key, a value): ``train.py``,
``eval.py`` and ``predict.py`` report it as one line ``<script>: error: <message>`` on stderr and exit
with status 2, after removing what this run created in its run folder if that is nothing but Hydra's
own bookkeeping (a folder that existed before the run is kept, with everything it held). A full disk
is reported the same way (``DiskFullError``: ``disk full at <path>``). Anything else is a bug or an
environment failure and keeps its traceback.
"""

from __future__ import annotations

import errno
import shutil
import sys
from pathlib import Path

#: Exit status of a user error (as argparse uses for bad arguments).
USER_ERROR_STATUS = 2


class UserError(Exception):
    """Bad input: the message names the file, key or value at fault and what to do."""


def is_hydra_bookkeeping(entry: Path) -> bool:
    """What Hydra writes into a run folder before the task starts: ``.hydra/`` and the job log
    (``<job>.log``, holding at most the error being reported)."""
    return entry.name == ".hydra" or (entry.is_file() and entry.suffix == ".log")


def remove_if_only_bookkeeping(folder: str | Path | None) -> bool:
    """Remove what this run created in ``folder`` if that is nothing but Hydra's ``.hydra/`` and
    ``*.log`` files; the folder itself only if it did not exist before the run.

    What existed before comes from ``m4depthu.run_folders`` (recorded as the run started); without
    a record nothing is removed. Returns whether the folder itself was removed.
    """
    from m4depthu.run_folders import created_entries, entries_before

    if folder is None:
        return False
    folder = Path(folder)
    if not folder.is_dir():
        return False
    created = created_entries(folder)
    if created is None or not all(is_hydra_bookkeeping(entry) for entry in created):
        return False
    if entries_before(folder) is None:
        shutil.rmtree(folder)
        return True
    for entry in created:
        if entry.is_dir():
            shutil.rmtree(entry)
        else:
            entry.unlink()
    return False


class DiskFullError(UserError):
    """A write failed because its file system is full (or over quota): ``disk full at <path>``."""


#: errno values of a full file system.
DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT)

#: Free bytes below which a failed write is taken for a full disk (torch.save's and numpy's partial
#: writes raise without an errno: "unexpected pos ...", "N requested and M written").
DISK_FULL_FREE_BYTES = 1 << 20


def _chain(error: BaseException):
    seen = set()
    while error is not None and id(error) not in seen:
        seen.add(id(error))
        yield error
        error = error.__cause__ or error.__context__


def disk_full_error(error: BaseException, path: str | Path) -> DiskFullError | None:
    """``DiskFullError("disk full at <path>")`` if ``error`` (raised while writing ``path``) comes
    from a full file system: an ENOSPC/EDQUOT in its chain, or, for an error without an errno, less
    than ``DISK_FULL_FREE_BYTES`` left where ``path`` is written. None otherwise."""
    if isinstance(error, DiskFullError):
        return error
    full = any(isinstance(e, OSError) and e.errno in DISK_FULL_ERRNOS for e in _chain(error))
    if not full and isinstance(error, (OSError, RuntimeError)) and getattr(error, "errno", None) is None:
        folder = Path(path).parent
        while not folder.is_dir() and folder != folder.parent:
            folder = folder.parent
        try:
            full = shutil.disk_usage(folder).free < DISK_FULL_FREE_BYTES
        except OSError:
            full = False
    if not full:
        return None
    kept = " (its previous version is kept)" if Path(path).exists() else ""
    return DiskFullError(f"disk full at {path}: no space left to write it{kept}; free some space and run again")


def exit_with_user_error(script: str, error: BaseException, run_dir: str | Path | None = None) -> None:
    """Print ``<script>: error: <message>`` (one line), tidy the run folder, exit with status 2."""
    message = " ".join(str(error).split()) or type(error).__name__
    remove_if_only_bookkeeping(run_dir)
    print(f"{script}: error: {message}", file=sys.stderr)
    sys.exit(USER_ERROR_STATUS)


def hydra_run_dir() -> str | None:
    """The current Hydra job's output folder, or None outside a Hydra job."""
    try:
        from hydra.core.hydra_config import HydraConfig

        return HydraConfig.get().runtime.output_dir
    except Exception:  # noqa: BLE001 - not running under Hydra
        return None
