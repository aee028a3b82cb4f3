"""How close to the matmul ceiling can a training step get with oneDNN's convolutions? e.g.

    python bench/bench_training_conv_bound.py                      # 384x384, seq 4, batch 1
    python bench/bench_training_conv_bound.py --size 64x64 --batch 3

Records every convolution a real training step runs (forward ``aten.convolution`` and backward
``aten.convolution_backward`` with its output mask, the exact sizes and strides, so channels-last
stays channels-last), then replays each one alone on random tensors of the same layout and times
it. The sum over the step is the time of a step made of its convolutions only, run at their
isolated speed: every other operator (cost volumes, warps, normalisation, the loss, Adam) free.
Its FLOP rate against the matmul ceiling of the same run is therefore an upper bound on the
fraction of the ceiling that this network's training step can reach with these kernels.

Prints the bound, the measured step (same process, interleaved with the replays' rounds) and the
ten most expensive convolution calls with their own efficiency; each round also measures the
ceiling (the host's speed drifts within minutes), and the fractions are given round by round
against it. Writes results/<--name>--<machine>.json.
"""

from __future__ import annotations

import argparse
import collections

import bench_common as bc
import torch
from bench_training import Trainer, make_batch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils.flop_counter import conv_backward_flop, conv_flop_count

aten = torch.ops.aten


def _layout(t: torch.Tensor | None) -> tuple | None:
    return None if t is None else (tuple(t.shape), tuple(t.stride()), t.dtype)


