"""Metrics vs. the TensorFlow reference's golden values (golden/README.md, evaluation.md §1-3)."""

import numpy as np
import pytest
import torch

from m4depthu.metrics import EigenDepthMetrics, SparsificationAuSE
from reference.golden import GOLDEN_DIR

GOLDEN = GOLDEN_DIR / "geometry_golden.npz"


@pytest.fixture(scope="module")
def golden():
    d = np.load(GOLDEN)
    # m_* are (2, 1, 40, 40, 1) channels-last -> (B=2, 1, 40, 40)
    gt, est, unc = (torch.from_numpy(d[k][..., 0]) for k in ("m_gt", "m_est", "m_unc"))
    assert gt.shape == (2, 1, 40, 40)
    # eval-mode masking (evaluation.md §1)
    valid = (gt > 1e-3) & (gt < 80)
    g, e = gt.clamp(0.001, 80), est.clamp(0.001, 80)
    return d, g, e, unc, valid


@pytest.mark.parametrize("name", ["AbsRel", "SqRel", "RMSE", "RMSE_log", "Delta1", "Delta2", "Delta3"])
def test_eigen_matches_golden(golden, name):
    d, g, e, _, valid = golden
    m = EigenDepthMetrics()
    m.update(e, g * valid)
    out = m.compute()
    assert out["num_images"].item() == 2
    ref = float(d[f"metric_{name}"])
    assert out[name].item() == pytest.approx(ref, rel=1e-6, abs=1e-7)


def test_ause_matches_golden(golden):
    d, g, e, unc, valid = golden
    m = SparsificationAuSE()
    m.update(e, g, unc, valid)
    out = m.compute()
    assert out["AuSE_num_pixels"].item() == int(valid.sum()) > 999
    for name in ("AbsRel", "RMSE_log", "Delta"):
        ref = float(d[f"metric_AuSE_{name}"])
        assert out[f"AuSE_{name}"].item() == pytest.approx(ref, rel=1e-6), name


def test_golden_depends_on_masking(golden):
    """Guard: without the 80 m cut-off the golden AbsRel is not reproduced."""
    d, g, e, _, _ = golden
    m = EigenDepthMetrics()
    raw_gt = torch.from_numpy(d["m_gt"][..., 0])
    m.update(e, raw_gt)
    assert abs(m.compute()["AbsRel"].item() - float(d["metric_AbsRel"])) > 1e-4
