"""Writing result files safely: the one place where the project writes checkpoints, configs,
metrics, tables, figures and predictions.

Every writer goes through :func:`atomic_write`: the content is written to a temporary file in the
destination folder, flushed to disk, given the permissions a plain ``open()`` would give (the
process umask applied to 0o666, not ``mkstemp``'s 0o600), then renamed over the destination. A
crash, a Ctrl-C or a full disk therefore leaves either the previous file or the complete new one,
never half a file under the final name, and colleagues can read what was written. A write that
fails for a full disk raises ``m4depthu.errors.DiskFullError`` (``disk full at <path>``), which the
scripts report in one line with exit status 2.

JSON files hold strict JSON: a non-finite number (NaN, inf) is written as ``null``.
"""

from __future__ import annotations

import contextlib
import json
import math
import numbers
import os
import tempfile
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from m4depthu.errors import disk_full_error

_UMASK_LOCK = threading.Lock()


def current_umask() -> int:
    """The process umask (read without changing it for longer than two system calls)."""
    with _UMASK_LOCK:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def default_file_mode() -> int:
    """The mode ``open(path, "w")`` gives a new file: 0o666 minus the umask."""
    return 0o666 & ~current_umask()


def _fsync_folder(folder: Path) -> None:
    """Make a rename in ``folder`` durable (a no-op where folders cannot be opened, e.g. Windows)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def temporary_path(path: Path) -> Path:
    """A new, empty temporary file beside ``path`` that keeps its suffix (encoders pick the format
    from it), with the default file mode. The caller renames or removes it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}", dir=path.parent)
    os.close(fd)
    os.chmod(tmp, default_file_mode())
    return Path(tmp)


def commit(tmp: Path, path: Path, durable: bool = True) -> None:
    """Flush ``tmp`` to disk (``durable``) and rename it to ``path``."""
    if durable:
        with open(tmp, "rb+") as handle:
            os.fsync(handle.fileno())
    os.replace(tmp, path)
    if durable:
        _fsync_folder(path.parent)


def atomic_write(path: str | Path, write: Callable[[Path], None], durable: bool = True) -> Path:
    """Call ``write(temporary_path)``, then move the finished file to ``path``.

    Args:
        path: destination; its folder is created.
        write: writes the whole content to the path it is given.
        durable: fsync the file and its folder before and after the rename (what survives a power
            cut); off for many small, re-creatable files.

    The temporary file is removed if ``write`` (or the flush) fails, and ``path`` is unchanged.
    """
    path = Path(path)
    tmp = _temporary_path_or_disk_full(path)
    try:
        write(tmp)
        commit(tmp, path, durable)
    except BaseException as error:
        full = disk_full_error(error, path) if isinstance(error, Exception) else None  # before the unlink frees space
        tmp.unlink(missing_ok=True)
        if full is not None and full is not error:
            raise full from error
        raise
    return path


def _temporary_path_or_disk_full(path: Path) -> Path:
    """:func:`temporary_path`, a full disk reported as ``DiskFullError``."""
    try:
        return temporary_path(path)
    except OSError as error:
        full = disk_full_error(error, path)
        if full is None:
            raise
        raise full from error


@contextlib.contextmanager
def atomic_output(path: str | Path, durable: bool = True) -> Iterator[Path]:
    """``with atomic_output(p) as tmp: <write tmp>``: committed to ``p`` only if the block succeeds."""
    path = Path(path)
    tmp = _temporary_path_or_disk_full(path)
    try:
        yield tmp
        commit(tmp, path, durable)
    except BaseException as error:
        full = disk_full_error(error, path) if isinstance(error, Exception) else None
        tmp.unlink(missing_ok=True)
        if full is not None and full is not error:
            raise full from error
        raise


def write_bytes(path: str | Path, data: bytes, durable: bool = True) -> Path:
    """Write ``data`` to ``path`` atomically (:func:`atomic_write`); returns ``path``."""
    return atomic_write(path, lambda tmp: tmp.write_bytes(data), durable)


def write_text(path: str | Path, text: str, durable: bool = True) -> Path:
    """Write ``text`` as UTF-8 to ``path`` atomically (:func:`atomic_write`); returns ``path``."""
    return atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"), durable)


def json_ready(value: Any) -> Any:
    """``value`` with every non-finite float (NaN, inf) replaced by None and numbers that JSON lacks
    (numpy scalars, 0-d tensors) as ``int``/``float``, so that it is strict JSON."""
    if isinstance(value, dict):
        return {key: json_ready(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(item) for item in value]
    if value is None or isinstance(value, (str, bool)):
        return value
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real) or hasattr(value, "__float__"):
        number = float(value)
        return number if math.isfinite(number) else None
    return value


def json_text(data: Any) -> str:
    """Indented, key-sorted, strict JSON of ``data`` (:func:`json_ready`: NaN and inf as ``null``)."""
    return json.dumps(json_ready(data), indent=2, sort_keys=True, allow_nan=False) + "\n"


def write_json(path: str | Path, data: Any) -> Path:
    """:func:`json_text` of ``data``, written atomically."""
    return write_text(path, json_text(data))


def save_torch(obj: Any, path: str | Path) -> Path:
    """``torch.save`` through a temporary file, fsync and rename (checkpoints)."""
    import torch

    return atomic_write(path, lambda tmp: torch.save(obj, tmp))


def save_figure(fig: Any, path: str | Path, dpi: int = 110) -> Path:
    """A Matplotlib figure as PNG (an Agg canvas is attached if the figure has none)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    return atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi))
