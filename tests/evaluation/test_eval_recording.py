"""eval.py on a real recording in one line (data=tum_rgbd): the paper's metrics, the constant-depth
baseline on the same frames, and the calibration fitted on the recording's validation part."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hydra.utils import instantiate

from m4depthu.evaluation.run import EvaluationError, evaluate
from m4depthu.model.checkpoint import save_network
from tests.data.recordings import SAMPLE_OPTIONS
from tests.helpers import compose_config, tiny_net


def _cfg(tmp_path, *extra):
    save_network(tiny_net(), tmp_path / "net.ckpt")
    return compose_config(
        "eval",
        [
            "data=tum_rgbd",
            *SAMPLE_OPTIONS,
            "data.image_size=[64,64]",
            f"ckpt_path={tmp_path / 'net.ckpt'}",
            f"paths.output_dir={tmp_path / 'out'}",
            "progress=false",
            "plots=false",
            "num_samples=0",
            "cpu_threads=1",
            *extra,
        ],
    )


def test_the_whole_recording_is_scored_beside_a_constant_at_its_median(tmp_path):
    cfg = _cfg(tmp_path, "data.split_fractions=[0,0,1]", "data.val_split=null", "data.train_split=null")
    results = evaluate(cfg)
    summary = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert summary["frames_in_split"] == 48 and np.isfinite(results["M4Depth+U_rho"]["AbsRel"])
    # the constant, by hand: the median of every scored frame's valid depth (frame 0 starts the stream)
    dm = instantiate(cfg.data)
    dm.setup("test")
    source = dm.test_dataset.source
    valid = [d[(d > 1e-3) & (d < 80)] for d in (source.load_frame(0, r)[1] for r in range(1, 48))]
    constant = summary["constant_depth_baseline"]
    assert constant["depth_m"] == pytest.approx(float(np.median(np.concatenate(valid))), rel=0.01)
    by_hand = np.mean([np.mean(np.abs(constant["depth_m"] - v) / v) for v in valid])
    assert constant["AbsRel"] == pytest.approx(by_hand, rel=1e-4)
    assert "constant depth" in (tmp_path / "out" / "metrics.md").read_text()


def test_the_test_part_and_a_calibration_fitted_on_the_validation_part(tmp_path):
    results = evaluate(_cfg(tmp_path, "calibrate=true"))
    assert set(results) == {"M4Depth+U_rho", "M4Depth+U_rho calibrated"}
    assert (tmp_path / "out" / "net.calibrated.ckpt").is_file()
    summary = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert summary["frames_in_split"] == 10  # the last 20 % of 48 frames


def test_a_bad_switch_or_a_missing_recording_is_one_clear_error(tmp_path):
    with pytest.raises(EvaluationError, match="constant_baseline='sometimes'"):
        evaluate(_cfg(tmp_path, "constant_baseline=sometimes"))
    with pytest.raises(EvaluationError, match="tum_rgbd dataset root not found: .*nothing .*TUM RGB-D layout"):
        evaluate(_cfg(tmp_path, f"data.root={tmp_path / 'nothing'}"))
