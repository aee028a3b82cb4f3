"""Reading and validating split CSV files (docs/data.md).

A *split* is a folder; every ``*.csv`` / ``*.csv.xz`` file found recursively below it is one
trajectory (Mid-Air, TartanAir) or one drive made of independent short sequences (KITTI).
Files are tab-separated with a header line. Paths are sorted so that the frame order (and hence
any sub-sampling done by the evaluation) is deterministic.

A split can be named by a *shipped* name relative to ``m4depthu/data/splits`` (for example
``"midair/test_data"``) or by a path to a user folder.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from m4depthu.errors import UserError

#: Folder holding the split CSVs shipped inside the package.
SHIPPED_SPLITS_DIR: Path = Path(__file__).resolve().parent / "splits"

#: Columns every split CSV must provide.
COMMON_COLUMNS: tuple[str, ...] = ("id", "camera_l", "qw", "qx", "qy", "qz", "tx", "ty", "tz")

#: Tolerance on | ||q|| - 1 | (the CSVs store 6 decimals).
QUATERNION_NORM_TOLERANCE: float = 1e-3


class SplitError(UserError, ValueError):
    """A split folder or a split CSV file is missing, empty or malformed."""


@dataclass(frozen=True)
class Trajectory:
    """One split CSV file.

    Attributes:
        csv_path: the file it was read from.
        table: its rows, in file order (a fresh ``RangeIndex``).
    """

    csv_path: Path
    table: pd.DataFrame

    def __len__(self) -> int:
        return len(self.table)


def resolve_split(split: str | Path) -> Path:
    """Folder of a split given as an existing path or a shipped name.

    An existing directory wins; otherwise ``split`` is looked up under :data:`SHIPPED_SPLITS_DIR`.

    Raises:
        SplitError: neither exists (the message lists the shipped split roots).
    """
    path = Path(split).expanduser()
    if path.is_dir():
        return path
    shipped = SHIPPED_SPLITS_DIR / str(split)
    if shipped.is_dir():
        return shipped
    available = sorted(p.name for p in SHIPPED_SPLITS_DIR.iterdir() if p.is_dir())
    raise SplitError(
        f"split folder not found: {str(split)!r} is neither an existing directory nor a shipped "
        f"split under {SHIPPED_SPLITS_DIR} (shipped roots: {available}; e.g. 'midair/test_data')"
    )


def list_split_files(split: str | Path) -> list[Path]:
    """All ``*.csv`` and ``*.csv.xz`` files below a split folder, recursively, sorted.

    Raises:
        SplitError: the folder does not exist or holds no CSV file.
    """
    folder = resolve_split(split)
    files = sorted(
        p for p in folder.rglob("*") if p.is_file() and (p.name.endswith(".csv") or p.name.endswith(".csv.xz"))
    )
    if not files:
        raise SplitError(f"no *.csv or *.csv.xz file found (recursively) under split folder {folder}")
    return files


def read_split_csv(path: Path, required_columns: tuple[str, ...] = COMMON_COLUMNS) -> Trajectory:
    """Read and validate one split CSV (tab-separated, optionally xz-compressed).

    Checks: the file parses, is not empty, has ``required_columns``; the numeric columns are
    finite; every quaternion has unit norm (within :data:`QUATERNION_NORM_TOLERANCE`).

    Raises:
        FileNotFoundError: the file does not exist.
        SplitError: anything else, naming the file (and the row/columns at fault).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"split CSV file not found: {path}")
    try:
        table = pd.read_csv(path, sep="\t")
    except Exception as exc:  # pandas raises many types (EmptyDataError, ParserError, lzma errors)
        raise SplitError(f"cannot parse split CSV {path} (tab-separated with header expected): {exc}") from exc
    missing = [c for c in required_columns if c not in table.columns]
    if missing:
        raise SplitError(
            f"split CSV {path} lacks column(s) {missing}; found {list(table.columns)} (is it tab-separated?)"
        )
    if len(table) == 0:
        raise SplitError(f"split CSV {path} has no data rows")
    numeric = [c for c in required_columns if c not in ("camera_l", "disp", "depth")]
    for column in numeric:
        values = pd.to_numeric(table[column], errors="coerce").to_numpy(dtype=np.float64)
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            row = int(bad[0])
            raise SplitError(
                f"split CSV {path}: column {column!r} is NaN/inf or not a number at data row {row} "
                f"(file line {row + 2}): {table[column].iloc[row]!r}"
            )
        table[column] = values
    quat = table[["qw", "qx", "qy", "qz"]].to_numpy(dtype=np.float64)
    norm_error = np.abs(np.linalg.norm(quat, axis=1) - 1.0)
    bad = np.flatnonzero(norm_error > QUATERNION_NORM_TOLERANCE)
    if bad.size:
        row = int(bad[0])
        raise SplitError(
            f"split CSV {path}: quaternion (qw, qx, qy, qz) at data row {row} (file line {row + 2}) "
            f"is not unit: {quat[row].tolist()} has norm {np.linalg.norm(quat[row]):.6f}"
        )
    table["id"] = table["id"].astype(np.int64)
    for column in ("camera_l", "disp", "depth"):
        if column in table.columns:
            table[column] = table[column].astype(str)
    return Trajectory(csv_path=path, table=table.reset_index(drop=True))


def trajectory_name(path: str | Path) -> str:
    """Name of a split CSV file without its extension (``traj_0001``, ``2011_09_26_drive_0001_sync``).

    Mid-Air renders each flight in every climate of its set, so the name, not the path, identifies
    the flight: ``.../sunny/traj_0001.csv.xz`` and ``.../cloudy/traj_0001.csv.xz`` are one flight.
    """
    name = Path(path).name
    for suffix in (".csv.xz", ".csv"):
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return name


def select_trajectories(
    files: list[Path],
    *,
    include: Collection[str] | None = None,
    exclude: Collection[str] | None = None,
    split: str | Path = "",
) -> list[Path]:
    """The split files whose :func:`trajectory_name` is in ``include`` (None = all) and not in ``exclude``.

    Raises:
        SplitError: a name of ``include`` matches no file, or nothing is left (``split`` names the
            split in the message).
    """
    if include is not None:
        wanted = set(include)
        missing = sorted(wanted - {trajectory_name(p) for p in files})
        if missing:
            raise SplitError(
                f"split {str(split)!r} has no trajectory named {missing} (file names without .csv/.csv.xz)"
            )
        files = [p for p in files if trajectory_name(p) in wanted]
    if exclude is not None:
        unwanted = set(exclude)
        files = [p for p in files if trajectory_name(p) not in unwanted]
    if not files:
        raise SplitError(f"split {str(split)!r}: no trajectory left after include={include} exclude={exclude}")
    return files


def read_split(
    split: str | Path,
    required_columns: tuple[str, ...] = COMMON_COLUMNS,
    *,
    include: Collection[str] | None = None,
    exclude: Collection[str] | None = None,
) -> list[Trajectory]:
    """Read the CSVs of a split (sorted paths), see :func:`read_split_csv`.

    Args:
        split: split folder or shipped name.
        required_columns: columns every file must have.
        include: only the files whose :func:`trajectory_name` is listed (in every sub-folder).
        exclude: leave out the files whose :func:`trajectory_name` is listed.

    Raises:
        SplitError: a name of ``include`` matches no file, or the selection leaves no file.
    """
    files = select_trajectories(list_split_files(split), include=include, exclude=exclude, split=split)
    return [read_split_csv(p, required_columns) for p in files]
