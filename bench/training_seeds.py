"""Does a training run learn, for several seeds? Runs ``train.py`` once per seed and checks the outcome.

    python bench/training_seeds.py                                   # the default run, seeds 42 1 2
    python bench/training_seeds.py --seeds 42 7 --name cpu_urho -- experiment=cpu_urho
    python bench/training_seeds.py --check-only outputs/bench_seeds/...   # re-read finished runs

Each run is ``python train.py seed=S data.seed=S test_baselines=true logger=csv <overrides>`` in its
own Hydra folder; its ``test_baselines.json`` (the best checkpoint by validation AuSE and the
seed's untrained network on the held-out test flights, each with the AuSE of a random ordering
of its own predictions) is collected. The default run's criteria (issue: "training that
demonstrably learns") are checked per seed:

* the trained network beats the untrained one on AbsRel, RMSE log and δ<1.25;
* each of its three AuSE is at most ``--max-ause-ratio`` (0.8) of the random ordering's.

Prints the machine, the wall time of each run, a table of all runs and their spread (min, max,
median), and writes everything to ``bench/results/training_seeds_<name>.json``. The exit code is 0
only if every seed meets every criterion.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import bench_common as bc

REPO = Path(__file__).resolve().parents[1]
HEADLINE = ("AbsRel", "AuSE_AbsRel", "RMSE_log", "AuSE_RMSE_log", "Delta1", "AuSE_Delta")
HIGHER_IS_BETTER = {"Delta1"}


def run_seed(seed: int, name: str, overrides: list[str]) -> tuple[Path, float]:
    """Train one seed; returns its run folder and wall time (s)."""
    out = REPO / "outputs" / "bench_seeds" / name / f"seed{seed}"
    command = [sys.executable, "train.py", f"seed={seed}", f"data.seed={seed}", "test_baselines=true", "logger=csv",
               "~callbacks.progress_bar", "trainer.enable_progress_bar=false", f"task_name=bench_seeds_{name}",
               f"hydra.run.dir={out}", *overrides]
    print("$", " ".join(command), flush=True)
    start = time.perf_counter()
    subprocess.run(command, cwd=REPO, check=True)
    return out, time.perf_counter() - start


def read_run(folder: Path) -> dict[str, dict[str, float]]:
    """``{"trained": metrics, "untrained": metrics}`` from a run's test_baselines.json."""
    table = json.loads((folder / "test_baselines.json").read_text())
    trained = next(v for k, v in table.items() if not k.startswith("untrained"))
    untrained = next(v for k, v in table.items() if k.startswith("untrained"))
    best = next(k for k in table if not k.startswith("untrained"))
    return {"trained": trained, "untrained": untrained, "label": best}


def criteria(run: dict, max_ause_ratio: float) -> dict[str, bool]:
    trained, untrained = run["trained"], run["untrained"]
    checks = {}
    for metric in ("AbsRel", "RMSE_log", "Delta1"):
        better = trained[metric] > untrained[metric] if metric in HIGHER_IS_BETTER else trained[metric] < untrained[metric]
        checks[f"beats untrained on {metric}"] = bool(better)
    for metric in ("AbsRel", "RMSE_log", "Delta"):
        ratio = trained[f"AuSE_{metric}"] / trained[f"RandomAuSE_{metric}"]
        checks[f"AuSE_{metric} <= {max_ause_ratio} x random ({ratio:.2f})"] = bool(ratio <= max_ause_ratio)
    return checks


def markdown(runs: dict[int, dict], walls: dict[int, float]) -> str:
    head = "| seed | network | wall | " + " | ".join(HEADLINE) + " | random AuSE AbsRel / RMSE log / δ |"
    lines = [head, "|---" * (len(HEADLINE) + 4) + "|"]
    for seed, run in runs.items():
        for role in ("trained", "untrained"):
            m = run[role]
            wall = f"{walls[seed] / 60:.1f} min" if role == "trained" and seed in walls else ""
            label = run["label"].split(", ", 1)[-1] if role == "trained" else "untrained"
            random = " / ".join(f"{m[f'RandomAuSE_{k}']:.3f}" for k in ("AbsRel", "RMSE_log", "Delta"))
            lines.append(f"| {seed} | {label} | {wall} | " + " | ".join(f"{m[k]:.3f}" for k in HEADLINE) + f" | {random} |")
    for metric in HEADLINE:
        values = [run["trained"][metric] for run in runs.values()]
        lines.append(f"<!-- {metric}: min {min(values):.3f} max {max(values):.3f} median {statistics.median(values):.3f} -->")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[42, 1, 2])
    parser.add_argument("--name", default="default", help="results name (and output folder)")
    parser.add_argument("--max-ause-ratio", type=float, default=0.8)
    parser.add_argument("--check-only", action="store_true", help="only read runs already in outputs/bench_seeds/<name>")
    parser.add_argument("overrides", nargs="*", help="train.py overrides (after --)")
    args = parser.parse_args()
    info = bc.machine_info()
    print(f"machine: {bc.describe_cpu(info)}, {info['cpus_visible']} CPUs, torch {info['torch']}, load {info['load_average_start']}")
    runs, walls = {}, {}
    for seed in args.seeds:
        if args.check_only:
            folder = REPO / "outputs" / "bench_seeds" / args.name / f"seed{seed}"
        else:
            folder, walls[seed] = run_seed(seed, args.name, args.overrides)
        runs[seed] = read_run(folder)
    table = markdown(runs, walls)
    print(table)
    ok = True
    results = {"machine": info, "overrides": args.overrides, "wall_s": walls, "runs": {}}
    for seed, run in runs.items():
        checks = criteria(run, args.max_ause_ratio)
        ok &= all(checks.values())
        print(f"seed {seed}: " + "; ".join(f"{k}: {'yes' if v else 'NO'}" for k, v in checks.items()))
        results["runs"][str(seed)] = {**run, "criteria": checks}
    spread = {}
    for metric in HEADLINE:
        values = [run["trained"][metric] for run in runs.values()]
        spread[metric] = {"min": min(values), "max": max(values), "median": statistics.median(values)}
    results["spread"] = spread
    results["all_criteria_met"] = ok
    bc.RESULTS.mkdir(exist_ok=True)
    path = bc.RESULTS / f"training_seeds_{args.name}.json"
    path.write_text(json.dumps(results, indent=2) + "\n")
    print(f"all criteria met: {ok}; wrote {path}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
