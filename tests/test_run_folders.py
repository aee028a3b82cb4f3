"""Every run gets a folder of its own (two runs started in the same second included), and a user
error removes only what the run created in it."""

from __future__ import annotations

import subprocess
import sys

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import open_dict

from m4depthu import run_folders
from m4depthu.errors import remove_if_only_bookkeeping
from tests.helpers import CONF, REPO


@pytest.fixture(autouse=True)
def _fresh_records():
    run_folders.forget_records()
    yield
    run_folders.forget_records()


CLAIM = """
import sys
from m4depthu import run_folders
run_folders._claiming = True
print(run_folders.unique_run_dir(sys.argv[1]))
"""


def test_two_processes_claiming_the_same_time_get_different_folders(tmp_path):
    base = str(tmp_path / "runs" / "2026-01-01_00-00-00")
    processes = [
        subprocess.Popen([sys.executable, "-c", CLAIM, base], stdout=subprocess.PIPE, text=True, cwd=REPO)
        for _ in range(2)
    ]
    folders = {process.communicate(timeout=60)[0].strip() for process in processes}
    assert folders == {base, f"{base}_1"}


def test_a_folder_is_claimed_once_per_process_and_only_when_a_run_starts(tmp_path):
    base = str(tmp_path / "t")
    assert run_folders.unique_run_dir(base) == base and not (tmp_path / "t").exists()  # --cfg: nothing created
    (tmp_path / "t").mkdir()  # another run of the same second
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("train", [f"paths.log_dir={tmp_path}", "task_name=x"], return_hydra_config=True)
    with open_dict(cfg):
        cfg.hydra.run.dir = "${m4depthu_unique_dir:" + base + "}"
    run_folders.RecordRunFolder().on_run_start(cfg)
    assert str(cfg.hydra.run.dir) == f"{base}_1" == str(cfg.hydra.run.dir)  # Hydra and Lightning read it again
    assert (tmp_path / "t_1").is_dir() and not (tmp_path / "t_2").exists()
    assert run_folders.unique_run_dir(str(tmp_path / "t+1s")) == f"{base}_1"  # read again a second later


def test_the_default_run_folder_is_claimed_by_the_callback(tmp_path):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("train", [f"paths.log_dir={tmp_path}"], return_hydra_config=True)
    callbacks = cfg.hydra.callbacks
    assert callbacks.run_folder._target_ == "m4depthu.run_folders.RecordRunFolder"
    run_folders.RecordRunFolder().on_run_start(cfg)
    assert [p.parent for p in (tmp_path / "train" / "runs").iterdir()] == [tmp_path / "train" / "runs"]


def _hydra_writes_into(folder):
    (folder / ".hydra").mkdir(parents=True, exist_ok=True)
    (folder / ".hydra" / "config.yaml").write_text("x: 1\n")
    with open(folder / "train.log", "a") as log:
        log.write("error\n")


def test_a_user_error_keeps_a_folder_that_existed_and_what_it_held(tmp_path):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "notes.log").write_text("my notes\n")
    run_folders.record_before(folder)
    _hydra_writes_into(folder)
    assert not remove_if_only_bookkeeping(folder)
    assert sorted(p.name for p in folder.iterdir()) == ["notes.log"]
    assert (folder / "notes.log").read_text() == "my notes\n"


def test_a_user_error_removes_a_folder_the_run_created(tmp_path):
    folder = tmp_path / "new"
    run_folders.record_before(folder)
    _hydra_writes_into(folder)
    assert remove_if_only_bookkeeping(folder) and not folder.exists()
    # a multirun job folder inside a sweep folder that the run created
    sweep = tmp_path / "sweep"
    run_folders.record_before(sweep)
    _hydra_writes_into(sweep / "0_loss.beta=1")
    assert remove_if_only_bookkeeping(sweep / "0_loss.beta=1") and not (sweep / "0_loss.beta=1").exists()


def test_without_a_record_nothing_is_removed(tmp_path):
    _hydra_writes_into(tmp_path / "unknown")
    assert not remove_if_only_bookkeeping(tmp_path / "unknown") and (tmp_path / "unknown" / "train.log").exists()
