"""A full disk: ``disk full at <path>`` (exit status 2 from the scripts), the previous file kept."""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import sys
from collections import namedtuple

import pytest
import torch

from m4depthu import errors, result_files
from m4depthu.cli import exit_if_disk_full
from m4depthu.errors import DiskFullError
from m4depthu.training.checkpoint_io import AtomicCheckpointIO
from tests.helpers import REPO

Usage = namedtuple("Usage", "total used free")


def _partial_write_then(error):
    def write(tmp):
        tmp.write_bytes(b"half")
        raise error

    return write


def test_enospc_while_writing_says_disk_full_and_keeps_the_previous_file(tmp_path):
    target = tmp_path / "metrics.json"
    result_files.write_text(target, "previous")
    with pytest.raises(DiskFullError, match=f"^disk full at {target}") as caught:
        result_files.atomic_write(target, _partial_write_then(OSError(errno.ENOSPC, "No space left on device")))
    assert "previous version is kept" in str(caught.value)
    assert target.read_text() == "previous" and os.listdir(tmp_path) == ["metrics.json"]


@pytest.mark.parametrize(
    "message",
    [
        "[enforce fail at inline_container.cc:672] . unexpected pos 27489920 vs 27489808",
        "16384 requested and 15328 written",
    ],
)
def test_an_errnoless_partial_write_on_an_almost_full_disk_says_disk_full(tmp_path, monkeypatch, message):
    # torch.save's and numpy's partial writes carry no errno: the free space decides
    error = RuntimeError(message) if "pos" in message else OSError(message)
    monkeypatch.setattr(errors.shutil, "disk_usage", lambda folder: Usage(10 << 20, 10 << 20, 4096))
    with pytest.raises(DiskFullError, match="disk full at"):
        result_files.atomic_write(tmp_path / "x.ckpt", _partial_write_then(error))
    monkeypatch.setattr(errors.shutil, "disk_usage", lambda folder: Usage(10 << 30, 0, 10 << 30))
    with pytest.raises(type(error), match=message.split()[-1]):  # space left: not a full disk, the error as it was
        result_files.atomic_write(tmp_path / "x.ckpt", _partial_write_then(error))


def test_a_checkpoint_save_on_a_full_disk_keeps_the_previous_checkpoint(tmp_path, monkeypatch):
    path = tmp_path / "last.ckpt"
    AtomicCheckpointIO().save_checkpoint({"step": 1}, path)

    def failing_save(obj, target):
        with open(target, "wb") as handle:
            handle.write(b"PK")
        raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 704 vs 598") from OSError(
            errno.ENOSPC, "No space"
        )

    monkeypatch.setattr(torch, "save", failing_save)
    with pytest.raises(DiskFullError, match=f"disk full at {path}"):
        AtomicCheckpointIO().save_checkpoint({"step": 2}, path)
    monkeypatch.undo()
    assert torch.load(path, weights_only=True) == {"step": 1} and os.listdir(tmp_path) == ["last.ckpt"]


def test_a_full_disk_met_by_a_logger_is_one_line_and_exit_status_2(capsys):
    with pytest.raises(SystemExit) as exit_:
        exit_if_disk_full("train.py", OSError(errno.ENOSPC, "No space left on device", "/runs/x/metrics.csv"))
    assert exit_.value.code == 2
    assert capsys.readouterr().err.splitlines() == [
        "train.py: error: disk full at /runs/x/metrics.csv: no space left to write it; free some space and run again"
    ]
    exit_if_disk_full("train.py", OSError(errno.EACCES, "Permission denied", "/x"))  # not a full disk: no exit


PROBE = """
import sys, torch
from m4depthu import result_files
from m4depthu.errors import DiskFullError
folder = sys.argv[1]
result_files.save_torch({"w": torch.zeros(1000)}, folder + "/last.ckpt")
try:
    result_files.save_torch({"w": torch.zeros(1_000_000)}, folder + "/last.ckpt")
except DiskFullError as error:
    print(error)
print(torch.load(folder + "/last.ckpt", weights_only=True)["w"].shape[0])
"""


@pytest.mark.slow
def test_a_real_full_tmpfs(tmp_path):
    """torch.save on a 1 MiB tmpfs (a user+mount namespace: skipped where not permitted)."""
    if shutil.which("unshare") is None:
        pytest.skip("no unshare")
    folder = tmp_path / "fs"
    folder.mkdir()
    script = f"mount -t tmpfs -o size=1m tmpfs {folder} && exec {sys.executable} -c '{PROBE}' {folder}"
    result = subprocess.run(
        ["unshare", "-rm", "sh", "-c", script], capture_output=True, text=True, cwd=REPO, timeout=120
    )
    if result.returncode != 0 and "Traceback" not in result.stderr:  # unshare or mount not permitted
        pytest.skip(f"cannot mount a tmpfs here: {result.stderr.strip()[:200]}")
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.splitlines() == [
        f"disk full at {folder}/last.ckpt: no space left to write it (its previous version "
        f"is kept); free some space and run again",
        "1000",
    ]
