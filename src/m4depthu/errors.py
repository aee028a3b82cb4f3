"""The user-error contract of the scripts.

A ``UserError`` is a problem with what the user gave (a file, a config key, a value): ``train.py``,
``eval.py`` and ``predict.py`` report it as one line ``<script>: error: <message>`` on stderr and exit
with status 2, after removing the run folder if nothing but Hydra's own bookkeeping was written
to it. Anything else is a bug or an environment failure and keeps its traceback.
"""

from __future__ import annotations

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
    """Delete ``folder`` if it holds nothing but Hydra's ``.hydra/`` and empty ``*.log`` files."""
    if folder is None:
        return False
    folder = Path(folder)
    if not folder.is_dir():
        return False
    if not all(is_hydra_bookkeeping(entry) for entry in folder.iterdir()):
        return False
    shutil.rmtree(folder)
    return True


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
