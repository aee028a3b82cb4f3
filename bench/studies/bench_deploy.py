"""Deploy-path benchmark (numbers only, nothing here is wired into the product): the exported
streaming step (m4depthu.inference.onnx_export) in ONNX Runtime, float32 vs int8 quantised, e.g.

    python bench/studies/bench_deploy.py --size 384x384 --frames 8

Variants: PyTorch float32 ``step`` (reference), ORT float32, ORT int8 dynamic
(``quantize_dynamic``, Conv -> ConvInteger, per-channel weights), ORT int8 static (``quantize_static``,
QDQ, per-channel weights, activations calibrated on a few synthetic frames). Per variant: seconds
per continuation frame (median/p10/p90 after 2 warm-up frames), and the depth difference to
PyTorch float32 on the same synthetic frames, each side carrying its own state (median and p99 of
|d - d_ref| / max(d_ref, 0.1 m), and the same for the evaluated uncertainty).
The weights are random (seed 0): timings are representative, the quantisation error of trained
weights may differ. Writes bench/studies/results/<--name>.json.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/: bench_common and the maintained benches
import bench_common as bc
from bench_inference import build, motion, test_frame
from m4depthu.inference.onnx_export import MOTION_INPUT_NAMES, OnnxStreamer, export_onnx, initial_state, state_names


def torch_reference(net, height, width, frames):
    rotation, translation, focal, principal = motion(height, width, "cpu")
    state, outs, feeds, times = None, [], [], []
    for t in range(frames):
        image = test_frame(t, height, width, "cpu")
        previous = initial_state(net, height, width) if state is None else [x.numpy() for level in state for x in level]
        feed = dict(zip(MOTION_INPUT_NAMES, [x.numpy() for x in (image, rotation, translation, focal, principal)] + [np.array([t == 0])]))
        feed.update(zip(state_names(net.config.levels), previous))
        feeds.append(feed)
        t0 = time.perf_counter()
        with torch.inference_mode():
            out, state = net.step(image, rotation, translation, focal, principal, t == 0, state)
        times.append(time.perf_counter() - t0)
        outs.append({k: v.numpy().copy() for k, v in out.items()})
    return outs, feeds, times[2:]


def run_onnx(path: Path, height, width, frames, threads):
    import onnxruntime

    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = threads
    streamer = OnnxStreamer(path)
    streamer.session = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    rotation, translation, focal, principal = (x.numpy() for x in motion(height, width, "cpu"))
    outs, times = [], []
    for t in range(frames):
        image = test_frame(t, height, width, "cpu").numpy()
        t0 = time.perf_counter()
        out = streamer.step(image, rotation, translation, focal, principal)
        times.append(time.perf_counter() - t0)
        outs.append(out)
    return outs, times[2:]


def differences(outs, reference, key="rel_uncertainty_depth"):
    rel_depth, rel_unc = [], []
    for o, r in zip(outs[1:], reference[1:]):  # frame 0 is the 1000 m prior
        rel_depth.append((np.abs(o["depth"] - r["depth"]) / np.maximum(np.abs(r["depth"]), 0.1)).ravel())
        rel_unc.append((np.abs(o[key] - r[key]) / np.maximum(np.abs(r[key]), 1e-3)).ravel())
    d, u = np.concatenate(rel_depth), np.concatenate(rel_unc)
    return {
        "depth_rel_median": float(np.median(d)), "depth_rel_p99": float(np.quantile(d, 0.99)),
        "uncertainty_rel_median": float(np.median(u)), "uncertainty_rel_p99": float(np.quantile(u, 0.99)),
    }


class Calibration:
    """quantize_static data reader over recorded graph feeds."""

    def __init__(self, feeds):
        self.feeds = iter([{k: np.asarray(v, dtype=bool if k == "new_traj" else np.float32) for k, v in f.items()} for f in feeds])

    def get_next(self):
        return next(self.feeds, None)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", default="384x384")
    parser.add_argument("--frames", type=int, default=8, help="frames per variant (2 warm-up + timed)")
    parser.add_argument("--calibration-frames", type=int, default=4)
    parser.add_argument("--variants", nargs="+", default=["fp32", "int8_dynamic", "int8_static"])
    parser.add_argument("--threads", type=int, default=None, help="torch and ORT intra-op threads (default: torch's)")
    parser.add_argument("--name", default="deploy_cpu")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_dynamic, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    height, width = bc.parse_size(args.size)
    threads = torch.get_num_threads()
    net = build("cpu")
    report = {"machine": bc.machine_info(), "ceiling_before": bc.matmul_ceiling(), "size": args.size, "variants": {}}
    reference, feeds, ref_times = torch_reference(net, height, width, args.frames)
    report["variants"]["pytorch_fp32"] = {"seconds": bc.quantiles(ref_times), "load_average": bc.load_average()}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        fp32 = tmp / "step_fp32.onnx"
        t0 = time.perf_counter()
        export_onnx(net, fp32, height, width)
        report["export_seconds"] = time.perf_counter() - t0
        pre = tmp / "step_pre.onnx"
        try:
            quant_pre_process(str(fp32), str(pre), skip_symbolic_shape=True)
        except Exception as error:  # noqa: BLE001
            report["pre_process_error"] = repr(error)
            pre = fp32
        paths = {"fp32": fp32}
        for name in args.variants:
            try:
                if name == "int8_dynamic":
                    paths[name] = tmp / "step_int8_dynamic.onnx"
                    quantize_dynamic(str(pre), str(paths[name]), weight_type=QuantType.QInt8, per_channel=True, op_types_to_quantize=["Conv"])
                elif name == "int8_static":
                    paths[name] = tmp / "step_int8_static.onnx"
                    quantize_static(
                        str(pre), str(paths[name]), Calibration(feeds[1 : 1 + args.calibration_frames]),
                        quant_format=QuantFormat.QDQ, per_channel=True, op_types_to_quantize=["Conv"],
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8, calibrate_method=CalibrationMethod.MinMax,
                    )
            except Exception as error:  # noqa: BLE001 - report, go on with the other variants
                report["variants"][f"ort_{name}"] = {"error": repr(error)}
                paths.pop(name, None)
        for name in args.variants:
            if name not in paths:
                continue
            try:
                outs, times = run_onnx(paths[name], height, width, args.frames, threads)
                report["variants"][f"ort_{name}"] = {
                    "seconds": bc.quantiles(times), "load_average": bc.load_average(),
                    "model_mb": paths[name].stat().st_size / 1e6, **differences(outs, reference),
                }
            except Exception as error:  # noqa: BLE001
                report["variants"][f"ort_{name}"] = {"error": repr(error)}
    report["ceiling_after"] = bc.matmul_ceiling()
    print(f"machine: {bc.describe_cpu(report['machine'])}, threads {threads}; ceiling {report['ceiling_before']['gflops_median']:.0f} / "
          f"{report['ceiling_after']['gflops_median']:.0f} GFLOP/s (median before/after); {args.size}")
    print(f"{'variant':<18} {'median ms':>9} {'p10':>6} {'p90':>6} {'d rel med':>10} {'d rel p99':>10} {'u rel p99':>10}  load")
    for name, v in report["variants"].items():
        if "error" in v:
            print(f"{name:<18} error: {v['error'][:200]}")
            continue
        s = v["seconds"]
        print(f"{name:<18} {s['median'] * 1e3:9.0f} {s['p10'] * 1e3:6.0f} {s['p90'] * 1e3:6.0f} {v.get('depth_rel_median', 0):10.2e} "
              f"{v.get('depth_rel_p99', 0):10.2e} {v.get('uncertainty_rel_p99', 0):10.2e}  {v['load_average']}")
    print(f"wrote {bc.write_result(args.name, report, directory=Path(__file__).resolve().parent / 'results')}")


if __name__ == "__main__":
    main()
