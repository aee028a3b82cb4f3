"""Is oneDNN's int8 convolution exact on this CPU, in each integer scheme? e.g.

    python bench/int8_kernel_probe.py
    ONEDNN_MAX_CPU_ISA=AVX2 python bench/int8_kernel_probe.py --name int8_kernel_probe_isa_AVX2

For each scheme of ``m4depthu.inference.int8`` (full range, 7-bit activations, weights in
-64..64): oneDNN's u8 x s8 3x3 convolution (``onednn_int8_convolution``) against the same integer
convolution in float64, (a) at the edges of the scheme's ranges (``overflowing_probe``: every
product pair as large as the scheme allows, where a kernel that adds pairs in saturating int16
fails under full range) and (b) on uniformly random codes and weights of the scheme's ranges
(32 -> 32 channels, 24x24, 5 draws): the largest error as a fraction of the output range and the
fraction of outputs off by more than 0.1 % of it. Prints the CPU model, its flags, oneDNN's ISA cap
and the scheme ``native_int8_scheme`` chooses; writes results/<--name>--<machine>.json.
"""

from __future__ import annotations

import argparse
import os

import bench_common as bc
import torch

import m4depthu.inference.int8 as int8

SCHEMES = (int8.FULL_RANGE, int8.SEVEN_BIT_ACTIVATIONS, int8.SEVEN_BIT_WEIGHTS)


def random_case(scheme: int8.Int8Scheme, generator: torch.Generator) -> tuple[torch.Tensor, int, torch.Tensor]:
    codes = torch.randint(0, scheme.activation_max + 1, (1, 32, 24, 24), generator=generator, dtype=torch.int32)
    weight = torch.randint(
        -scheme.weight_max, scheme.weight_max + 1, (32, 32, 3, 3), generator=generator, dtype=torch.int32
    )
    zero_point = int(torch.randint(0, scheme.activation_max + 1, (1,), generator=generator))
    return codes.to(torch.uint8), zero_point, weight.to(torch.int8)


def probe(scheme: int8.Int8Scheme, draws: int = 5) -> dict:
    with torch.inference_mode():
        edge = int8.kernel_is_exact(scheme)
        generator = torch.Generator().manual_seed(0)
        worst, off = 0.0, 0.0
        for _ in range(draws):
            codes, zero_point, weight = random_case(scheme, generator)
            got = int8.onednn_int8_convolution(codes, zero_point, weight).double()
            exact = int8.integer_convolution(codes, zero_point, weight)
            span = float(exact.max() - exact.min())
            error = (got - exact).abs() / span
            worst, off = max(worst, float(error.max())), max(off, float((error > 1e-3).double().mean()))
    return {
        "scheme": scheme.name,
        "activation_max": scheme.activation_max,
        "weight_max": scheme.weight_max,
        "largest_pair_sum": scheme.largest_pair_sum,
        "exact_at_range_edges": edge,
        "random_max_error_of_output_range": worst,
        "random_fraction_off_by_0.1pct": off,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--name", default="int8_kernel_probe")
    args = parser.parse_args()
    machine = bc.machine_info("cpu")
    native = int8.native_int8_scheme()
    report = {
        "machine": machine,
        "onednn_max_cpu_isa": os.environ.get("ONEDNN_MAX_CPU_ISA", "ALL"),
        "cpu_has_int8_dot_product": int8.cpu_has_int8_dot_product(),
        "native_scheme": None if native is None else native.name,
        "schemes": [probe(s) for s in SCHEMES],
    }
    print(
        f"machine: {bc.describe_cpu(machine)}, ONEDNN_MAX_CPU_ISA={report['onednn_max_cpu_isa']}, "
        f"VNNI / AMX-INT8 reported: {report['cpu_has_int8_dot_product']}, scheme chosen: {report['native_scheme']}"
    )
    for row in report["schemes"]:
        print(
            f"  {row['scheme']:<32} pair sums up to {row['largest_pair_sum']:>5}: exact at the range edges "
            f"{row['exact_at_range_edges']}; random codes: max error "
            f"{100 * row['random_max_error_of_output_range']:.2f} % "
            f"of the output range, {100 * row['random_fraction_off_by_0.1pct']:.1f} % of outputs off by > 0.1 %"
        )
    print(f"wrote {bc.write_result(args.name, report)}")


if __name__ == "__main__":
    main()
