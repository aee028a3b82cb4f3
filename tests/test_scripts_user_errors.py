"""One rule for train.py, eval.py and predict.py: a user error is one line on stderr, exit status
2, and nothing is created (no run folder, no logger run, no output file)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from m4depthu.errors import remove_if_only_bookkeeping
from m4depthu.model.checkpoint import save_network
from m4depthu.model.network import M4DepthU
from tests.helpers import REPO


def run_script(script: str, *args: str, cwd: Path = REPO) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(REPO / script), *args], cwd=cwd, capture_output=True, text=True, timeout=300
    )


def assert_user_error(result: subprocess.CompletedProcess, script: str, *needles: str) -> None:
    assert result.returncode == 2, result.stderr[-3000:]
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith(f"{script}: error: ")]
    assert len(errors) == 1 and "Traceback" not in result.stderr, result.stderr[-3000:]
    for needle in needles:
        assert needle in errors[0], errors[0]


@pytest.mark.slow
def test_train_with_a_missing_dataset_creates_nothing(tmp_path):
    run_dir = tmp_path / "run"
    result = run_script(
        "train.py",
        "data=midair",
        f"paths.midair_root={tmp_path / 'no_midair'}",
        f"hydra.run.dir={run_dir}",
        "logger=wandb",
        f"paths.log_dir={tmp_path / 'logs'}",
    )
    assert_user_error(result, "train.py", "midair dataset root not found", str(tmp_path / "no_midair"))
    assert not run_dir.exists()
    assert not (tmp_path / "logs").exists()


@pytest.mark.slow
def test_train_with_enforce_tags_and_no_tags_creates_nothing(tmp_path):
    run_dir = tmp_path / "run"
    result = run_script(
        "train.py",
        "extras.enforce_tags=true",
        "tags=[]",
        f"hydra.run.dir={run_dir}",
        "logger=wandb",
        f"paths.log_dir={tmp_path / 'logs'}",
    )
    assert_user_error(result, "train.py", "no tags", "tags=[beta_sweep]", "extras.enforce_tags=false")
    assert not run_dir.exists()
    assert not (tmp_path / "logs").exists()


@pytest.mark.slow
def test_train_with_a_bad_cpu_threads_creates_nothing(tmp_path):
    run_dir = tmp_path / "run"
    result = run_script(
        "train.py", "cpu_threads=many", f"hydra.run.dir={run_dir}", "logger=csv", f"paths.log_dir={tmp_path / 'logs'}"
    )
    assert_user_error(result, "train.py", "cpu_threads='many'", "auto, torch, or a positive number")
    assert not run_dir.exists()


@pytest.mark.slow
def test_a_user_error_keeps_a_run_folder_that_existed_with_its_files(tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "notes.log").write_text("my notes\n")
    result = run_script(
        "train.py", "cpu_threads=many", f"hydra.run.dir={run_dir}", "logger=csv", f"paths.log_dir={tmp_path / 'logs'}"
    )
    assert_user_error(result, "train.py", "cpu_threads='many'")
    assert sorted(p.name for p in run_dir.iterdir()) == ["notes.log"]
    assert (run_dir / "notes.log").read_text() == "my notes\n"


@pytest.mark.slow
def test_train_refuses_to_resume_a_network_only_checkpoint(tmp_path):
    exported = tmp_path / "net.ckpt"
    save_network(M4DepthU(levels=2), exported)
    run_dir = tmp_path / "run"
    result = run_script(
        "train.py",
        f"ckpt_path={exported}",
        f"hydra.run.dir={run_dir}",
        "logger=csv",
        f"paths.log_dir={tmp_path / 'logs'}",
    )
    assert_user_error(result, "train.py", f"ckpt_path={exported}", "holds a network only")
    assert not run_dir.exists()


def test_run_folder_is_removed_only_if_it_holds_nothing_but_bookkeeping(tmp_path):
    from m4depthu.run_folders import record_before

    bare, used = tmp_path / "bare", tmp_path / "used"
    record_before(bare)  # as the run starts (m4depthu.run_folders.RecordRunFolder): neither exists yet
    record_before(used)
    (bare / ".hydra").mkdir(parents=True)
    (bare / "train.log").write_text("")
    assert remove_if_only_bookkeeping(bare) and not bare.exists()
    (used / ".hydra").mkdir(parents=True)
    (used / "checkpoints").mkdir()
    assert not remove_if_only_bookkeeping(used) and used.exists()
    assert not remove_if_only_bookkeeping(tmp_path / "absent")


@pytest.mark.slow
@pytest.mark.parametrize("script, config", [("eval.py", "eval"), ("predict.py", "predict")])
def test_help_lists_the_scripts_own_options_only(script, config, tmp_path):
    import re

    from omegaconf import OmegaConf

    from tests.helpers import compose_config

    result = run_script(script, "--help", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    options = result.stdout.split("== Options ==")[1].split("== Config")[0]
    for foreign in ("loss: urho", "experiment:", "model/optimizer"):
        assert foreign not in result.stdout
    # train.py's schedule group; data.schedule (a key of the data option, indented) is eval.py's too
    assert not re.search(r"^schedule:", result.stdout, re.MULTILINE)
    # Every key the help names exists in the script's configuration (the text cannot drift away).
    named = set(re.findall(r"(?<![\w.+<>])([a-z_]+)=", options))
    keys = set(
        OmegaConf.to_container(compose_config(config, ["ckpt_path=x"] if config == "eval" else []), resolve=False)
    )
    assert named and named <= keys | {"data"}, named - keys
