"""A reduced-precision deploy path (bf16, int8, fp16) against the exact float32 path: speed and accuracy cost, e.g.

    python bench/bench_deploy_bf16.py --checkpoints outputs/.../last.ckpt [more.ckpt ...]
    python bench/bench_deploy_bf16.py --threads 1 --name deploy_bf16_1thread --skip-accuracy
    python bench/bench_deploy_bf16.py --precision int8 --name deploy_int8 --checkpoints X.ckpt
    ONEDNN_MAX_CPU_ISA=AVX512_CORE_VNNI python bench/bench_deploy_bf16.py --precision int8 --skip-accuracy ...
    python bench/bench_deploy_bf16.py --device cuda --precision fp16 --skip-accuracy   # GPU

Speed: streaming inference (batch 1) at each --sizes, random weights (seed 0), one float32 and one
reduced-precision network (``m4depthu.inference.precision``) fed interleaved frames (each with its
own state), so a change of machine load hits both alike; median / p10 / p90 ms per continuation
frame. int8 streams its calibration frames (exact float32) before the timed ones.

Accuracy: for each checkpoint, eval.py's own code (``m4depthu.evaluation.run.evaluate``) streams
the synthetic test set (data=synthetic, generated on first use) through the float32 network and
through the same checkpoint in --precision (``compare_precision=...``), on the same frames;
the JSON and the table give both metric rows and the relative change of every metric.
Writes results/<--name>--<machine>.json (bench/README.md); prints the CPU model, its flags and oneDNN's ISA cap.
The --int8-* options rerun a variant of precision=int8 through ``m4depthu.inference.int8.int8_settings``.
"""

from __future__ import annotations

import argparse
import copy
import os
import shutil
import time
from pathlib import Path

import bench_common as bc
import torch
from bench_inference import Streamer, build
from hydra import compose, initialize_config_dir

import m4depthu.inference.int8 as int8_module
from m4depthu.evaluation.run import evaluate
from m4depthu.inference.int8 import DEFAULT_CALIBRATION_CALLS, INT8_SETTINGS, int8_settings
from m4depthu.inference.precision import set_refiner_precision

REPO = Path(__file__).resolve().parents[1]
REDUCED_SCHEMES = {
    "seven_bit_activations": int8_module.SEVEN_BIT_ACTIVATIONS,
    "seven_bit_weights": int8_module.SEVEN_BIT_WEIGHTS,
}
REPORTED = ("AbsRel", "AuSE_AbsRel", "RMSE_log", "AuSE_RMSE_log", "Delta1", "AuSE_Delta")


def speed(height: int, width: int, frames: int, device: str = "cpu", precision: str = "bf16") -> dict:
    exact = build(device)
    reduced = set_refiner_precision(copy.deepcopy(exact), precision)
    streams = {"float32": Streamer(exact, height, width, device), precision: Streamer(reduced, height, width, device)}
    for name, s in streams.items():  # warm-up: the first frame (prior only), one continuation frame
        for _ in range(2 + (DEFAULT_CALIBRATION_CALLS if name == "int8" else 0)):  # (int8: + its calibration)
            s()
    samples: dict[str, list[float]] = {name: [] for name in streams}
    for _ in range(frames):
        for name, s in streams.items():
            samples[name] += bc.time_calls(s, 1, warmup=0, device=device)
    result = {name: bc.quantiles(v) for name, v in samples.items()}
    return {
        "size": f"{height}x{width}",
        "device": device,
        "precision": precision,
        "seconds": result,
        "speedup_median": result["float32"]["median"] / result[precision]["median"],
        "load_average": bc.load_average(),
    }


