"""eval.py's "trained at another size" warning: silent at the training size and at the test set's
protocol size (the paper's zero-shot KITTI 256x768 / TartanAir 384x512 from a 384x384 network),
one line at any other size."""

from __future__ import annotations

import pytest

from m4depthu.evaluation.run import evaluate
from m4depthu.evaluation.size_warning import size_warning
from m4depthu.model.checkpoint import save_network
from tests.fake_datasets import write_fake_kitti, write_fake_tartanair
from tests.helpers import compose_config, tiny_net

QUIET = [
    "data.num_workers=0",
    "progress=false",
    "num_samples=0",
    "plots=false",
    "per_frame_metrics=false",
    "device=cpu",
]


def test_no_warning_at_the_training_size_or_the_protocol_size():
    assert size_warning("a.ckpt", (384, 384), (384, 384), (256, 768), "kitti") is None
    assert size_warning("a.ckpt", (384, 384), (256, 768), (256, 768), "kitti") is None
    assert size_warning("a.ckpt", None, (128, 128), (384, 384), "midair") is None  # training size unknown


def test_warning_at_a_size_neither_the_checkpoint_nor_the_protocol_uses():
    line = size_warning("a.ckpt", (384, 384), (128, 384), (256, 768), "kitti")
    assert line == (
        "warning: a.ckpt was trained at [384, 384] but is evaluated at data.image_size=[128, 384], neither its "
        "training size nor the kitti protocol's [256, 768]; pass data.image_size=[384, 384] to evaluate it as "
        "trained or data.image_size=[256, 768] for the kitti protocol"
    )
    same = size_warning("a.ckpt", (384, 384), (192, 192), (384, 384), "midair")
    assert same is not None and same.count("data.image_size=[384, 384]") == 1
    assert size_warning("a.ckpt", (64, 64), (32, 32), None, "x").endswith(
        "pass data.image_size=[64, 64] to evaluate it as trained"
    )


@pytest.fixture(scope="module")
def midair_checkpoint(tmp_path_factory):
    """A 4-level network whose checkpoint says it was trained at 384x384 (Mid-Air's size)."""
    path = tmp_path_factory.mktemp("ckpt") / "midair384.ckpt"
    save_network(tiny_net(), path, extra={"input_size": [384, 384]})
    return path


def _evaluate(capsys, overrides: list[str]) -> str:
    evaluate(compose_config("eval", [*QUIET, *overrides]))
    return capsys.readouterr().out


@pytest.mark.slow
def test_kitti_zero_shot_at_256x768_is_not_warned_about_but_another_size_is(midair_checkpoint, tmp_path, capsys):
    root, split = write_fake_kitti(tmp_path / "kitti", sequences=1)
    base = [
        "data=kitti",
        f"paths.kitti_root={root}",
        f"data.test_split={split}",
        f"ckpt_path={midair_checkpoint}",
        "max_frames=1",
    ]
    out = _evaluate(capsys, [*base, f"paths.output_dir={tmp_path / 'protocol'}"])
    assert "256x768" in out and "warning" not in out
    out = _evaluate(capsys, [*base, "data.image_size=[64,192]", f"paths.output_dir={tmp_path / 'other'}"])
    assert (
        f"warning: {midair_checkpoint} was trained at [384, 384] but is evaluated at data.image_size=[64, 192], "
        "neither its training size nor the kitti protocol's [256, 768]"
    ) in out


@pytest.mark.slow
def test_tartanair_zero_shot_at_384x512_is_not_warned_about(midair_checkpoint, tmp_path, capsys):
    root, split = write_fake_tartanair(tmp_path / "tartanair", frames=2)
    out = _evaluate(
        capsys,
        [
            "data=tartanair_gascola",
            f"paths.tartanair_root={root}",
            f"data.test_split={split}",
            f"ckpt_path={midair_checkpoint}",
            "max_frames=1",
            f"paths.output_dir={tmp_path / 'out'}",
        ],
    )
    assert "384x512" in out and "warning" not in out