class ConvRecorder(TorchDispatchMode):
    """Counts the distinct convolution calls of what runs under it (signature -> calls)."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: collections.Counter = collections.Counter()

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if func is aten.convolution.default:
            x, w, b, stride, padding, dilation, transposed, output_padding, groups = args
            self.calls[
                (
                    "forward",
                    _layout(x),
                    _layout(w),
                    _layout(b),
                    tuple(stride),
                    tuple(padding),
                    tuple(dilation),
                    bool(transposed),
                    tuple(output_padding),
                    int(groups),
                    None,
                    None,
                )
            ] += 1
        elif func is aten.convolution_backward.default:
            (grad, x, w, bias_sizes, stride, padding, dilation, transposed, output_padding, groups, mask) = args
            self.calls[
                (
                    "backward",
                    _layout(x),
                    _layout(w),
                    None if bias_sizes is None else tuple(bias_sizes),
                    tuple(stride),
                    tuple(padding),
                    tuple(dilation),
                    bool(transposed),
                    tuple(output_padding),
                    int(groups),
                    tuple(bool(m) for m in mask),
                    _layout(grad),
                )
            ] += 1
        return func(*args, **kwargs)


def _tensor(layout: tuple) -> torch.Tensor:
    shape, stride, dtype = layout
    return torch.empty_strided(shape, stride, dtype=dtype).normal_()


def replay(signature: tuple):
    """(a zero-argument call of the recorded convolution on fresh tensors, its FLOPs)."""
    kind, x_l, w_l, b, stride, padding, dilation, transposed, output_padding, groups, mask, grad_l = signature
    x, w = _tensor(x_l), _tensor(w_l)
    if kind == "forward":
        bias = None if b is None else _tensor(b)
        out_shape = aten.convolution.default(
            x, w, bias, list(stride), list(padding), list(dilation), transposed, list(output_padding), groups
        ).shape
        flops = conv_flop_count(list(x.shape), list(w.shape), list(out_shape), transposed=transposed)

        def call():
            return aten.convolution.default(
                x, w, bias, list(stride), list(padding), list(dilation), transposed, list(output_padding), groups
            )

        return call, flops
    grad = _tensor(grad_l)

    def call():
        return aten.convolution_backward.default(
            grad,
            x,
            w,
            None if b is None else list(b),
            list(stride),
            list(padding),
            list(dilation),
            transposed,
            list(output_padding),
            groups,
            list(mask),
        )

    flops = conv_backward_flop(
        grad, x, w, b, stride, padding, dilation, transposed, output_padding, groups, list(mask), out_val=call()
    )
    return call, flops


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", default="384x384")
    parser.add_argument("--frames", type=int, default=4)
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--rounds", type=int, default=3, help="rounds of (one training step, every convolution once)")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--name", default="training_conv_bound")
    args = parser.parse_args()
    from m4depthu.training.host_memory import keep_freed_memory

    kept = keep_freed_memory()  # as train.py does: the step's own time, without page faults
    if args.threads:
        torch.set_num_threads(args.threads)
    height, width = bc.parse_size(args.size)
    info = bc.machine_info()
    print(
        f"# {bc.describe_cpu(info)}, {torch.get_num_threads()} threads, load {info['load_average_start']}, "
        f"keep_freed_memory {kept}"
    )

    trainer = Trainer("cpu", amp=False)
    batch = make_batch(args.batch, args.frames, height, width, "cpu")
    trainer.step(batch)  # warm-up (oneDNN primitive caches, allocator)
    recorder = ConvRecorder()
    with recorder:
        trainer.step(batch)
    replays = [(sig, count, *replay(sig)) for sig, count in recorder.calls.items()]
    step_flops = sum(count * flops for _, count, _, flops in replays)
    print(
        f"# {sum(recorder.calls.values())} convolution calls per step, {len(replays)} distinct, "
        f"{step_flops / 1e9:.1f} GFLOP per step"
    )

    ceiling_start = bc.matmul_ceiling()
    step_times, conv_times = [], {sig: [] for sig, *_ in replays}
    # The host's speed drifts within minutes: each round measures its own ceiling (best of 3
    # products) next to its step and its replays, and the fractions are taken round by round.
    round_ceilings, round_conv_seconds = [], []
    for _ in range(args.rounds):
        round_ceilings.append(bc.matmul_ceiling(repeats=3)["gflops_best"])
        step_times += bc.time_calls(lambda _: trainer.step(batch), 1, warmup=0)
        seconds = 0.0
        for sig, count, call, _ in replays:
            conv_times[sig] += bc.time_calls(lambda _: call(), 1, warmup=1)
            seconds += count * conv_times[sig][-1]
        round_conv_seconds.append(seconds)
    ceiling_end = bc.matmul_ceiling()
    round_bound = [step_flops / t / 1e9 / c for t, c in zip(round_conv_seconds, round_ceilings)]
    round_step = [step_flops / t / 1e9 / c for t, c in zip(step_times, round_ceilings)]
    ceiling = max(ceiling_start["gflops_median"], ceiling_end["gflops_median"])
    best = max(ceiling_start["gflops_best"], ceiling_end["gflops_best"])

    rows = []
    for sig, count, _, flops in replays:
        seconds = bc.quantiles(conv_times[sig])["median"]
        fastest = min(conv_times[sig])
        kind, x_l, w_l, *_rest = sig
        mask = sig[10]
        rows.append(
            {
                "kind": kind if kind == "forward" else f"backward{''.join('xwb'[i] for i, m in enumerate(mask) if m)}",
                "input": list(x_l[0]),
                "channels_last": x_l[1][1] == 1 and x_l[0][1] > 1,
                "weight": list(w_l[0]),
                "calls": count,
                "seconds_each": seconds,
                "fastest_seconds_each": fastest,
                "gflop_each": flops / 1e9,
                "gflops": flops / seconds / 1e9,
                "seconds_per_step": count * seconds,
            }
        )
    conv_seconds = sum(r["seconds_per_step"] for r in rows)
    conv_fastest = sum(r["calls"] * r["fastest_seconds_each"] for r in rows)
    step = bc.quantiles(step_times)["median"]
    bound = step_flops / conv_seconds / 1e9
    bound_fastest = step_flops / conv_fastest / 1e9  # each convolution at its fastest round: the generous bound
    result = {
        "machine": info,
        "keep_freed_memory": kept,
        "size": args.size,
        "frames": args.frames,
        "batch": args.batch,
        "ceiling_start": ceiling_start,
        "ceiling_end": ceiling_end,
        "step_gflop": step_flops / 1e9,
        "step_seconds_median": step,
        "step_seconds": step_times,
        "round_ceilings_gflops": round_ceilings,
        "round_convolutions_only_seconds": round_conv_seconds,
        "round_bound_fraction": round_bound,
        "round_step_fraction": round_step,
        "convolutions_only_seconds": conv_seconds,
        "convolutions_only_fastest_seconds": conv_fastest,
        "bound_fastest_fraction_of_best_ceiling": bound_fastest / best,
        "bound_fraction_of_median_ceiling": bound / ceiling,
        "bound_fraction_of_best_ceiling": bound / best,
        "step_fraction_of_median_ceiling": step_flops / step / 1e9 / ceiling,
        "convolutions": sorted(rows, key=lambda r: -r["seconds_per_step"]),
    }
    print(
        f"ceiling median {ceiling:.0f} GFLOP/s (best {best:.0f}); step {step:.3f} s = "
        f"{100 * result['step_fraction_of_median_ceiling']:.0f} % of the median ceiling"
    )
    print(
        f"convolutions alone {conv_seconds:.3f} s/step at {bound:.0f} GFLOP/s = "
        f"{100 * bound / ceiling:.0f} % of the median ceiling, {100 * bound / best:.0f} % of the best "
        f"(the bound: everything else free)"
    )
    print(
        f"each convolution at its fastest round: {conv_fastest:.3f} s/step = {100 * bound_fastest / best:.0f} % of "
        f"the best ceiling (the generous bound)"
    )
    print(
        f"round by round, against that round's own ceiling ({', '.join(f'{c:.0f}' for c in round_ceilings)} GFLOP/s): "
        f"convolutions alone {', '.join(f'{100 * b:.0f}' for b in round_bound)} %; "
        f"the step {', '.join(f'{100 * b:.0f}' for b in round_step)} %"
    )
    print("kind        calls  input               weight              ms each  GFLOP/s  ms/step")
    for r in result["convolutions"][:10]:
        print(
            f"{r['kind']:<11} {r['calls']:>5}  {str(r['input']):<19} {str(r['weight']):<19} "
            f"{1e3 * r['seconds_each']:7.1f}  {r['gflops']:7.0f}  {1e3 * r['seconds_per_step']:7.1f}"
        )
    by_kind = collections.defaultdict(lambda: [0.0, 0.0])
    for r in rows:
        by_kind[r["kind"]][0] += r["seconds_per_step"]
        by_kind[r["kind"]][1] += r["calls"] * r["gflop_each"]
    for kind, (seconds, gflop) in sorted(by_kind.items()):
        print(
            f"# {kind}: {seconds:.3f} s/step, {gflop:.1f} GFLOP, {gflop / seconds:.0f} GFLOP/s "
            f"= {100 * gflop / seconds / ceiling:.0f} % of the median ceiling"
        )
    result["by_kind"] = {k: {"seconds_per_step": s, "gflop": g} for k, (s, g) in by_kind.items()}
    print(f"wrote {bc.write_result(args.name, result)}")


if __name__ == "__main__":
    main()