def validation_split(cfg, directory: Path) -> Path:
    """A split directory holding only the validation flights' CSVs (``data.val_trajectories`` of
    ``data.val_split``), for choosing deploy settings without looking at the test flights."""
    source = Path(cfg.data.val_split)
    wanted = {f"{name}.csv" for name in cfg.data.val_trajectories}
    csvs = sorted(p for p in source.rglob("*.csv") if p.name in wanted)
    if not csvs:
        raise SystemExit(f"no CSV of the validation flights {sorted(wanted)} under {source}")
    for csv in csvs:
        target = directory / csv.relative_to(source)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(csv, target)
    return directory


def accuracy(
    checkpoint: Path, output_dir: Path, precision: str = "bf16", split: str = "test", data_overrides: tuple = ()
) -> dict:
    overrides = [
        f"paths.cache_dir={REPO / 'data_cache'}",
        "data=synthetic",
        *data_overrides,
        f"ckpt_path={checkpoint}",
        f"compare_ckpt_path={checkpoint}",
        f"compare_precision={precision}",
        "progress=false",
        "plots=false",
        "num_samples=0",
        f"paths.output_dir={output_dir}",
    ]
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        cfg = compose("eval", overrides=overrides)
        if split == "validation":
            cfg = compose(
                "eval",
                overrides=[*overrides, f"data.test_split={validation_split(cfg, output_dir / 'validation_split')}"],
            )
    t0 = time.perf_counter()
    results = evaluate(cfg)
    exact_label, reduced_label = list(results)
    exact, reduced = results[exact_label], results[reduced_label]
    change = {k: (reduced[k] - exact[k]) / abs(exact[k]) if exact[k] else float("nan") for k in exact}
    return {
        "checkpoint": str(checkpoint),
        "split": split,
        "float32": exact,
        precision: reduced,
        "relative_change": change,
        "seconds": time.perf_counter() - t0,
        "load_average": bc.load_average(),
    }


def add_int8_variant_options(parser: argparse.ArgumentParser) -> None:
    """Options that rerun precision=int8 as it was before, or with another equalisation strength."""
    parser.add_argument(
        "--int8-elementwise-quantization",
        action="store_true",
        help="int8 inputs quantised by five elementwise operations (the fallback) instead of one pass",
    )
    parser.add_argument(
        "--int8-first-conv-equalization",
        type=float,
        default=None,
        metavar="ALPHA",
        help="channel equalisation strength of the first trunk convolution in int8 (default: the module's)",
    )
    parser.add_argument(
        "--int8-first-conv-float32",
        action="store_true",
        help="int8 as before the first trunk convolution joined it (that convolution in float32)",
    )
    parser.add_argument(
        "--int8-reduced-scheme",
        choices=sorted(REDUCED_SCHEMES),
        default=None,
        help="integer ranges of int8 on CPUs whose kernel saturates int16 pair sums (no VNNI); "
        "default: the module's (int8.REDUCED_RANGE)",
    )


def int8_variant_settings(args: argparse.Namespace) -> dict:
    """The ``int8_settings(...)`` changes the --int8-* options ask for (empty: the product's int8)."""
    changes: dict = {}
    if args.int8_first_conv_equalization is not None:
        changes["first_conv_equalization"] = args.int8_first_conv_equalization
    if args.int8_first_conv_float32:
        changes["first_conv_equalization"] = None
    if args.int8_elementwise_quantization:
        changes["one_pass_quantization"] = False
    if args.int8_reduced_scheme is not None:
        changes["reduced_range"] = REDUCED_SCHEMES[args.int8_reduced_scheme]
    return changes


def int8_variant_report() -> dict:
    """The int8 settings in force, for the result file."""
    return {
        "int8_first_conv_equalization": INT8_SETTINGS.first_conv_equalization,  # None: float32
        "int8_one_pass_quantization": int8_module.one_pass_quantization(),
    }


