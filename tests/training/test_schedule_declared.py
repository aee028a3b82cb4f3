"""A data option declares its training schedule (data.schedule); one that declares none trains with
schedule/default.yaml and train.py says so."""

from __future__ import annotations

from m4depthu.training.schedule_notice import schedule_notice
from tests.data.recordings import SAMPLE_OPTIONS
from tests.helpers import compose_config


def test_each_data_option_brings_the_schedule_it_declares():
    recording = compose_config("train", ["data=tum_rgbd", *SAMPLE_OPTIONS])
    assert recording.data.schedule == "finetune" and recording.trainer.max_steps == 400
    assert recording.model.scheduler._target_.endswith(".warmup_cosine") and recording.model.val_ause_stride == 1
    synthetic = compose_config("train")
    assert synthetic.data.schedule == "synthetic" and synthetic.trainer.max_steps == 800
    assert compose_config("train", ["data=midair"]).trainer.max_steps == 250000


def test_a_set_without_a_schedule_gets_the_default_and_is_told(capsys):
    kitti = compose_config("train", ["data=kitti"])
    assert kitti.data.schedule is None and kitti.model.scheduler._target_.endswith(".constant")
    notice = schedule_notice(kitti, "default", "kitti")
    assert notice is not None and "data=kitti declares no schedule" in notice and "schedule/default.yaml" in notice
    assert "constant learning rate (0.0001)" in notice
    assert schedule_notice(compose_config("train"), "synthetic", "synthetic") is None
    assert schedule_notice(kitti, "finetune", "kitti") is None  # chosen on the command line
    # the command line's schedule wins and needs no notice
    chosen = compose_config("train", ["data=kitti", "schedule=finetune"])
    assert chosen.trainer.max_steps == 400
