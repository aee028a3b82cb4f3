"""A built wheel carries its configuration and console scripts: they run from any folder."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile

import cv2
import numpy as np
import pytest
import torch

from m4depthu.model import M4DepthU
from m4depthu.model.checkpoint import save_network
from m4depthu.poses.rigid import make_pose, quaternion_to_matrix, save_tum
from tests.helpers import REPO


@pytest.mark.slow
def test_wheel_console_scripts_run_from_another_folder(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(wheels), str(REPO)],
        check=True,
        timeout=300,
        cwd=tmp_path,
    )
    (wheel,) = wheels.glob("m4depthu-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "m4depthu/conf/train.yaml" in names and "m4depthu/conf/data/midair.yaml" in names
    assert any(n.endswith("entry_points.txt") for n in names)
    target = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
        check=True,
        timeout=300,
    )
    # The wheel's package, not the repository's, and nothing of the repository in the working folder.
    env = dict(os.environ, PYTHONPATH=str(target), WANDB_MODE="offline")
    work = tmp_path / "elsewhere"
    work.mkdir()
    which = subprocess.run(
        [sys.executable, "-c", "import m4depthu; print(m4depthu.__file__)"],
        env=env,
        cwd=work,
        capture_output=True,
        text=True,
        check=True,
    )
    assert which.stdout.strip().startswith(str(target))

    job = subprocess.run(
        [str(target / "bin" / "m4depthu-train"), "--cfg", "job"],
        env=env,
        cwd=work,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert job.returncode == 0, job.stderr[-2000:]
    assert "task_name: train" in job.stdout and "RelativeParallaxLoss" in job.stdout

    # A tiny prediction: 3 frames, a 2-level network.
    (work / "frames").mkdir()
    for t in range(3):
        cv2.imwrite(
            str(work / "frames" / f"{t:02d}.png"), np.random.default_rng(t).integers(0, 255, (32, 48, 3), np.uint8)
        )
    poses = make_pose(quaternion_to_matrix(np.tile([1.0, 0, 0, 0], (3, 1))), [[0, 0, 0.5 * t] for t in range(3)])
    save_tum(work / "traj.txt", np.arange(3) * 0.1, poses)
    torch.manual_seed(0)
    save_network(M4DepthU(levels=2, encoder_channels=(8, 8)), work / "net.ckpt")
    done = subprocess.run(
        [
            str(target / "bin" / "m4depthu-predict"),
            "input=frames",
            "poses=traj.txt",
            "intrinsics=[30,30,24,16]",
            "ckpt_path=net.ckpt",
            "input_size=[32,48]",
            "output_dir=out",
            "save_preview=false",
        ],
        env=env,
        cwd=work,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert len((work / "out" / "frames.csv").read_text().splitlines()) == 4
    assert (work / "out" / "depth" / "02.npy").exists()
