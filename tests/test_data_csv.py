"""Split CSV reading and validation (m4depthu.data.csv_split) and the shipped splits."""

from __future__ import annotations

import re

import pandas as pd
import pytest

from m4depthu.data.csv_split import (
    COMMON_COLUMNS,
    SHIPPED_SPLITS_DIR,
    SplitError,
    list_split_files,
    read_split,
    read_split_csv,
    resolve_split,
)

MIDAIR = COMMON_COLUMNS + ("disp",)
KITTI = COMMON_COLUMNS + ("depth", "fx", "fy", "cx", "cy")
TARTANAIR = COMMON_COLUMNS + ("depth",)


@pytest.mark.parametrize(
    ("split", "columns", "files", "rows"),
    [
        ("midair/train_data", MIDAIR, 128, 70_399),
        ("midair/test_data", MIDAIR, 64, 35_237),
        ("kitti-raw-filtered/train_data", KITTI, 31, 20_172),
        ("kitti-raw-filtered/val_data", KITTI, 30, 16_596),
        ("kitti-raw-filtered/test_data", KITTI, 27, 2_448),
        ("tartanair", TARTANAIR, 89, 51_732),
    ],
)
@pytest.mark.slow
def test_shipped_splits_have_the_documented_counts(split, columns, files, rows):
    trajectories = read_split(split, columns)
    assert len(trajectories) == files
    assert sum(len(t) for t in trajectories) == rows


def test_shipped_midair_windows_and_frame_numbering():
    trajectories = read_split("midair/train_data", MIDAIR)
    assert sum(len(t) // 8 for t in trajectories) == 8_708
    for t in trajectories[:5]:
        frames = t.table["camera_l"].str.extract(r"/(\d{6})\.JPEG$")[0].astype(int)
        assert (frames == 4 * t.table["id"] + 4).all()


def test_files_are_sorted_and_recursive(tmp_path):
    header = "\t".join(MIDAIR) + "\n"
    row = "0\ta.JPEG\ta.PNG\t1\t0\t0\t0\t0\t0\t1\n"
    for name in ["b/z.csv", "a/y.csv", "c.csv", "a/x/w.csv"]:
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(header + row)
    (tmp_path / "notes.txt").write_text("ignored")
    files = list_split_files(tmp_path)
    assert [f.relative_to(tmp_path).as_posix() for f in files] == ["a/x/w.csv", "a/y.csv", "b/z.csv", "c.csv"]


def test_shipped_name_and_user_folder_resolve(tmp_path):
    assert resolve_split("midair/test_data") == SHIPPED_SPLITS_DIR / "midair/test_data"
    assert resolve_split(tmp_path) == tmp_path
    with pytest.raises(SplitError, match="split folder not found.*no/such/split"):
        resolve_split("no/such/split")


def test_empty_split_folder(tmp_path):
    with pytest.raises(SplitError, match=re.escape(str(tmp_path))):
        list_split_files(tmp_path)


def _write(tmp_path, frame: pd.DataFrame, name="t.csv"):
    path = tmp_path / name
    frame.to_csv(path, sep="\t", index=False)
    return path


def _good():
    return pd.DataFrame(
        dict(
            id=[0, 1],
            camera_l=["a", "b"],
            disp=["c", "d"],
            qw=[1.0, 0.6],
            qx=[0.0, 0.8],
            qy=[0.0, 0.0],
            qz=[0.0, 0.0],
            tx=[0.0, 1.0],
            ty=[0.0, 2.0],
            tz=[0.0, 3.0],
        )
    )


def test_missing_columns_are_named(tmp_path):
    path = _write(tmp_path, _good().drop(columns=["qz", "disp"]))
    with pytest.raises(SplitError, match=r"t\.csv.*\['disp', 'qz'\]|t\.csv.*\['qz', 'disp'\]"):
        read_split_csv(path, MIDAIR)


def test_comma_separated_file_is_rejected_with_hint(tmp_path):
    path = tmp_path / "comma.csv"
    _good().to_csv(path, sep=",", index=False)
    with pytest.raises(SplitError, match="tab-separated"):
        read_split_csv(path, MIDAIR)


def test_nan_quaternion_names_file_and_row(tmp_path):
    frame = _good()
    frame.loc[1, "qx"] = float("nan")
    path = _write(tmp_path, frame, "nanq.csv")
    with pytest.raises(SplitError, match=r"nanq\.csv.*'qx'.*row 1"):
        read_split_csv(path, MIDAIR)


def test_non_unit_quaternion_names_file_and_row(tmp_path):
    frame = _good()
    frame.loc[1, "qw"] = 0.9
    path = _write(tmp_path, frame, "badq.csv")
    with pytest.raises(SplitError, match=r"badq\.csv.*row 1.*not unit"):
        read_split_csv(path, MIDAIR)


def test_missing_file_and_empty_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="gone.csv"):
        read_split_csv(tmp_path / "gone.csv", MIDAIR)
    empty = tmp_path / "empty.csv"
    empty.write_text("\t".join(MIDAIR) + "\n")
    with pytest.raises(SplitError, match="empty.csv.*no data rows"):
        read_split_csv(empty, MIDAIR)


def test_values_are_parsed(tmp_path):
    trajectory = read_split_csv(_write(tmp_path, _good()), MIDAIR)
    assert trajectory.table["id"].tolist() == [0, 1]
    assert trajectory.table["tz"].tolist() == [0.0, 3.0]
    assert trajectory.csv_path.name == "t.csv"


def test_shipped_files_match_the_manifest():
    import csv
    import hashlib
    import lzma

    rows = list(csv.DictReader((SHIPPED_SPLITS_DIR / "MANIFEST.tsv").open(), delimiter="\t"))
    assert len(rows) == 369
    for row in rows:
        data = lzma.open(SHIPPED_SPLITS_DIR / (row["path_uncompressed"] + ".xz")).read()
        assert hashlib.sha256(data).hexdigest() == row["sha256_uncompressed"], row["path_uncompressed"]
    assert (SHIPPED_SPLITS_DIR / "PROVENANCE.md").is_file()