def int8_report() -> dict:
    """What int8 runs here: the scheme this CPU (and ISA cap) takes, and whether the CPU reports VNNI / AMX-INT8."""
    scheme = int8_module.native_int8_scheme()
    return {
        "int8_scheme": None if scheme is None else scheme.name,
        "int8_activation_max": None if scheme is None else scheme.activation_max,
        "int8_weight_max": None if scheme is None else scheme.weight_max,
        "cpu_has_int8_dot_product": int8_module.cpu_has_int8_dot_product(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoints", nargs="*", default=[], help="trained checkpoints for the accuracy part")
    parser.add_argument("--sizes", nargs="+", default=["384x384", "256x768", "384x512"])
    parser.add_argument("--frames", type=int, default=10, help="timed frames per variant and size")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--device", default="cpu", help="speed part only; the accuracy part runs eval on the CPU")
    parser.add_argument("--precision", default="bf16", choices=["bf16", "fp16", "int8"], help="fp16: CUDA; int8: CPU")
    parser.add_argument(
        "--accuracy-split",
        default="test",
        choices=["test", "validation"],
        help="validation: the validation flights of data=synthetic (choose settings there, report test)",
    )
    add_int8_variant_options(parser)
    parser.add_argument(
        "--data-override",
        action="append",
        default=[],
        help="eval.py override of the accuracy part, e.g. data.synthetic.trajectories_per_climate=9",
    )
    parser.add_argument("--skip-speed", action="store_true")
    parser.add_argument("--skip-accuracy", action="store_true")
    parser.add_argument("--name", default="deploy_bf16")
    args = parser.parse_args()
    with int8_settings(**int8_variant_settings(args)):
        run(args)


def run(args: argparse.Namespace) -> None:
    if args.threads:
        torch.set_num_threads(args.threads)
    report = {
        "machine": bc.machine_info(args.device),
        "speed": [],
        "accuracy": [],
        "data_overrides": args.data_override,
    }
    report["onednn_max_cpu_isa"] = os.environ.get("ONEDNN_MAX_CPU_ISA", "ALL")
    report.update(int8_variant_report())
    report.update(int8_report())
    print(
        f"machine: {bc.describe_cpu(report['machine'])}, ONEDNN_MAX_CPU_ISA={report['onednn_max_cpu_isa']}, "
        f"torch threads {report['machine']['torch_threads']}, load {report['machine']['load_average_start']}"
    )
    if args.precision == "int8":
        print(f"int8: {report['int8_scheme']} (CPU reports VNNI / AMX-INT8: {report['cpu_has_int8_dot_product']})")
    if not args.skip_speed:
        for size in args.sizes:
            r = speed(*bc.parse_size(size), args.frames, args.device, args.precision)
            report["speed"].append(r)
            s, p = r["seconds"], args.precision
            print(
                f"{size}: float32 {s['float32']['median'] * 1e3:.1f} ms (p10 "
                f"{s['float32']['p10'] * 1e3:.1f}, p90 {s['float32']['p90'] * 1e3:.1f}), "
                f"{p} {s[p]['median'] * 1e3:.1f} ms (p10 {s[p]['p10'] * 1e3:.1f}, p90 {s[p]['p90'] * 1e3:.1f}): "
                f"x{r['speedup_median']:.2f}, load {r['load_average']}"
            )
    if not args.skip_accuracy:
        for k, checkpoint in enumerate(args.checkpoints):
            r = accuracy(
                Path(checkpoint),
                REPO / "outputs" / "bench_deploy_bf16" / f"ckpt{k}",
                args.precision,
                args.accuracy_split,
                tuple(args.data_override),
            )
            report["accuracy"].append(r)
            print(f"\n{checkpoint}, {args.accuracy_split} split ({r['seconds']:.0f} s, load {r['load_average']}):")
            print(f"  {'metric':<14} {'float32':>9} {args.precision:>9} {'change':>8}")
            for key in REPORTED:
                print(
                    f"  {key:<14} {r['float32'][key]:9.4f} {r[args.precision][key]:9.4f} "
                    f"{100 * r['relative_change'][key]:+7.2f}%"
                )
    path = bc.write_result(args.name, report)
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
