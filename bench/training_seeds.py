"""Does a training recipe learn for any seed? Trains it once per seed and checks each outcome.

    python bench/training_seeds.py --seeds 51836 60439 --name default            # judge on the validation flights
    python bench/training_seeds.py --seeds 7 8 --name cpu_urho -- experiment=cpu_urho
    python bench/training_seeds.py --seeds 51836 60439 --name default --check-only --split test   # the final table

A recipe is chosen on the validation flights and reported on the test flights, read once at the end
(docs/training.md, "Model selection never sees the test set"). Each run is therefore
``python train.py seed=S data.seed=S test=false logger=csv <overrides>`` in its own folder
(``--runs-dir``, default ``outputs/bench_seeds/<name>/seed<S>``): training never reads the test
flights. Then the run's best checkpoint (by the monitored validation metric) and the seed's untrained
network are scored on ``--split`` (``val`` by default, ``test`` for the final table) by
:func:`m4depthu.training.finished_run.evaluate_finished_run`, each with the AuSE of a random ordering
of its own predictions; the scores are kept in the run folder (``finished_<split>.json``), so a
second ``--check-only`` reads them again without recomputing.

Criteria, per seed:

* the trained network beats the untrained one on AbsRel, RMSE log and δ<1.25;
* each of its three AuSE is at most ``--max-ause-ratio`` (0.8) of the random ordering's;
* and, over all seeds, no AuSE at or above the random ordering's.

At most ``--allowed-failures`` seeds (default 0) may miss a per-seed criterion. Prints the machine,
each run's wall time, a table of every run (none left out) and the spread (median, worst, how many
meet each criterion), and writes ``results/training_seeds_<name>_<split>--<machine>.json``. The exit
code is 0 only if the criteria hold.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import bench_common as bc

REPO = Path(__file__).resolve().parents[1]
HEADLINE = ("AbsRel", "AuSE_AbsRel", "RMSE_log", "AuSE_RMSE_log", "Delta1", "AuSE_Delta")
HIGHER_IS_BETTER = {"Delta1"}
DEPTH_METRICS = ("AbsRel", "RMSE_log", "Delta1")
AUSE_METRICS = ("AbsRel", "RMSE_log", "Delta")
WALL_FILE = "bench_wall_s.json"


def run_seed(seed: int, folder: Path, overrides: list[str]) -> float:
    """Train one seed into ``folder`` without reading the test flights; returns the wall time (s)."""
    command = [
        sys.executable,
        "train.py",
        f"seed={seed}",
        f"data.seed={seed}",
        "test=false",
        "logger=csv",
        "~callbacks.progress_bar",
        "trainer.enable_progress_bar=false",
        f"hydra.run.dir={folder}",
        *overrides,
    ]
    print("$", " ".join(command), flush=True)
    start = time.perf_counter()
    subprocess.run(command, cwd=REPO, check=True)
    wall = time.perf_counter() - start
    (folder / WALL_FILE).write_text(json.dumps({"wall_s": wall, "machine": bc.machine_info()}) + "\n")
    return wall


def score_run(folder: Path, split: str, threads: int | None) -> dict:
    """``{"trained", "untrained", "checkpoint"}`` of a finished run on ``split`` (kept in the folder)."""
    cached = folder / f"finished_{split}.json"
    if cached.is_file():
        return json.loads(cached.read_text())
    from m4depthu.training.finished_run import evaluate_finished_run

    scores = evaluate_finished_run(folder, split, threads=threads)
    cached.write_text(json.dumps(scores, indent=2) + "\n")
    return scores


def ause_ratio(ause: float, random_ause: float) -> float:
    """``ause / random_ause``; where a random ordering's AuSE is 0 (e.g. every pixel fails δ<1.25,
    so no ordering removes an error first), 1 (no better than random) or inf if ``ause`` is not 0."""
    if random_ause == 0:
        return 1.0 if ause == 0 else float("inf")
    return ause / random_ause


def ause_ratios(metrics: dict[str, float]) -> dict[str, float]:
    """Each AuSE over the AuSE of a random ordering of the same predictions (:func:`ause_ratio`)."""
    return {m: ause_ratio(metrics[f"AuSE_{m}"], metrics[f"RandomAuSE_{m}"]) for m in AUSE_METRICS}


def criteria(run: dict, max_ause_ratio: float) -> dict[str, bool]:
    """The per-seed criteria (module docstring), named with the seed's own values."""
    trained, untrained = run["trained"], run["untrained"]
    checks = {}
    for metric in DEPTH_METRICS:
        better = (
            trained[metric] > untrained[metric] if metric in HIGHER_IS_BETTER else trained[metric] < untrained[metric]
        )
        checks[f"beats untrained on {metric}"] = bool(better)
    for metric, ratio in ause_ratios(trained).items():
        checks[f"AuSE_{metric} <= {max_ause_ratio} x random ({ratio:.2f})"] = bool(ratio <= max_ause_ratio)
    return checks


