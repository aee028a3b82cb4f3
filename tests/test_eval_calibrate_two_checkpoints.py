"""``eval.py calibrate=true`` with two checkpoints of one file name: two calibrated copies, each
named in metrics.json beside its own model."""

from __future__ import annotations

import json

import pytest
import torch

from m4depthu.evaluation.calibrate import calibrated_names
from m4depthu.evaluation.run import EvaluationError, evaluate
from m4depthu.model.checkpoint import load_network, save_network
from tests.helpers import REPO, compose_config, tiny_net


def test_calibrated_copies_of_sources_of_one_name_get_distinct_names(tmp_path):
    runs = tmp_path / "runs"
    assert calibrated_names([runs / "a" / "checkpoints" / "last.ckpt", runs / "b" / "checkpoints" / "last.ckpt"]) == [
        "a_checkpoints_last.calibrated.ckpt",
        "b_checkpoints_last.calibrated.ckpt",
    ]
    assert calibrated_names([runs / "urho.ckpt", runs / "uz.ckpt"]) == ["urho.calibrated.ckpt", "uz.calibrated.ckpt"]
    assert calibrated_names([runs / "x.ckpt", runs / "x.ckpt"]) == ["x.1.calibrated.ckpt", "x.2.calibrated.ckpt"]


SPLITS = REPO / "data_cache" / "synthetic" / "splits"


@pytest.fixture(scope="module")
def short_splits(tmp_path_factory):
    """One trajectory of a few frames for validation and for the test (from the synthetic set)."""
    from hydra.utils import instantiate

    instantiate(
        compose_config("eval", [f"paths.cache_dir={REPO / 'data_cache'}", "data=synthetic", "ckpt_path=x"]).data
    ).prepare_data()
    root = tmp_path_factory.mktemp("splits")
    for split, csv, rows in (
        ("val", "train_data/Kite_training/sunny/traj_0001.csv", 5),
        ("test", "test_data/Kite_training/sunny/traj_0000.csv", 2),
    ):
        target = root / split / csv.split("/", 1)[1]
        target.parent.mkdir(parents=True)
        target.write_text("".join((SPLITS / csv).read_text().splitlines(keepends=True)[: rows + 1]))
    return [f"data.val_split={root / 'val'}", "data.val_trajectories=[traj_0001]", f"data.test_split={root / 'test'}"]


def _eval_cfg(tmp_path, splits, *overrides):
    return compose_config(
        "eval",
        [
            f"paths.cache_dir={REPO / 'data_cache'}",
            "data=synthetic",
            "data.num_workers=0",
            "progress=false",
            "num_samples=0",
            "plots=false",
            "per_frame_metrics=false",
            f"paths.output_dir={tmp_path / 'out'}",
            *splits,
            *overrides,
        ],
    )


@pytest.fixture
def two_runs(tmp_path):
    paths = []
    for seed, run in enumerate(("a", "b")):
        path = tmp_path / run / "last.ckpt"
        path.parent.mkdir()
        save_network(tiny_net(levels=2, seed=seed), path)
        paths.append(path)
    return paths


@pytest.mark.slow
def test_two_checkpoints_named_last_get_a_calibrated_copy_each(tmp_path, two_runs, short_splits):
    a, b = two_runs
    evaluate(
        _eval_cfg(
            tmp_path,
            short_splits,
            f"ckpt_path={a}",
            f"compare_ckpt_path={b}",
            "calibrate=true",
            "calibration.method=scale",
            "data.image_size=[32,32]",
        )
    )
    summary = json.loads((tmp_path / "out" / "metrics.json").read_text())
    files = {
        label: method["checkpoint"] for label, method in summary["methods"].items() if label.endswith("calibrated")
    }
    assert len(set(files.values())) == 2
    for source, copy in zip((a, b), files.values()):
        calibrated, raw = load_network(copy), load_network(source)
        assert calibrated.uncertainty_calibration is not None
        for name, weight in raw.state_dict().items():  # each copy holds its own source's weights
            assert torch.equal(calibrated.state_dict()[name], weight), (copy, name)


@pytest.mark.slow
def test_a_bad_image_size_is_refused_before_the_calibration(tmp_path, two_runs, short_splits):
    a, _ = two_runs
    with pytest.raises(EvaluationError, match=r"data.image_size=\[42, 42\] is not a multiple of 2\^levels = 4"):
        evaluate(_eval_cfg(tmp_path, short_splits, f"ckpt_path={a}", "calibrate=true", "data.image_size=[42,42]"))
    assert not list(tmp_path.rglob("*.calibrated.ckpt"))
