"""Streaming test protocol (evaluation.md §1, §4)."""

import math

import pytest
import torch
import torch.nn.functional as F

from m4depthu.evaluation import EvaluationProtocol
from m4depthu.metrics import EigenDepthMetrics, SparsificationAuSE


def _frames(n, h=16, w=20, seed=0):
    gen = torch.Generator().manual_seed(seed)
    gt = 0.5 + 100.0 * torch.rand(n, 1, h, w, generator=gen)  # some beyond 80 m
    gt[torch.rand(n, 1, h, w, generator=gen) < 0.1] = 0
    est = gt.clamp_min(1) * torch.exp(0.3 * torch.randn(n, 1, h, w, generator=gen))
    unc = torch.rand(n, 1, h, w, generator=gen)
    return est, unc, gt


def _clip(est, gt):
    valid = (gt > 1e-3) & (gt < 80)
    return est.clamp(0.001, 80), gt.clamp(0.001, 80), valid


def _feed(p, est, unc, gt, new_traj, keys=None):
    for i in range(est.shape[0]):
        p.update(est[i : i + 1], unc[i : i + 1], gt[i : i + 1], new_traj[i], traj_key=None if keys is None else keys[i])


def test_dense_skips_new_traj_and_subsamples_ause():
    n = 12
    est, unc, gt = _frames(n)
    est[0] = 1000.0  # constant 1000 m first-frame estimate: must not leak into the metrics
    est[6] = 1000.0
    new_traj = [i in (0, 6) for i in range(n)]
    p = EvaluationProtocol(kitti_like=False)
    _feed(p, est, unc, gt, new_traj)
    assert p.frame_index == n
    out = p.compute()

    keep = [i for i in range(n) if not new_traj[i]]
    e, g, valid = _clip(est, gt)
    ref = EigenDepthMetrics()
    ref.update(e[keep], (g * valid)[keep])
    for k, v in ref.compute().items():
        assert out[k].item() == pytest.approx(v.item(), rel=1e-12), k
    assert out["num_images"].item() == 10

    # AuSE frames: i % 4 == 0 -> 0, 4, 8; frame 0 is new_traj -> only 4 and 8, half resolution
    ause_frames = [4, 8]

    def sub(x):
        return x[ause_frames][..., 1::2, 1::2]  # nearest-exact /2 = odd rows/cols

    ref_a = SparsificationAuSE()
    ref_a.update(sub(e), sub(g), sub(unc), sub(valid))
    assert out["AuSE_num_pixels"].item() == int(sub(valid).sum())
    torch.testing.assert_close(torch.cat(p.ause.gt), torch.cat(ref_a.gt))
    torch.testing.assert_close(torch.cat(p.ause.unc), torch.cat(ref_a.unc))


def test_ause_subset_depends_on_running_index_including_skipped_frames():
    est, unc, gt = _frames(9, seed=1)
    # frame 4 is a new_traj frame: it is skipped, and frame 5 does not take its place
    p = EvaluationProtocol()
    _feed(p, est, unc, gt, [i in (0, 4) for i in range(9)])
    e, g, valid = _clip(est, gt)
    assert p.ause.num_pixels == int(valid[8:9, :, 1::2, 1::2].sum())
    half_valid = valid[8:9, :, 1::2, 1::2]
    torch.testing.assert_close(torch.cat(p.ause.est), e[8:9, :, 1::2, 1::2][half_valid])


def test_ause_resize_is_nearest_exact():
    est, unc, gt = _frames(1, h=8, w=8, seed=2)
    p = EvaluationProtocol()
    p.update(est, unc, gt, False)
    e, g, valid = _clip(est, gt)
    odd = g[..., 1::2, 1::2][valid[..., 1::2, 1::2]]
    torch.testing.assert_close(torch.cat(p.ause.gt), odd)
    even = g[..., ::2, ::2][valid[..., ::2, ::2]]  # what torch 'nearest' would pick
    assert even.numel() != odd.numel() or not torch.equal(even, odd)
    torch.testing.assert_close(F.interpolate(g, size=(4, 4), mode="nearest-exact"), g[..., 1::2, 1::2])


def test_kitti_fourth_frame_rule_full_resolution():
    n = 12
    est, unc, gt = _frames(n, seed=3)
    new_traj = [i % 4 == 0 for i in range(n)]
    new_traj[7] = True  # not consulted for KITTI
    p = EvaluationProtocol.from_dataset_name("kitti-raw")
    assert p.kitti_like
    _feed(p, est, unc, gt, new_traj)
    out = p.compute()
    sel = [3, 7, 11]
    e, g, valid = _clip(est, gt)
    ref = EigenDepthMetrics()
    ref.update(e[sel], (g * valid)[sel])
    assert out["num_images"].item() == 3
    assert out["AbsRel"].item() == pytest.approx(ref.compute()["AbsRel"].item(), rel=1e-12)
    assert out["AuSE_num_pixels"].item() == int(valid[sel].sum())  # full resolution
    assert not EvaluationProtocol.from_dataset_name("midair").kitti_like


