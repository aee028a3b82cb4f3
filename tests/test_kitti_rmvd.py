"""data=kitti_rmvd (paper Table II): key-frame CSVs from a KITTI raw root, causal streaming of exactly
the 93 key frames, the fit of full-size frames, the benchmark's metrics and the Table II file.

The fake KITTI root (tests/fake_datasets.py) has the real layout with tiny 20x60 frames: for every
key frame k, frames k-6 .. k+2 (the two after it must never be read).
"""

from __future__ import annotations

import json
import math
import re
import shutil

import numpy as np
import pandas as pd
import pytest
import torch

import m4depthu.data.kitti_rmvd as kitti_rmvd_module
from m4depthu.data.base import DatasetRootError
from m4depthu.data.csv_split import SplitError
from m4depthu.data.kitti_rmvd import KittiRMVDSource, fit_frame, fit_offset
from m4depthu.data.kitti_rmvd_splits import NUM_KEYFRAMES, generate_rmvd_splits, read_keyframes
from m4depthu.data.kitti_rmvd_splits import main as generator_main
from m4depthu.data.windows import StreamingDataset
from m4depthu.evaluation.protocol import EvaluationProtocol
from m4depthu.metrics.robustmvd import RobustMVDMetrics, rmvd_sparsification
from tests.fake_datasets import write_fake_kitti_rmvd
from tests.helpers import compose_config, tiny_net

FRAME = re.compile(r"/(\d{10})\.png$")


@pytest.fixture(scope="module")
def fake(tmp_path_factory):
    """A fake KITTI root, its default key-frame split (3 frames at stride 2) and the key list."""
    tmp = tmp_path_factory.mktemp("kitti_rmvd")
    root = write_fake_kitti_rmvd(tmp / "kitti")
    split = tmp / "splits" / "context3_stride2"
    generate_rmvd_splits(root, split)
    return {"tmp": tmp, "root": root, "split": split, "keys": read_keyframes()}


def test_the_split_holds_the_93_benchmark_key_frames_each_with_earlier_frames_only(fake):
    files = sorted(fake["split"].rglob("*.csv"))
    assert len(files) == NUM_KEYFRAMES == 93
    keys = {k.sample_name: k for k in fake["keys"]}
    seen = []
    for path in files:
        table = pd.read_csv(path, sep="\t")
        key = keys[table["sample_name"].iloc[-1]]
        seen.append(key.sample_name)
        assert table["frame"].tolist() == [key.frame - 6, key.frame - 4, key.frame - 2, key.frame]
        assert table["id"].tolist() == [0, 1, 2, 3]
        assert set(table["depth"]) == {key.depth()}  # the key frame's annotated depth ("train"/"val" part)
        assert table["camera_l"].iloc[-1] == key.image()
        # fake OXTS: 1 m per frame along the IMU's x axis = the camera's z axis; no rotation
        np.testing.assert_allclose(table[["tx", "ty", "tz"]].to_numpy()[1:], [[0, 0, 2]] * 3, atol=1e-6)
        np.testing.assert_allclose(table[["qw", "qx", "qy", "qz"]].to_numpy(), [[1, 0, 0, 0]] * 4, atol=1e-9)
        np.testing.assert_allclose(table[["fx", "fy", "cx", "cy"]].iloc[0], [50 / 60, 50 / 20, 0.5, 0.5])
    assert sorted(seen) == sorted(keys)
    assert "2011_10_03_drive_0027_part23/key4354" in seen and "2011_09_30_drive_0016/key11" in seen


def test_context_length_and_stride_are_parameters(fake, tmp_path):
    key = fake["keys"][0]  # 2011_09_30_drive_0016/key11
    generate_rmvd_splits(fake["root"], tmp_path / "s", context_frames=5, context_stride=1, keyframes=[key])
    table = pd.read_csv(tmp_path / "s" / key.drive / f"key_{key.frame:010d}.csv", sep="\t")
    assert table["frame"].tolist() == list(range(key.frame - 5, key.frame + 1))
    np.testing.assert_allclose(table["tz"].to_numpy()[1:], 1.0, atol=1e-6)