def markdown(runs: dict[int, dict], walls: dict[int, float], max_ause_ratio: float) -> str:
    """One row per seed (trained, then its untrained network); AuSE as value (random) = ratio."""

    def ause(m: dict, name: str) -> str:
        return (
            f"{m[f'AuSE_{name}']:.3f} ({m[f'RandomAuSE_{name}']:.3f}) "
            f"= {ause_ratio(m[f'AuSE_{name}'], m[f'RandomAuSE_{name}']):.2f}x"
        )

    head = (
        "| seed | network | wall | AbsRel | RMSE_log | Delta1 | AuSE_AbsRel (random) | AuSE_RMSE_log (random) "
        "| AuSE_Delta (random) | meets every criterion |"
    )
    lines = [head, "|---" * 10 + "|"]
    for seed, run in runs.items():
        ok = all(criteria(run, max_ause_ratio).values())
        for role in ("trained", "untrained"):
            m = run[role]
            wall = f"{walls[seed] / 60:.1f} min" if role == "trained" and seed in walls else ""
            label = f"trained ({Path(run['checkpoint']).stem.split('-')[0]})" if role == "trained" else "untrained"
            verdict = ("yes" if ok else "**no**") if role == "trained" else ""
            lines.append(
                f"| {seed} | {label} | {wall} | {m['AbsRel']:.3f} | {m['RMSE_log']:.3f} | {m['Delta1']:.3f} | "
                + " | ".join(ause(m, k) for k in AUSE_METRICS)
                + f" | {verdict} |"
            )
    return "\n".join(lines)


def spread(runs: dict[int, dict], max_ause_ratio: float) -> dict:
    """Median and worst of each trained metric and AuSE ratio, and how many seeds meet each criterion."""
    out: dict = {}
    for metric in HEADLINE:
        values = [run["trained"][metric] for run in runs.values()]
        worst = min(values) if metric in HIGHER_IS_BETTER else max(values)
        out[metric] = {"median": statistics.median(values), "worst": worst, "min": min(values), "max": max(values)}
    for metric in AUSE_METRICS:
        ratios = [ause_ratios(run["trained"])[metric] for run in runs.values()]
        out[f"AuSE_{metric}_ratio"] = {"median": statistics.median(ratios), "worst": max(ratios)}
    counts: dict[str, int] = {}
    for run in runs.values():
        for name, ok in criteria(run, max_ause_ratio).items():
            key = name.split(" (")[0]  # without the seed's own value
            counts[key] = counts.get(key, 0) + int(ok)
    out["seeds_meeting"] = counts
    out["seeds_meeting_every_criterion"] = sum(all(criteria(r, max_ause_ratio).values()) for r in runs.values())
    out["seeds"] = len(runs)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", required=True)
    parser.add_argument("--name", default="default", help="results name (and output folder)")
    parser.add_argument("--split", choices=("val", "test"), default="val", help="the flights the outcome is judged on")
    parser.add_argument(
        "--runs-dir",
        type=Path,
        default=None,
        help="folder of the seed<S> run folders (default outputs/bench_seeds/<name>)",
    )
    parser.add_argument("--max-ause-ratio", type=float, default=0.8)
    parser.add_argument("--allowed-failures", type=int, default=0, help="seeds that may miss a per-seed criterion")
    parser.add_argument(
        "--threads", type=int, default=None, help="torch threads of the scoring (training: the run's own)"
    )
    parser.add_argument("--check-only", action="store_true", help="only score runs already in --runs-dir")
    parser.add_argument("overrides", nargs="*", help="train.py overrides (after --)")
    args = parser.parse_args()
    info = bc.machine_info()
    print(
        f"machine: {bc.describe_cpu(info)}, {info['cpus_visible']} "
        f"CPUs, torch {info['torch']}, load {info['load_average_start']}"
    )
    runs_dir = args.runs_dir or REPO / "outputs" / "bench_seeds" / args.name
    runs, walls = {}, {}
    for seed in args.seeds:
        folder = runs_dir / f"seed{seed}"
        if not args.check_only:
            run_seed(seed, folder, args.overrides)
        if (folder / WALL_FILE).is_file():
            walls[seed] = json.loads((folder / WALL_FILE).read_text())["wall_s"]
        runs[seed] = score_run(folder, args.split, args.threads)
    print(f"outcome on the {args.split} flights:")
    print(markdown(runs, walls, args.max_ause_ratio))
    results = {
        "split": args.split,
        "overrides": args.overrides,
        "runs_dir": os.fspath(runs_dir),
        "wall_s": walls,
        "runs": {},
    }
    failures, random_or_worse = 0, []
    for seed, run in runs.items():
        checks = criteria(run, args.max_ause_ratio)
        failures += not all(checks.values())
        random_or_worse += [f"seed {seed} AuSE_{m}" for m, r in ause_ratios(run["trained"]).items() if r >= 1.0]
        print(f"seed {seed}: " + "; ".join(f"{k}: {'yes' if v else 'NO'}" for k, v in checks.items()))
        results["runs"][str(seed)] = {**run, "criteria": checks}
    results["spread"] = spread(runs, args.max_ause_ratio)
    ok = failures <= args.allowed_failures and not random_or_worse
    results["seeds_failing"] = failures
    results["ause_at_or_above_random"] = random_or_worse
    results["all_criteria_met"] = ok
    print(f"spread: {json.dumps(results['spread'])}")
    path = bc.write_result(f"training_seeds_{args.name}_{args.split}", results)
    print(
        f"{len(runs) - failures} of {len(runs)} seeds meet every criterion ({args.allowed_failures} may miss); "
        f"AuSE at or above random: {random_or_worse or 'none'}; criteria hold: {ok}; wrote {path}"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