def test_cutoff_and_clipping():
    gt = torch.tensor([10.0, 80.0, 100.0, 0.0005, 79.9, 0.0]).reshape(1, 1, 2, 3)
    est = torch.tensor([200.0, 5.0, 5.0, 5.0, 0.0, 5.0]).reshape(1, 1, 2, 3)
    p = EvaluationProtocol()
    rows = p.update(est, torch.ones_like(est), gt, False, return_frame_metrics=True)
    # valid pixels: 10 m (est clipped to 80) and 79.9 m (est clipped to 0.001)
    expected = (70.0 / 10.0 + (79.9 - 0.001) / 79.9) / 2
    assert rows[0]["AbsRel"] == pytest.approx(expected, rel=1e-6)
    assert p.compute()["AbsRel"].item() == pytest.approx(expected, rel=1e-6)
    q = EvaluationProtocol(max_depth=200.0)
    q.update(est, torch.ones_like(est), gt, False)
    assert q.compute()["AbsRel"].item() != pytest.approx(expected, rel=1e-3)


def test_validation_masking_variant():
    gt = torch.tensor([10.0, 100.0, 0.5, 0.0]).reshape(1, 1, 2, 2)
    est = torch.tensor([12.0, 5.0, 1.0, 3.0]).reshape(1, 1, 2, 2)
    p = EvaluationProtocol(kitti_like=True, kitti_stride=1, masking="validation")
    p.update(est, torch.ones_like(est), gt, True)
    # y = gt*[gt<=80] keeps 10 and 0.5; e = clip(est) at those pixels
    assert p.compute()["AbsRel"].item() == pytest.approx((0.2 + 1.0) / 2, rel=1e-5)


def test_per_trajectory_metrics_and_reset():
    est, unc, gt = _frames(8, seed=4)
    keys = ["a"] * 4 + ["b"] * 4
    new_traj = [i in (0, 4) for i in range(8)]
    p = EvaluationProtocol()
    _feed(p, est, unc, gt, new_traj, keys)
    per = p.compute_per_trajectory()
    assert list(per) == ["a", "b"]
    e, g, valid = _clip(est, gt)
    for key, frames in (("a", [1, 2, 3]), ("b", [5, 6, 7])):
        ref = EigenDepthMetrics()
        ref.update(e[frames], (g * valid)[frames])
        assert per[key]["num_images"].item() == 3
        assert per[key]["RMSE"].item() == pytest.approx(ref.compute()["RMSE"].item(), rel=1e-12)
    p.reset()
    assert p.frame_index == 0 and p.compute_per_trajectory() == {} and p.ause.num_pixels == 0


def test_batched_update_equals_streaming():
    est, unc, gt = _frames(6, seed=5)
    new_traj = torch.tensor([True, False, False, False, False, False])
    a, b = EvaluationProtocol(robustmvd_ause=True), EvaluationProtocol(robustmvd_ause=True)
    _feed(a, est, unc, gt, new_traj.tolist())
    b.update(est, unc, gt, new_traj)
    ra, rb = a.compute(), b.compute()
    for k in ra:
        if math.isnan(ra[k].item()):
            assert math.isnan(rb[k].item())
        else:
            assert ra[k].item() == pytest.approx(rb[k].item(), rel=1e-12), k
    assert "RMVD_AuSE" in ra and math.isfinite(ra["RMVD_AuSE"].item())


def test_bad_inputs():
    p = EvaluationProtocol()
    x = torch.ones(2, 1, 4, 4)
    with pytest.raises(ValueError, match="new_traj has 1 entries"):
        p.update(x, x, x, False)
    with pytest.raises(ValueError, match="uncertainty shape"):
        p.update(x, torch.ones(2, 1, 4, 5), x, [False, False])
    with pytest.raises(ValueError, match="ause_stride"):
        EvaluationProtocol(ause_stride=0)


def test_random_ordering_ause_is_the_same_pixels_under_a_seeded_random_uncertainty():
    n = 8
    est, unc, gt = _frames(n, h=32, w=32)
    new_traj = [i == 0 for i in range(n)]
    p = EvaluationProtocol(kitti_like=False, ause_stride=1, random_ause=True)
    _feed(p, est, unc, gt, new_traj)
    out = p.compute()
    # By hand: the same half-resolution pixels, uncertainty drawn from a generator seeded 0.
    reference = SparsificationAuSE()
    gen = torch.Generator().manual_seed(0)
    for i in range(1, n):
        e, g, valid = _clip(est[i : i + 1], gt[i : i + 1])
        half = lambda x: F.interpolate(x, size=(16, 16), mode="nearest-exact")  # noqa: E731
        reference.update(half(e), half(g), torch.rand((1, 1, 16, 16), generator=gen), half(valid.float()) > 0.5)
    assert reference.num_pixels > 999
    expected = reference.compute()
    for name in ("AbsRel", "RMSE_log", "Delta"):
        assert float(out[f"RandomAuSE_{name}"]) == pytest.approx(float(expected[f"AuSE_{name}"]), rel=1e-6)
    # An uncertainty equal to the error ranks like the oracle: far below the random ordering.
    oracle = EvaluationProtocol(kitti_like=False, ause_stride=1, random_ause=True)
    _feed(oracle, est, (est - gt).abs() / gt.clamp_min(1e-3), gt, new_traj)
    ranked = oracle.compute()
    assert float(ranked["AuSE_AbsRel"]) < 0.2 * float(ranked["RandomAuSE_AbsRel"])
    # reset() restarts the random stream: the same frames give the same value again.
    p.reset()
    _feed(p, est, unc, gt, new_traj)
    assert float(p.compute()["RandomAuSE_AbsRel"]) == float(out["RandomAuSE_AbsRel"])
    assert "RandomAuSE_AbsRel" not in EvaluationProtocol(kitti_like=False).compute()