def _stream_rows(source: KittiRMVDSource):
    """Every item of the test stream with the protocol's decision: (sample_id, frame, evaluated)."""
    protocol = EvaluationProtocol.from_dataset_name("kitti_rmvd")
    source.configure_protocol(protocol)
    dataset = StreamingDataset(source)
    rows = []
    for index in range(len(dataset)):
        item = dataset[index]
        depth = item["depth"]  # (T = 1, 1, H, W) = one frame as (B, 1, H, W)
        (row,) = protocol.update(
            depth.clamp(min=1.0), torch.rand_like(depth), depth, item["new_traj"], return_frame_metrics=True
        )
        rows.append((item["sample_id"], row is not None, item))
    return protocol, rows


@pytest.mark.slow
def test_the_stream_scores_exactly_the_key_frames_and_never_reads_a_later_frame(fake, monkeypatch):
    read = []
    original = kitti_rmvd_module.read_color
    monkeypatch.setattr(kitti_rmvd_module, "read_color", lambda path: read.append(str(path)) or original(path))
    source = KittiRMVDSource(fake["root"], fake["split"], (32, 64))
    protocol, rows = _stream_rows(source)
    assert len(rows) == 4 * 93 and len(read) == 4 * 93
    evaluated = [(sample_id, item) for sample_id, scored, item in rows if scored]
    assert len(evaluated) == 93 and protocol.compute()["RMVD_num_images"] == 93
    # the scored frame of each sequence is its key frame, after its 3 context frames
    names = [
        source.trajectories[t].table["sample_name"].iloc[r]
        for t, r in ((i, len(tr) - 1) for i, tr in enumerate(source.trajectories))
    ]
    assert sorted(names) == sorted(k.sample_name for k in fake["keys"])
    for sample_id, item in evaluated:
        assert sample_id.endswith(":3")
    for k, (_, scored, item) in enumerate(rows):
        assert scored == (k % 4 == 3)
        assert bool(item["new_traj"][0]) == (k % 4 == 0)  # memory reset at each sequence's first frame
        if not scored:
            assert not item["depth"].any()  # no ground truth is read for a context frame
    # every image read belongs to its sequence and is not after its key frame
    for k, path in enumerate(read):
        table = source.trajectories[k // 4].table
        assert int(FRAME.search(path).group(1)) == table["frame"].iloc[k % 4] <= table["frame"].iloc[-1]


def test_fit_pad_and_crop_of_a_full_size_kitti_frame():
    image = np.random.default_rng(0).random((375, 1242, 3), dtype=np.float32)
    depth = np.arange(375 * 1242, dtype=np.float32).reshape(375, 1242) + 1
    padded_image, padded_depth = fit_frame(image, depth, (384, 1280), "pad")
    assert padded_image.shape == (384, 1280, 3) and padded_depth.shape == (384, 1280)
    np.testing.assert_array_equal(padded_image[:375, :1242], image)  # no resampling
    np.testing.assert_array_equal(padded_depth[:375, :1242], depth)
    assert not padded_depth[375:].any() and not padded_depth[:, 1242:].any()  # padding is invalid gt
    np.testing.assert_array_equal(padded_image[383, 1279], image[374, 1241])  # edge pixels repeated
    assert fit_offset((375, 1242), (384, 1280), "pad") == (0, 0)
    crop_image, crop_depth = fit_frame(image, depth, (320, 1216), "crop")
    assert fit_offset((375, 1242), (320, 1216), "crop") == (55, 13)
    np.testing.assert_array_equal(crop_depth, depth[55:, 13:1229])
    np.testing.assert_array_equal(crop_image, image[55:, 13:1229])
    with pytest.raises(ValueError, match=r"375x1242 frame does not fit in data.image_size=\[320, 1216\]"):
        fit_frame(image, depth, (320, 1216), "pad")
    with pytest.raises(ValueError, match=r"smaller than data.image_size"):
        fit_frame(image, depth, (384, 1280), "crop")
    with pytest.raises(ValueError, match=r"data.fit='resize'"):
        fit_offset((375, 1242), (384, 1280), "resize")


def test_intrinsics_follow_the_fit(fake):
    pad = KittiRMVDSource(fake["root"], fake["split"], (32, 64))
    crop = KittiRMVDSource(fake["root"], fake["split"], (16, 48), fit="crop")
    focal, principal = pad.camera(0, 3)
    np.testing.assert_allclose(focal, [50, 50])
    np.testing.assert_allclose(principal, [30, 10])  # native pixels: padding at the bottom/right moves nothing
    focal, principal = crop.camera(0, 3)
    np.testing.assert_allclose(focal, [50, 50])
    np.testing.assert_allclose(principal, [30 - 6, 10 - 4])  # crop offset (top 4, left 6)
    image, depth = crop.load_frame(0, 3)
    assert image.shape == (16, 48, 3) and depth.shape == (16, 48)


def test_robust_mvd_metrics_against_a_hand_computation():
    gt = torch.tensor([[[[0.0, 2.0, 100.0, 200.0], [4.0, 0.05, 10.0, 0.0]]]])
    est = torch.tensor([[[[5.0, 2.02, 90.0, 250.0], [0.0, 0.05, 10.2, 7.0]]]])
    unc = torch.rand_like(gt)
    metrics = RobustMVDMetrics()
    metrics.update(est, gt, unc)
    # clip to [0.1, 100]: 250 -> 100, 0 -> 0.1, 0.05 -> 0.1; gt > 0 (no 80 m limit): 6 pixels
    rel = [0.02 / 2, 10 / 100, 100 / 200, 3.9 / 4, 0.05 / 0.05, 0.2 / 10]
    inliers = [1, 0, 0, 0, 0, 1]  # max(g/e, e/g) < 1.03: 2.02/2 = 1.01 and 10.2/10 = 1.02
    out = metrics.compute()
    assert out["RMVD_AbsRel"].item() == pytest.approx(np.mean(rel))
    assert out["RMVD_Inliers103"].item() == pytest.approx(np.mean(inliers))
    clipped = est.clamp(0.1, 100)
    assert out["RMVD_AuSE"].item() == pytest.approx(rmvd_sparsification(clipped[0, 0], gt[0, 0], unc[0, 0])[0])
    # per-image mean: a second image with AbsRel 0 halves it; an image without gt does not count
    metrics.update(torch.full_like(gt, 5.0), torch.full_like(gt, 5.0), unc)
    metrics.update(est, torch.zeros_like(gt), unc)
    out = metrics.compute()
    assert out["RMVD_AbsRel"].item() == pytest.approx(np.mean(rel) / 2)
    assert out["RMVD_num_images"].item() == 2


def test_missing_drive_and_key_frame_outside_its_drive_are_named(fake, tmp_path):
    root = write_fake_kitti_rmvd(tmp_path / "kitti", skip_drives=("2011_09_30_drive_0018_sync",))
    with pytest.raises(DatasetRootError, match=r"KITTI drive 2011_09_30_drive_0018_sync not found"):
        generate_rmvd_splits(root, tmp_path / "out")
    assert not (tmp_path / "out").exists()  # nothing written before every key frame is checked
    for part in ("2011_09_30", "train"):
        drive = "2011_09_30_drive_0018_sync"
        shutil.copytree(fake["root"] / part / drive, root / part / drive)
    (root / "2011_10_03" / "2011_10_03_drive_0027_sync" / "image_02" / "data" / "0000004354.png").unlink()
    with pytest.raises(
        SplitError,
        match=r"key frame 2011_10_03_drive_0027_part23/key4354 \(frame 4354\) is outside drive "
        r"2011_10_03_drive_0027_sync: .* holds frames 175..4356",
    ):
        generate_rmvd_splits(root, tmp_path / "out")
    with pytest.raises(
        SplitError, match=r"key11 is frame 11 .* would start at frame -1, before the drive's first frame"
    ):
        generate_rmvd_splits(fake["root"], tmp_path / "out", context_frames=6, context_stride=2)


def test_generator_command_line_reports_a_missing_root(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        generator_main(["--root", str(tmp_path / "nowhere"), "--out", str(tmp_path / "out")])
    assert exit_info.value.code == 2
    assert "error: KITTI root not found" in capsys.readouterr().err


def test_a_split_of_another_context_or_incomplete_is_refused(fake, tmp_path):
    with pytest.raises(SplitError, match=r"not 5 context frames at stride 2 .*data.context_frames"):
        KittiRMVDSource(fake["root"], fake["split"], (32, 64), context_frames=5, context_stride=2)
    partial = tmp_path / "partial"
    shutil.copytree(fake["split"], partial)
    next(partial.rglob("*.csv")).unlink()
    with pytest.raises(
        SplitError, match=r"holds 92 key-frame CSVs, the benchmark has 93: missing \['2011_09_30_drive_0016"
    ):
        KittiRMVDSource(fake["root"], partial, (32, 64))


@pytest.mark.slow
def test_eval_writes_table_ii_with_the_benchmark_metrics_and_time(fake, tmp_path):
    from m4depthu.evaluation.run import evaluate
    from m4depthu.model.checkpoint import save_network

    save_network(tiny_net(levels=4), tmp_path / "net.ckpt")
    out = tmp_path / "eval"
    cfg = compose_config(
        "eval",
        [
            "data=kitti_rmvd",
            f"paths.kitti_root={fake['root']}",
            f"paths.kitti_rmvd_splits={tmp_path / 'splits'}",
            "data.image_size=[32,64]",
            "data.num_workers=0",
            "progress=false",
            "plots=false",
            "num_samples=0",
            "max_frames=12",
            "device=cpu",
            "cpu_threads=1",
            f"ckpt_path={tmp_path / 'net.ckpt'}",
            f"paths.output_dir={out}",
        ],
    )
    results = evaluate(cfg)
    assert (tmp_path / "splits" / "context3_stride2").is_dir()  # written from the KITTI root on first use
    (row,) = results.values()
    assert row["num_images"] == 3 and row["RMVD_num_images"] == 3  # 12 frames = 3 key frames
    assert math.isfinite(row["RMVD_AbsRel"]) and math.isfinite(row["AbsRel"])
    summary = json.loads((out / "metrics.json").read_text())
    (ms,) = summary["ms_per_frame"].values()
    assert ms > 0 and summary["timing_device"]
    frames = pd.read_csv(out / "per_frame.csv")
    assert frames["sample_id"].str.endswith(":3").all() and len(frames) == 3
    table = (out / "metrics.md").read_text()
    assert "## Table II" in table and "| Robust MVD | no | 0.071 | 0.017 | 60 | paper |" in table
    assert f"| {next(iter(results))} (this run) | yes | {row['RMVD_AbsRel']:.3f} |" in table
    assert summary["timing_device"] in table


def test_bad_options_are_named_before_anything_is_read(fake, tmp_path):
    from m4depthu.evaluation.models import build_test_dataset
    from m4depthu.evaluation.run import EvaluationError

    base = ["data=kitti_rmvd", "ckpt_path=x", f"paths.kitti_root={fake['root']}", f"paths.kitti_rmvd_splits={tmp_path}"]
    for override, message in (
        ("data.fit=resize", r"invalid data configuration: data.fit='resize': expected one of"),
        ("data.context_stride=0", r"data.context_stride=0: expected an integer >= 1"),
        ("data.context_frames=0", r"data.context_frames=0: expected an integer >= 1"),
    ):
        with pytest.raises(EvaluationError, match=message):
            build_test_dataset(compose_config("eval", [*base, override]).data)
    assert not any(tmp_path.iterdir())


def test_table_ii_lays_out_the_paper_rows_beside_this_run():
    from m4depthu.evaluation.table_ii import ms_per_frame, table_ii_markdown

    assert ms_per_frame([9.0, 9.0, 9.0, 0.010, 0.030]) == pytest.approx(20.0)  # warm-up frames left out
    row = {
        "RMVD_AbsRel": 0.0912,
        "RMVD_AuSE": 0.0234,
        "RMVD_num_images": 93.0,
        "AbsRel": 0.15,
        "Delta1": 0.8,
        "RMVD_Inliers103": 0.3,
        "AuSE_AbsRel": 0.02,
    }
    text = table_ii_markdown(
        {"M4Depth+U_rho": row}, {"M4Depth+U_rho": 412.34}, "AMD EPYC 7B13 (2 threads)", (384, 1280), 4
    )
    lines = text.splitlines()
    assert lines[0] == "| Method | Causal | AbsRel ↓ | AuSE ↓ | Time [ms] | Source |"
    assert lines[2:7] == [
        "| MVSNet | no | 0.140 | 0.025 | 150 | paper |",
        "| Fast-MVSNet | no | 0.121 | 0.034 | 350 | paper |",
        "| Vis-MVSNet | no | 0.103 | 0.028 | 820 | paper |",
        "| Robust MVD | no | 0.071 | 0.017 | 60 | paper |",
        "| M4Depth+U_rho | yes | 0.086 | 0.020 | 26 | paper (V100) |",
    ]
    assert lines[7] == "| M4Depth+U_rho (this run) | yes | 0.091 | 0.023 | 412.3 | this run |"
    assert "| M4Depth+U_rho | 0.150 | 0.091 | 0.800 | 0.300 | 0.020 | 0.023 |" in lines
    assert "on **AMD EPYC 7B13 (2 threads)**" in text and "384x1280" in text and "M4Depth+U_rho: 93" in text
