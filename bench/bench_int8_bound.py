"""How far can precision=int8 go on this CPU? The int8 speed-up with its quantisation passes free, e.g.

    python bench/bench_int8_bound.py                                    # 384x384, 2 threads
    ONEDNN_MAX_CPU_ISA=AVX2 python bench/bench_int8_bound.py --name int8_bound_isa_AVX2

Streams a float32 and an int8 network (``set_refiner_precision(net, "int8")``, random weights,
calibrated on their first frames) with interleaved frames, then captures the input of every int8
convolution of one frame and replays each convolution alone, interleaved, three ways:

* ``float32``: as the float32 network runs it (oneDNN conv with its LeakyReLU fused);
* ``int8 as run``: ``Int8Conv2d.conv_leaky_relu`` (quantise the input, int8 conv, LeakyReLU);
* ``int8 kernel``: oneDNN's int8 convolution alone on an already quantised input.

With F the float32 frame, A the covered convolutions in float32 and K their int8 kernels, the
speed-up precision=int8 could reach with its coverage if quantising and activating cost nothing
(a perfectly fused kernel) is F / (F - A + K), and F / (F - A) if the covered convolutions cost
nothing at all. Prints the CPU, oneDNN's ISA cap and both bounds; writes results/<--name>--<machine>.json.
The inputs are recorded through ``int8_settings(input_observer=...)`` (m4depthu.inference.int8).
"""

from __future__ import annotations

import argparse
import copy
import os

import bench_common as bc
import torch
from bench_deploy_bf16 import add_int8_variant_options, int8_variant_report, int8_variant_settings
from bench_inference import Streamer, build

from m4depthu.inference.int8 import DEFAULT_CALIBRATION_CALLS, Int8Conv2d, int8_settings
from m4depthu.inference.precision import set_refiner_precision
from m4depthu.model.fused_conv import float_conv_leaky_relu

NEGATIVE_SLOPE = 0.1  # the refiners' LeakyReLU


def capture_int8_inputs(stream: Streamer) -> list[tuple[Int8Conv2d, torch.Tensor]]:
    """(module, input) of every calibrated int8 convolution call of one streamed frame."""
    captured: list[tuple[Int8Conv2d, torch.Tensor]] = []
    with int8_settings(input_observer=lambda module, x: captured.append((module, x.clone()))):
        stream()
    return captured


def kernel_call(module: Int8Conv2d, x: torch.Tensor):
    """OneDNN's int8 convolution of ``module`` on ``x`` quantised beforehand (the kernel alone)."""
    q = module.quantize(x)
    return lambda: module.convolve_codes(q)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", default="384x384")
    parser.add_argument(
        "--rounds", type=int, default=8, help="interleaved rounds (one frame of each network, every replay once)"
    )
    add_int8_variant_options(parser)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--name", default="int8_bound")
    args = parser.parse_args()
    with int8_settings(**int8_variant_settings(args)):
        run(args)


def run(args: argparse.Namespace) -> None:
    if args.threads:
        torch.set_num_threads(args.threads)
    height, width = bc.parse_size(args.size)
    info = bc.machine_info()
    isa = os.environ.get("ONEDNN_MAX_CPU_ISA", "ALL")
    print(
        f"# {bc.describe_cpu(info)}, ONEDNN_MAX_CPU_ISA={isa}, {torch.get_num_threads()} threads, "
        f"load {info['load_average_start']}"
    )

    exact = build("cpu")
    reduced = set_refiner_precision(copy.deepcopy(exact), "int8")
    streams = {"float32": Streamer(exact, height, width, "cpu"), "int8": Streamer(reduced, height, width, "cpu")}
    for name, stream in streams.items():  # first frame, one continuation frame (int8: + its calibration)
        for _ in range(2 + (DEFAULT_CALIBRATION_CALLS if name == "int8" else 0)):
            stream()
    captured = capture_int8_inputs(streams["int8"])
    if not captured:
        raise SystemExit("no int8 convolution ran: is oneDNN's int8 convolution available in this torch?")
    replays = []
    with torch.inference_mode():
        for module, x in captured:
            float_conv = module.to_float()
            replays.append(
                {
                    "float32": lambda c=float_conv, x=x: float_conv_leaky_relu(c, x, NEGATIVE_SLOPE),
                    "int8 as run": lambda m=module, x=x: m.conv_leaky_relu(x, NEGATIVE_SLOPE),
                    "int8 kernel": kernel_call(module, x),
                    "shape": list(x.shape),
                    "weight": list(module.weight.shape),
                }
            )

    kinds = ("float32", "int8 as run", "int8 kernel")
    frames = {name: [] for name in streams}
    replay_times = [{k: [] for k in kinds} for _ in replays]
    for _ in range(args.rounds):
        for name, stream in streams.items():
            frames[name] += bc.time_calls(stream, 1, warmup=0)
        with torch.inference_mode():
            for replay, times in zip(replays, replay_times):
                for kind in kinds:
                    times[kind] += bc.time_calls(lambda _: replay[kind](), 1, warmup=1)

    frame = {name: bc.quantiles(v)["median"] for name, v in frames.items()}
    covered = {k: sum(bc.quantiles(t[k])["median"] for t in replay_times) for k in kinds}
    rest = frame["float32"] - covered["float32"]
    result = {
        "machine": info,
        "onednn_max_cpu_isa": isa,
        "size": args.size,
        "rounds": args.rounds,
        **int8_variant_report(),
        "frame_seconds": {name: bc.quantiles(v) for name, v in frames.items()},
        "int8_convolutions_per_frame": len(replays),
        "covered_seconds": covered,
        "float32_rest_seconds": rest,
        "speedup_measured": frame["float32"] / frame["int8"],
        "speedup_bound_free_quantisation": frame["float32"] / (rest + covered["int8 kernel"]),
        "speedup_bound_free_convolutions": frame["float32"] / rest,
        "convolutions": [
            {"input": r["shape"], "weight": r["weight"], **{k: bc.quantiles(t[k])["median"] for k in kinds}}
            for r, t in zip(replays, replay_times)
        ],
    }
    ms = {k: 1e3 * v for k, v in covered.items()}
    print(
        f"frame: float32 {1e3 * frame['float32']:.0f} ms, int8 {1e3 * frame['int8']:.0f} ms "
        f"(x{result['speedup_measured']:.2f}); {len(replays)} int8 convolutions per frame"
    )
    print(
        f"those convolutions alone: float32 {ms['float32']:.0f} ms, int8 as run {ms['int8 as run']:.0f} ms, "
        f"int8 kernel {ms['int8 kernel']:.0f} ms (x{covered['float32'] / covered['int8 kernel']:.2f}); "
        f"the float32 rest of the frame {1e3 * rest:.0f} ms"
    )
    print(
        f"bound with quantisation and LeakyReLU free: x{result['speedup_bound_free_quantisation']:.2f}; "
        f"with the covered convolutions free: x{result['speedup_bound_free_convolutions']:.2f}"
    )
    print(f"wrote {bc.write_result(args.name, result)}")


if __name__ == "__main__":
    main()
