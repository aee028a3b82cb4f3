"""eval.py end to end: Hydra config -> checkpoint(s) -> synthetic test stream -> result files.

The synthetic set (data=synthetic, generated into data_cache/ on first use) is cut to 3 rows per
trajectory CSV and read at 64x64 so that the network streams 12 frames per evaluation.
Random weights: the numbers are meaningless, but they must equal an independent computation.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import warnings
from pathlib import Path

import pandas as pd
import pytest
import torch
from hydra.utils import instantiate
from matplotlib.image import imread

from m4depthu.evaluation.protocol import EvaluationProtocol
from m4depthu.evaluation.run import EvaluationError, evaluate, method_labels, sample_targets, trajectory_key
from m4depthu.inference.precision import onednn_has_bf16_convolution
from m4depthu.model import M4DepthU
from m4depthu.model.checkpoint import load_network, save_network
from tests.helpers import REPO, compose_config

ROWS = 3  # rows kept per trajectory CSV (AuSE frames: i % 4 == 0 and not new_traj -> 4, 8)
SIZE = 64


def _compose(overrides: list[str]):
    return compose_config("eval", overrides)


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    """Checkpoints (U_rho, U_z), a short split of the synthetic test set, the base overrides."""
    tmp = tmp_path_factory.mktemp("eval")
    torch.manual_seed(0)
    # as a training checkpoint carries it (read back into metrics.json's "trained_on")
    run_config = {"data": {"train_split": "midair/train_data"}, "loss": {"uncertainty_mode": "relative"}}
    save_network(M4DepthU(uncertainty_mode="relative"), tmp / "urho.ckpt", extra={"run_config": run_config})
    save_network(M4DepthU(uncertainty_mode="probabilistic"), tmp / "uz.ckpt")
    base = [
        f"paths.cache_dir={REPO / 'data_cache'}",
        "data=synthetic",
        "data.num_workers=0",
        f"data.image_size=[{SIZE},{SIZE}]",
        "progress=false",
    ]
    dm = instantiate(_compose([*base, "ckpt_path=x"]).data)
    dm.prepare_data()  # generates the synthetic set if this machine has none yet
    full_split = Path(dm.test_split)
    split = tmp / "split"
    csvs = sorted(full_split.rglob("*.csv"))
    assert len(csvs) >= 2, "the synthetic test split should have several trajectories"
    for csv in csvs:
        target = split / csv.relative_to(full_split)
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text("".join(csv.read_text().splitlines(keepends=True)[: ROWS + 1]))  # header + ROWS
    base.append(f"data.test_split={split}")
    return {"tmp": tmp, "base": base, "csvs": [str(split / c.relative_to(full_split)) for c in csvs]}


@pytest.fixture(scope="module")
def single(env):
    """One evaluation of the U_rho checkpoint (shared by several tests)."""
    out = env["tmp"] / "single"
    cfg = _compose([*env["base"], f"ckpt_path={env['tmp'] / 'urho.ckpt'}", f"paths.output_dir={out}", "num_samples=2"])
    return cfg, evaluate(cfg), out


def _independent(cfg, ckpt: Path):
    """Stream the same frames through net.step + EvaluationProtocol directly (deliberately not
    through DepthStream, the code under test: an independent statement of the reset rule)."""
    net = load_network(ckpt)
    protocol = EvaluationProtocol.from_dataset_name(cfg.data.kind, uncertainty_mode=net.uncertainty_mode)
    dm = instantiate(cfg.data)
    dm.setup("test")
    state, per_traj = None, {}
    with torch.inference_mode():
        for batch in dm.test_dataloader():
            new_traj = bool(batch["new_traj"][0, 0])
            outputs, state = net.step(
                batch["image"][:, 0],
                batch["rotation"][:, 0],
                batch["translation"][:, 0],
                batch["focal"],
                batch["principal"],
                new_traj,
                None if new_traj else state,
            )
            (row,) = protocol.update(
                outputs["depth"],
                net.prediction_uncertainty(outputs),
                batch["depth"][:, 0],
                new_traj,
                return_frame_metrics=True,
                outputs=outputs,
            )
            if row is not None:
                per_traj.setdefault(batch["sample_id"][0].rsplit(":", 1)[0], []).append(row["AbsRel"])
    return {k: float(v) for k, v in protocol.compute().items()}, per_traj


def _is_png(path: Path) -> bool:
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and imread(path).ndim == 3


@pytest.mark.slow
def test_single_checkpoint_writes_everything_and_matches_an_independent_run(env, single):
    cfg, results, out = single
    for name in (
        "metrics.json",
        "metrics.md",
        "per_trajectory.csv",
        "per_frame.csv",
        "sparsification_curves.csv",
        "config.yaml",
    ):
        assert (out / name).is_file(), name
    assert not [p for p in out.rglob(".*") if p.is_file()], "temporary files left behind"
    expected, per_traj = _independent(cfg, env["tmp"] / "urho.ckpt")
    summary = json.loads((out / "metrics.json").read_text())
    assert list(summary["methods"]) == ["M4Depth+U_rho"] and list(results) == ["M4Depth+U_rho"]
    assert summary["methods"]["M4Depth+U_rho"]["trained_on"] == "midair/train_data"
    got = summary["methods"]["M4Depth+U_rho"]["metrics"]
    for name in (
        "AbsRel",
        "SqRel",
        "RMSE",
        "RMSE_log",
        "Delta1",
        "Delta2",
        "Delta3",
        "AuSE_AbsRel",
        "AuSE_RMSE_log",
        "AuSE_Delta",
        "num_images",
        "AuSE_num_pixels",
        "NLL",
        "Coverage50",
        "Coverage90",
        "MiscalibrationArea",
        "Width90",
        "CalibrationNumPixels",
    ):
        assert math.isfinite(got[name]), name
        assert got[name] == pytest.approx(expected[name], rel=1e-6, abs=1e-6), name
    n_traj = len(env["csvs"])
    assert got["num_images"] == n_traj * (ROWS - 1)  # first frame of every trajectory skipped
    assert summary["frames_streamed"] == n_traj * ROWS and summary["image_size"] == [SIZE, SIZE]

    table = (out / "metrics.md").read_text()
    assert "| Method | AbsRel | AuSE_AbsRel | RMSE_log | AuSE_RMSE_log | Delta1 | AuSE_Delta |" in table
    # One naming: every column of metrics.md's tables is a key of metrics.json (and of the logger).
    headers = [line for line in table.splitlines() if line.startswith("| Method |")]
    assert len(headers) == 2
    for header in headers:
        for column in header.strip("| ").split(" | ")[1:]:
            assert column in got, column
    assert "`Delta1`: δ<1.25" in table and "`MiscalibrationArea`:" in table  # the legend says what each key is
    assert f"| M4Depth+U_rho | {got['AbsRel']:.3f} | {got['AuSE_AbsRel']:.3f} |" in table
    assert (
        "Uncertainty calibration" in table
        and f"| M4Depth+U_rho | {got['NLL']:.3f} | {got['Coverage50']:.3f} |" in table
    )
    assert got["CalibrationNumPixels"] == got["AuSE_num_pixels"]
    method = summary["methods"]["M4Depth+U_rho"]
    assert method["uncertainty_calibration"] is None
    assert len(method["calibration_curve"]["observed"]) == 99
    assert method["calibration_curve"]["observed"][89] == pytest.approx(got["Coverage90"])
    assert sum(r["num_pixels"] for r in method["coverage_by_depth"]) == got["CalibrationNumPixels"]
    for name in ("reliability_diagram.png", "coverage_by_depth.png"):
        assert _is_png(out / name), name

    traj = pd.read_csv(out / "per_trajectory.csv")
    assert list(traj["trajectory"]) == env["csvs"]  # one row per CSV file, in streaming order
    assert (traj["num_images"] == ROWS - 1).all()
    for key, values in per_traj.items():
        assert traj.set_index("trajectory").loc[key, "AbsRel"] == pytest.approx(sum(values) / len(values), rel=1e-5)

    assert {c for c in traj.columns if c not in ("method", "trajectory")} <= set(got)
    frames = pd.read_csv(out / "per_frame.csv")
    assert {c for c in frames.columns if c not in ("method", "frame", "sample_id", "trajectory", "ause")} <= set(got)
    assert len(frames) == n_traj * (ROWS - 1)
    assert frames["AbsRel"].mean() == pytest.approx(got["AbsRel"], rel=1e-6)
    assert set(frames["frame"] % ROWS) == set(range(1, ROWS))  # no new_traj frame evaluated

    curves = pd.read_csv(out / "sparsification_curves.csv")
    assert len(curves) == 3 * 981
    for metric in ("AbsRel", "RMSE_log", "Delta"):
        assert _is_png(out / f"sparsification_{metric}.png")
    samples = sorted((out / "samples").glob("*.png"))
    assert len(samples) == 2 and all(_is_png(p) for p in samples)
    for p in samples:  # sample pictures never show a new_traj frame (constant 1000 m prior)
        assert int(p.stem.split("frame")[1]) % ROWS != 0


@pytest.mark.slow
def test_comparison_mode_reports_both_rows(env, single):
    _, single_results, _ = single
    out = env["tmp"] / "compare"
    cfg = _compose(
        [
            *env["base"],
            f"ckpt_path={env['tmp'] / 'urho.ckpt'}",
            f"compare_ckpt_path={env['tmp'] / 'uz.ckpt'}",
            f"paths.output_dir={out}",
            "num_samples=1",
            "per_frame_metrics=false",
        ]
    )
    results = evaluate(cfg)
    assert list(results) == ["M4Depth+U_rho", "M4Depth+U_z"]
    for name, value in single_results["M4Depth+U_rho"].items():  # the second network does not disturb the first
        assert results["M4Depth+U_rho"][name] == pytest.approx(value, rel=1e-6, abs=1e-9), name
    assert results["M4Depth+U_z"]["AbsRel"] != pytest.approx(results["M4Depth+U_rho"]["AbsRel"])
    table = (out / "metrics.md").read_text()
    assert "| M4Depth+U_rho |" in table and "| M4Depth+U_z |" in table
    summary = json.loads((out / "metrics.json").read_text())
    assert summary["methods"]["M4Depth+U_z"]["uncertainty_mode"] == "probabilistic"
    traj = pd.read_csv(out / "per_trajectory.csv")
    assert len(traj) == 2 * len(env["csvs"]) and set(traj["method"]) == {"M4Depth+U_rho", "M4Depth+U_z"}
    assert not (out / "per_frame.csv").exists()
    curves = pd.read_csv(out / "sparsification_curves.csv")
    assert set(curves["method"]) == {"M4Depth+U_rho", "M4Depth+U_z"}
    assert _is_png(out / "sparsification_AbsRel.png")


def test_checkpoint_errors_are_clear(env, tmp_path):
    base = [*env["base"], f"paths.output_dir={tmp_path}"]
    with pytest.raises(EvaluationError, match="ckpt_path is not set"):
        evaluate(_compose(base))
    with pytest.raises(EvaluationError, match=r"ckpt_path=.*nope\.ckpt: checkpoint not found"):
        evaluate(_compose([*base, f"ckpt_path={tmp_path / 'nope.ckpt'}"]))
    torch.save({"weights": torch.zeros(1)}, tmp_path / "other.ckpt")
    with pytest.raises(EvaluationError, match=r"compare_ckpt_path=.*other\.ckpt.*not an m4depthu checkpoint"):
        evaluate(
            _compose([*base, f"ckpt_path={env['tmp'] / 'urho.ckpt'}", f"compare_ckpt_path={tmp_path / 'other.ckpt'}"])
        )
    assert not list(tmp_path.glob("metrics*"))


@pytest.mark.slow
def test_missing_dataset_exits_with_the_data_module_message(env, tmp_path):
    """Through the real script: exit status 2, the message, no traceback."""
    missing = tmp_path / "no_tartanair"
    proc = subprocess.run(
        [
            sys.executable,
            str(REPO / "eval.py"),
            "data=tartanair_winter",
            f"ckpt_path={env['tmp'] / 'urho.ckpt'}",
            f"paths.tartanair_root={missing}",
            f"hydra.run.dir={tmp_path / 'run'}",
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert "eval.py: error: dataset not available" in proc.stderr
    assert f"tartanair dataset root not found: {missing}" in proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    assert not (tmp_path / "run").exists()  # nothing created: Hydra's bookkeeping folder is removed too


def test_helpers():
    assert trajectory_key("data/split/a:b/traj_0001.csv:17") == "data/split/a:b/traj_0001.csv"
    with pytest.raises(ValueError, match="not '<csv path>:<row>'"):
        trajectory_key("traj_0001.csv")
    assert sample_targets(100, 4) == [20, 40, 60, 80]
    assert sample_targets(3, 0) == [] and sample_targets(0, 4) == []
    assert method_labels(["relative", "probabilistic"], [Path("a.ckpt"), Path("b.ckpt")]) == [
        "M4Depth+U_rho",
        "M4Depth+U_z",
    ]
    assert method_labels(["relative", "relative"], [Path("a.ckpt"), Path("b.ckpt")]) == [
        "M4Depth+U_rho (a)",
        "M4Depth+U_rho (b)",
    ]


@pytest.mark.skipif(not onednn_has_bf16_convolution(), reason="this CPU has no bfloat16 convolution (AVX2 only)")
@pytest.mark.slow
def test_deploy_precision_compared_on_the_same_frames(env, single):
    """compare_ckpt_path=<same file> compare_precision=bf16: the exact row is unchanged, the bf16
    row is close to it but not identical, metrics.json says which precision each row used."""
    _, single_results, _ = single
    out = env["tmp"] / "bf16"
    ckpt = env["tmp"] / "urho.ckpt"
    cfg = _compose(
        [
            *env["base"],
            f"ckpt_path={ckpt}",
            f"compare_ckpt_path={ckpt}",
            "compare_precision=bf16",
            f"paths.output_dir={out}",
            "num_samples=0",
            "plots=false",
        ]
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # CPU without bf16 units
        results = evaluate(cfg)
    assert list(results) == ["M4Depth+U_rho", "M4Depth+U_rho bf16"]
    exact, reduced = results["M4Depth+U_rho"], results["M4Depth+U_rho bf16"]
    for name, value in single_results["M4Depth+U_rho"].items():
        assert exact[name] == pytest.approx(value, rel=1e-6, abs=1e-9), name
    assert reduced["AbsRel"] != exact["AbsRel"]
    assert reduced["AbsRel"] == pytest.approx(exact["AbsRel"], rel=0.05)
    summary = json.loads((out / "metrics.json").read_text())
    assert summary["methods"]["M4Depth+U_rho"]["precision"] == "float32"
    assert summary["methods"]["M4Depth+U_rho bf16"]["precision"] == "bf16"
    with pytest.raises(EvaluationError, match=r"^precision: precision='half'; expected one of"):
        evaluate(_compose([*env["base"], f"ckpt_path={ckpt}", "precision=half", f"paths.output_dir={out / 'bad'}"]))
    with pytest.raises(EvaluationError, match=r"^compare_precision: precision='fp16' is for CUDA"):
        evaluate(
            _compose(
                [
                    *env["base"],
                    f"ckpt_path={ckpt}",
                    f"compare_ckpt_path={ckpt}",
                    "compare_precision=fp16",
                    f"paths.output_dir={out / 'bad'}",
                ]
            )
        )
    assert method_labels(["relative", "relative"], [ckpt, ckpt], ["float32", "bf16"]) == [
        "M4Depth+U_rho",
        "M4Depth+U_rho bf16",
    ]


def _cut_split(source: Path, target: Path, names: list[str], rows: int) -> None:
    for csv in sorted(source.rglob("*.csv")):
        if csv.stem in names:
            out = target / csv.relative_to(source)
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text("".join(csv.read_text().splitlines(keepends=True)[: rows + 1]))


@pytest.mark.slow
def test_calibrate_fits_on_validation_writes_a_copy_and_reports_before_and_after(env, single):
    from m4depthu.evaluation.calibrate import validation_loader, validation_pixels

    _, single_results, _ = single
    cfg0 = _compose([*env["base"], "ckpt_path=x"])
    val_split = env["tmp"] / "val_split"
    _cut_split(Path(cfg0.data.val_split), val_split, list(cfg0.data.val_trajectories), rows=9)
    out = env["tmp"] / "calibrate"
    ckpt = env["tmp"] / "urho.ckpt"
    before = ckpt.read_bytes()
    cfg = _compose(
        [
            *env["base"],
            f"ckpt_path={ckpt}",
            f"data.val_split={val_split}",
            "calibrate=true",
            "calibration.method=scale",
            f"paths.output_dir={out}",
            "num_samples=0",
        ]
    )
    results = evaluate(cfg)
    assert list(results) == ["M4Depth+U_rho", "M4Depth+U_rho calibrated"]
    assert ckpt.read_bytes() == before
    raw, calibrated = results["M4Depth+U_rho"], results["M4Depth+U_rho calibrated"]
    for name, value in single_results["M4Depth+U_rho"].items():  # the row before calibration is the plain evaluation
        assert raw[name] == pytest.approx(value, rel=1e-6, abs=1e-9), name
    for name in (
        "AbsRel",
        "RMSE_log",
        "Delta1",
        "AuSE_AbsRel",
        "AuSE_RMSE_log",
        "AuSE_Delta",
    ):  # one scale keeps the ranking
        assert calibrated[name] == pytest.approx(raw[name], rel=1e-6), name
    assert calibrated["Coverage50"] != raw["Coverage50"]
    copy = out / "urho.calibrated.ckpt"
    net = load_network(copy)
    stored = net.uncertainty_calibration.to_dict()
    assert stored["method"] == "scale" and stored["info"]["fitted_on"] == str(val_split)
    # the fit used the validation pixels only, and minimised their miscalibration
    loader, name = validation_loader(cfg.data)
    raw_net = load_network(ckpt)
    _, _, val_raw = validation_pixels(raw_net, loader, name, torch.device("cpu"))
    _, _, val_cal = validation_pixels(net, loader, name, torch.device("cpu"))
    assert stored["info"]["num_pixels"] == val_raw["CalibrationNumPixels"]
    assert val_cal["MiscalibrationArea"] < val_raw["MiscalibrationArea"]
    summary = json.loads((out / "metrics.json").read_text())
    assert summary["methods"]["M4Depth+U_rho calibrated"]["checkpoint"] == str(copy)
    assert summary["methods"]["M4Depth+U_rho calibrated"]["uncertainty_calibration"]["method"] == "scale"
    # evaluating the copy later applies its calibration
    again = evaluate(
        _compose(
            [*env["base"], f"ckpt_path={copy}", f"paths.output_dir={out / 'again'}", "num_samples=0", "plots=false"]
        )
    )
    assert again["M4Depth+U_rho"]["Coverage50"] == pytest.approx(calibrated["Coverage50"], rel=1e-9)


def test_calibrate_needs_a_validation_split(env, tmp_path):
    cfg = _compose(
        [
            *env["base"],
            f"ckpt_path={env['tmp'] / 'urho.ckpt'}",
            "calibrate=true",
            "data.val_split=null",
            f"paths.output_dir={tmp_path}",
        ]
    )
    with pytest.raises(EvaluationError, match="data.val_split"):
        evaluate(cfg)


@pytest.mark.slow
def test_results_also_go_to_the_chosen_loggers(env, single):
    _, single_results, _ = single
    out = env["tmp"] / "logged"
    from omegaconf import OmegaConf, open_dict

    cfg = _compose(
        [
            *env["base"],
            f"ckpt_path={env['tmp'] / 'urho.ckpt'}",
            f"paths.output_dir={out}",
            "num_samples=1",
            "logger=csv",
        ]
    )
    with open_dict(cfg):  # two loggers at once, as a logger config listing several would give
        cfg.logger.tensorboard = OmegaConf.load(REPO / "conf" / "logger" / "tensorboard.yaml").tensorboard
    evaluate(cfg)
    logged = pd.read_csv(next((out / "csv").rglob("metrics.csv")))
    assert logged["eval/M4Depth+U_rho/AbsRel"].iloc[0] == pytest.approx(
        single_results["M4Depth+U_rho"]["AbsRel"], rel=1e-6
    )
    assert "eval/M4Depth+U_rho/Coverage90" in logged.columns
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(next((out / "tensorboard").rglob("events.*")).parent))
    events.Reload()
    tags = events.Tags()
    assert "eval/M4Depth+U_rho/AuSE_AbsRel" in tags["scalars"]
    assert {"eval/sparsification_AbsRel", "eval/reliability_diagram"} <= set(tags["images"])


def test_a_checkpoint_evaluated_at_another_size_than_trained_is_warned_about(env, tmp_path, capsys):
    net = load_network(env["tmp"] / "urho.ckpt")
    ckpt = tmp_path / "trained128.ckpt"
    save_network(net, ckpt, extra={"input_size": [128, 128]})
    cfg = _compose(
        [
            *env["base"],
            f"ckpt_path={ckpt}",
            f"paths.output_dir={tmp_path / 'out'}",
            "num_samples=0",
            "plots=false",
            "max_frames=2",
            "per_frame_metrics=false",
        ]
    )
    evaluate(cfg)
    out = capsys.readouterr().out
    assert f"warning: {ckpt} was trained at [128, 128] but is evaluated at data.image_size=[{SIZE}, {SIZE}]" in out
    assert "data.image_size=[128, 128]" in out
