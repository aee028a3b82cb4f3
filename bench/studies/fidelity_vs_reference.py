"""Fidelity of the port to the TensorFlow reference, measured on the golden inputs.

    python bench/studies/fidelity_vs_reference.py [--json bench/studies/results/fidelity.json]

For every frame, level and output: relative error of our float32 network against the reference
(which computes its cost volumes in float16), and — to tell rounding from bugs — the relative
difference between our own float32 run and our run with float16 cost volumes (products and means
in half precision, as the reference). Also the gradients of the loss listed in the goldens.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]  # the reference/ goldens and inputs, tests/test_loss_golden.py

from reference.golden import golden, to_nhwc  # noqa: E402
from reference.inputs import golden_inputs, golden_weights  # noqa: E402
from test_loss_golden import GRADIENTS  # noqa: E402 - the gradients the goldens hold

import m4depthu.model.level as level_module  # noqa: E402
from m4depthu.losses import ProbabilisticDepthLoss, RelativeParallaxLoss  # noqa: E402
from m4depthu.model import M4DepthU  # noqa: E402
from m4depthu.model import cost_volumes  # noqa: E402
from m4depthu.model.fast_paths import fast_paths  # noqa: E402
from m4depthu.model.reference_weights import load_reference_weights  # noqa: E402

KEYS = ("depth", "para", "uncertainty_para", "rel_uncertainty_depth", "uncertainty_depth")


@contextlib.contextmanager
def float16_cost_volumes():
    """Temporarily compute the cost-volume products and means in float16, like the reference."""
    original_group = cost_volumes._group_mean_products
    original_sncv = level_module.spatial_neighbourhood_cost_volume

    def group_mean_half(a, b, groups):
        product = a.half() * b.half()
        shape = product.shape
        return product.reshape(shape[0], groups, shape[1] // groups, *shape[2:]).mean(dim=2).float()

    def sncv_half(features, groups, search_range=3):
        b, c, h, w = features.shape
        size = 2 * search_range + 1
        half = features.half()
        padded = F.pad(half, (search_range,) * 4)
        shifted = torch.stack([padded[:, :, dy : dy + h, dx : dx + w] for dy in range(size) for dx in range(size)], 1)
        product = (shifted * half.unsqueeze(1)).reshape(b, size * size, groups, c // groups, h, w)
        return F.leaky_relu(product.mean(3).reshape(b, size * size * groups, h, w).float(), 0.1)

    cost_volumes._group_mean_products = group_mean_half
    level_module.spatial_neighbourhood_cost_volume = sncv_half
    try:
        with fast_paths(pscv_custom_backward=False):  # its backward would bypass group_mean_half
            yield
    finally:
        cost_volumes._group_mean_products = original_group
        level_module.spatial_neighbourhood_cost_volume = original_sncv


def run(mode: str):
    model = M4DepthU(uncertainty_mode=mode)
    load_reference_weights(model, golden_weights())
    batch = golden_inputs()
    outputs = model(batch["image"], batch["rotation"], batch["translation"], batch["focal"], batch["principal"], batch["new_traj"])
    loss_class = RelativeParallaxLoss if mode == "relative" else ProbabilisticDepthLoss
    losses = loss_class(beta=0.05)(outputs, batch)
    losses["loss"].backward()
    params = dict(model.named_parameters())
    grads = {}
    for key, name in GRADIENTS.items():
        g = params[name].grad
        grads[key] = (g.permute(2, 3, 1, 0) if g.ndim == 4 else g).numpy()
    maps = {(t, l, k): to_nhwc(outputs[t][l - 1][k]) for t in (1, 2) for l in range(1, 7) for k in KEYS}
    return maps, {k: float(v) for k, v in losses.items()}, grads


def stats(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    rel = np.abs(a - b) / (np.abs(b) + 1e-6)
    return {"median": float(np.median(rel)), "p99": float(np.quantile(rel, 0.99)), "max": float(rel.max())}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--json", default=str(ROOT / "bench" / "studies" / "results" / "fidelity.json"))
    args = parser.parse_args()
    report = {}
    for mode in ("relative", "probabilistic"):
        ref = golden(f"model_golden_{mode}")
        maps32, losses, grads32 = run(mode)
        with float16_cost_volumes():
            maps16, _, grads16 = run(mode)
        rows = {}
        print(f"\n{mode}: relative error per frame/level (ours fp32 vs reference | ours fp16-CV vs ours fp32), max over outputs")
        print(f"{'t':>2} {'level':>5} {'median':>9} {'p99':>9} {'max':>9} | {'median':>9} {'p99':>9} {'max':>9}")
        for t in (1, 2):
            for level in range(1, 7):
                vs_ref = [stats(maps32[(t, level, k)], ref[f"t{t}_lvl{level}_{k}"]) for k in KEYS]
                vs_16 = [stats(maps16[(t, level, k)], maps32[(t, level, k)]) for k in KEYS]
                agg = lambda s, q: max(x[q] for x in s)  # noqa: E731
                rows[f"t{t}_lvl{level}"] = {
                    "vs_reference": {q: agg(vs_ref, q) for q in ("median", "p99", "max")},
                    "fp16_vs_fp32": {q: agg(vs_16, q) for q in ("median", "p99", "max")},
                }
                r, s = rows[f"t{t}_lvl{level}"]["vs_reference"], rows[f"t{t}_lvl{level}"]["fp16_vs_fp32"]
                print(f"{t:>2} {level:>5} {r['median']:9.1e} {r['p99']:9.1e} {r['max']:9.1e} | {s['median']:9.1e} {s['p99']:9.1e} {s['max']:9.1e}")
        loss_err = {k: abs(losses[o] - float(ref[k])) / abs(float(ref[k])) for o, k in (("loss", "loss_total"), ("depth_loss", "loss_depth_term"), ("uncertainty_loss", "loss_uncert_term"))}
        grad_rows = {}
        for key in GRADIENTS:
            theirs = ref[key]
            grad_rows[key] = {
                "vs_reference": float(np.linalg.norm(grads32[key] - theirs) / np.linalg.norm(theirs)),
                "fp16_vs_fp32": float(np.linalg.norm(grads16[key] - grads32[key]) / np.linalg.norm(grads32[key])),
            }
        print("losses, relative error:", {k: f"{v:.1e}" for k, v in loss_err.items()})
        print("gradients, relative L2 error (vs reference | fp16-CV vs fp32):")
        for key, row in grad_rows.items():
            print(f"  {key:28s} {row['vs_reference']:.2e} | {row['fp16_vs_fp32']:.2e}")
        report[mode] = {"maps": rows, "losses": loss_err, "gradients": grad_rows}
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(report, indent=2))
    print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
