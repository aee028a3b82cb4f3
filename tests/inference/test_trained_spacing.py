"""A checkpoint records the frame spacing it was trained with; predict.py's min_baseline=auto, the
Predictor's and the ROS node's min_translation=auto follow it."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from m4depthu.inference.predict_inputs import FramePlan, choose_keyframes
from m4depthu.inference.predictor import DEFAULT_MIN_TRANSLATION, Predictor
from m4depthu.model.checkpoint import save_network
from m4depthu.ros.parameters import parse_parameters
from tests.helpers import tiny_net


def _plan(by_time: bool) -> FramePlan:
    poses = np.tile(np.eye(4), (20, 1, 1))
    poses[:, 0, 3] = np.arange(20) * 0.01  # 1 cm per frame
    names = [f"{i}" for i in range(20)]
    ok = np.full(20, "exact", dtype=object)
    return FramePlan(names, poses, ok, np.ones(20, dtype=bool), None, by_time, {})


def test_min_baseline_auto_follows_the_trained_spacing_whatever_the_association():
    auto = SimpleNamespace(min_baseline=None, frame_stride=None)
    for by_time in (True, False):
        plan = _plan(by_time)
        keep = choose_keyframes(plan, auto, {"min_baseline": 0.045, "frame_stride": None})
        assert np.flatnonzero(keep).tolist() == [0, 5, 10, 15] and plan.min_baseline == 0.045
        keep = choose_keyframes(_plan(by_time), auto, {"min_baseline": 0.0, "frame_stride": 4})
        assert np.flatnonzero(keep).tolist() == [0, 4, 8, 12, 16]
    # no recorded spacing: the former rule (1.25 m by time, every frame in order)
    assert choose_keyframes(_plan(False), auto, None).all()
    assert np.flatnonzero(choose_keyframes(_plan(True), auto, None)).tolist() == [0]
    # an explicit value wins
    explicit = SimpleNamespace(min_baseline=0.0, frame_stride=None)
    assert choose_keyframes(_plan(True), explicit, {"min_baseline": 0.05, "frame_stride": None}).all()


def test_the_predictor_and_the_node_default_to_the_trained_spacing(tmp_path):
    save_network(tiny_net(), tmp_path / "plain.ckpt")
    save_network(
        tiny_net(), tmp_path / "tuned.ckpt", extra={"frame_spacing": {"min_baseline": 0.05, "frame_stride": None}}
    )
    assert (
        Predictor.from_checkpoint(tmp_path / "plain.ckpt", input_size=(64, 64)).min_translation
        == DEFAULT_MIN_TRANSLATION
    )
    assert Predictor.from_checkpoint(tmp_path / "tuned.ckpt", input_size=(64, 64)).min_translation == 0.05
    assert (
        Predictor.from_checkpoint(tmp_path / "tuned.ckpt", input_size=(64, 64), min_translation=0.2).min_translation
        == 0.2
    )
    assert parse_parameters({"checkpoint": "c"}).min_translation is None  # auto
    assert parse_parameters({"checkpoint": "c", "min_translation": 0.1}).min_translation == 0.1


def test_predict_reads_the_spacing_from_the_checkpoint(tmp_path):
    from omegaconf import OmegaConf

    from m4depthu.inference.predict_inputs import checkpoint_spacing

    spacing = {"min_baseline": 0.02, "frame_stride": None}
    save_network(tiny_net(), tmp_path / "tuned.ckpt", extra={"frame_spacing": spacing})
    save_network(tiny_net(), tmp_path / "plain.ckpt")
    assert checkpoint_spacing(OmegaConf.create({"ckpt_path": str(tmp_path / "tuned.ckpt")})) == spacing
    assert checkpoint_spacing(OmegaConf.create({"ckpt_path": str(tmp_path / "plain.ckpt")})) is None
    assert checkpoint_spacing(OmegaConf.create({"ckpt_path": str(tmp_path / "none.ckpt")})) is None
