"""Two CPU processes (gloo) each update with half of the frames; compute() must equal the
single-process result (states sum-/cat-reduced in rank order)."""

import os
import tempfile

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from m4depthu.metrics import EigenDepthMetrics, RobustMVDAuSE, SparsificationAuSE
from m4depthu.metrics.calibration import CalibrationMetrics


def _data():
    gen = torch.Generator().manual_seed(11)
    g = 0.5 + 70.0 * torch.rand(6, 1, 20, 24, generator=gen)
    g[torch.rand(6, 1, 20, 24, generator=gen) < 0.2] = 0
    g[3] = 0  # an empty frame on rank 1
    e = (g.clamp_min(1.0) * torch.exp(0.3 * torch.randn(6, 1, 20, 24, generator=gen))).clamp(0.001, 80)
    u = torch.rand(6, 1, 20, 24, generator=gen)
    u[:, :, :5] = 0.5  # ties spanning both ranks
    return g, e, u


def _run_all(g, e, u):
    eig, aus, rmvd = EigenDepthMetrics(), SparsificationAuSE(), RobustMVDAuSE()
    cal = CalibrationMetrics("probabilistic")
    for b in range(g.shape[0]):  # frame by frame, as in the protocol
        sl = slice(b, b + 1)
        eig.update(e[sl], g[sl])
        aus.update(e[sl], g[sl].clamp(0.001, 80), u[sl], g[sl] > 0)
        rmvd.update(e[sl], g[sl], u[sl])
        cal.update({"depth": e[sl], "uncertainty_depth": 0.1 + 5.0 * u[sl]}, g[sl].clamp(0.001, 80), g[sl] > 0)
    out = {**eig.compute(), **aus.compute(), **rmvd.compute(), **cal.compute()}
    out["calibration_curve"] = torch.tensor(cal.calibration_curve()["observed"], dtype=torch.float64)
    out["coverage_by_depth"] = torch.tensor([r["Coverage90"] for r in cal.coverage_by_depth()], dtype=torch.float64)
    out["curve_absrel_unc"] = aus.sparsification_curves()["AbsRel"]["uncertainty"]
    out["rmvd_curve"] = rmvd.sparsification_curves()["uncertainty"]
    return out


def _worker(rank: int, world: int, init_file: str, out_dir: str) -> None:
    dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=world)
    try:
        g, e, u = _data()
        half = g.shape[0] // world
        sl = slice(rank * half, (rank + 1) * half)
        out = _run_all(g[sl], e[sl], u[sl])
        torch.save(out, os.path.join(out_dir, f"rank{rank}.pt"))
    finally:
        dist.destroy_process_group()


@pytest.mark.slow
def test_two_process_gloo_equals_single_process():
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        init_file = os.path.join(tmp, "init")
        mp.spawn(_worker, args=(2, init_file, tmp), nprocs=2, join=True)
        results = [torch.load(os.path.join(tmp, f"rank{r}.pt")) for r in range(2)]
    single = _run_all(*_data())
    assert single["num_images"].item() == 6
    assert single["AuSE_num_pixels"].item() > 999
    for r, res in enumerate(results):
        assert set(res) == set(single)
        for k, v in single.items():
            torch.testing.assert_close(res[k], v, rtol=1e-6, atol=1e-9, msg=lambda m: f"rank {r}, {k}: {m}")
    # each rank alone would see fewer pixels: the sync really happened
    local = _run_all(*(x[:3] for x in _data()))
    assert local["AuSE_num_pixels"].item() < single["AuSE_num_pixels"].item()
    assert local["AbsRel"].item() != pytest.approx(single["AbsRel"].item(), rel=1e-6)
