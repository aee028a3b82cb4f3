r"""Fine-tuning on a real recording: recipes judged on its validation part, the chosen one read once on its test part.

    python bench/real_recordings.py --recording <TUM-layout folder> --intrinsics FX FY CX CY \\
        --init <checkpoint> --label tum_fr1_rpy \\
        --recipe stride4 "data.frame_stride=4 data.train_offsets=4" --recipe base2 "data.min_baseline=0.02 ..."
    python bench/real_recordings.py ... --test stride4     # after choosing on validation: the test part, once

Every recipe is ``train.py experiment=finetune`` with the recipe's overrides (``test=false``: the
test part is not read while choosing), timed as a whole; its best checkpoint (by validation
AbsRel + AuSE) and the initial checkpoint (zero-shot) are then scored by ``eval.py`` on the
validation part at the recipe's frame spacing, with the AuSE of a random ordering of each model's
own predictions and a constant depth at the part's median. ``--test NAME`` scores the initial and
the fine-tuned checkpoints on the test part, and fits the calibration on the validation part
(``eval.py calibrate=true``), giving the test part's coverage before and after. The recording is
cut ``data.split_fractions`` = [0.7, 0.1, 0.2] (experiment=finetune's data=tum_rgbd default).

Writes ``bench/results/real_recording_<label>--<machine>.json``: per recipe its overrides, the
fine-tuning wall time, the validation metrics (``val``) and, after ``--test``, the test metrics
(``test``). Runs are kept under ``--work`` (a rerun with the same recipe name reuses its run).
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_common  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
KEYS = ("AbsRel", "RMSE_log", "Delta1", "AuSE_AbsRel", "AuSE_RMSE_log", "AuSE_Delta", "num_images")
RANDOM = ("RandomAuSE_AbsRel", "RandomAuSE_RMSE_log", "RandomAuSE_Delta")
CALIBRATION = ("Coverage50", "Coverage90", "MiscalibrationArea", "NLL")


def run(command: list[str], log: Path) -> float:
    """Run ``command`` from the repository root, its output into ``log``; returns its wall time (s)."""
    start = time.perf_counter()
    with log.open("w") as out:
        done = subprocess.run(command, cwd=REPO, stdout=out, stderr=subprocess.STDOUT, check=False)
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"failed ({done.returncode}): {shlex.join(command)}; see {log}")
    return seconds


def data_overrides(args: argparse.Namespace) -> list[str]:
    fx, fy, cx, cy = args.intrinsics
    return [
        f"data.root={args.recording}",
        f"data.intrinsics=[{fx},{fy},{cx},{cy}]",
        f"data.depth_scale={args.depth_scale}",
    ]


def scores(metrics_json: Path, names: dict[str, str]) -> dict:
    """Each method's metrics (the Table I keys, a random ordering's AuSE, calibration) under its name
    (``names``: checkpoint path -> name; a calibrated copy is ``<name>_calibrated``), and the constant."""
    summary = json.loads(metrics_json.read_text())
    out = {}
    for label, method in summary["methods"].items():
        checkpoint = str(Path(method["checkpoint"]).resolve())
        label = names.get(checkpoint) or next(
            (f"{n}_calibrated" for c, n in names.items() if Path(checkpoint).name.startswith(Path(c).stem)), label
        )
        metrics = method["metrics"]
        out[label] = {k: metrics.get(k) for k in (*KEYS, *RANDOM, *CALIBRATION)}
        for key in ("AbsRel", "RMSE_log", "Delta"):
            random = metrics.get(f"RandomAuSE_{key}")
            own = metrics.get(f"AuSE_{key}")
            out[label][f"AuSE_{key}_vs_random"] = own / random if own is not None and random else None
    out["constant"] = summary.get("constant_depth_baseline")
    return out


def evaluate(
    args, recipe: list[str], checkpoints: list[Path], part: str, folder: Path, calibrate: bool = False
) -> dict:
    command = [
        sys.executable,
        "eval.py",
        "data=tum_rgbd",
        *data_overrides(args),
        *[o for o in recipe if o.startswith("data.") and not o.startswith("data.augmentations")],
        f"data.image_size=[{args.height},{args.width}]",
        f"data.test_split={part}",
        f"ckpt_path={checkpoints[0]}",
        "+protocol.random_ause=true",
        "constant_baseline=true",
        "progress=false",
        "num_samples=0",
        f"paths.output_dir={folder}",
        f"calibrate={str(calibrate).lower()}",
        f"cpu_threads={args.threads}",
    ]
    if len(checkpoints) > 1:
        command.append(f"compare_ckpt_path={checkpoints[1]}")
    run(command, folder.with_suffix(".log"))
    names = {str(Path(c).resolve()): n for c, n in zip(checkpoints, ("zero_shot", "fine_tuned"))}
    return scores(folder / "metrics.json", names)


def fine_tune(args, name: str, recipe: list[str]) -> tuple[Path, float]:
    """The recipe's run (reused when its folder holds a finished one): best checkpoint, wall seconds."""
    folder = args.work / name
    done = folder / "done.json"
    if done.is_file():
        record = json.loads(done.read_text())
        return Path(record["best"]), float(record["seconds"])
    command = [
        sys.executable,
        "train.py",
        "experiment=finetune",
        *data_overrides(args),
        f"data.image_size=[{args.height},{args.width}]",
        f"model.init_weights={args.init}",
        *recipe,
        "test=false",
        "calibrate=false",
        "logger=csv",
        f"paths.output_dir={folder}",
        f"paths.log_dir={folder}",
        "trainer.enable_progress_bar=false",
        f"cpu_threads={args.threads}",
        f"hydra.run.dir={folder}",
    ]
    folder.mkdir(parents=True, exist_ok=True)
    seconds = run(command, folder / "train_stdout.log")
    best = [p for p in (folder / "checkpoints").glob("step*.ckpt") if ".calibrated" not in p.name]
    monitor = lambda p: float(p.stem.rsplit("absrel_plus_ause", 1)[1])  # noqa: E731
    chosen = min(best, key=monitor)
    done.write_text(json.dumps({"best": str(chosen), "seconds": seconds}))
    return chosen, seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recording", type=Path, required=True)
    parser.add_argument("--intrinsics", type=float, nargs=4, required=True)
    parser.add_argument("--depth-scale", type=float, default=5000.0)
    parser.add_argument("--init", type=Path, required=True, help="the checkpoint fine-tuning starts from")
    parser.add_argument("--label", required=True, help="the recording's name in the result file")
    parser.add_argument("--recipe", nargs=2, action="append", metavar=("NAME", "OVERRIDES"), default=[])
    parser.add_argument("--test", default=None, help="score this recipe (chosen on validation) on the test part")
    parser.add_argument("--height", type=int, default=128)
    parser.add_argument("--width", type=int, default=192)
    parser.add_argument("--threads", default="2")
    parser.add_argument("--work", type=Path, default=REPO / "outputs" / "bench_real_recordings")
    args = parser.parse_args()
    args.work = args.work / args.label
    machine = bench_common.machine_info()
    print(bench_common.describe_cpu(machine), "load", bench_common.load_average())
    path = bench_common.result_path(f"real_recording_{args.label}", machine)
    previous = bench_common.read_result(path)["results"] if path.is_file() else {}
    recipes = dict(previous.get("recipes", {}))
    for name, text in args.recipe:
        overrides = shlex.split(text)
        best, seconds = fine_tune(args, name, overrides)
        val = evaluate(args, overrides, [args.init, best], "val", args.work / name / "eval_val")
        recipes[name] = {"overrides": overrides, "checkpoint": str(best), "fine_tune_seconds": seconds, "val": val}
        print(name, json.dumps(val, indent=1))
    if args.test is not None:
        recipe = recipes[args.test]
        best = Path(recipe["checkpoint"])
        folder = args.work / args.test / "eval_test"
        recipe["test"] = evaluate(args, recipe["overrides"], [args.init, best], "test", folder, calibrate=True)
        print(args.test, "test", json.dumps(recipe["test"], indent=1))
    payload = {
        "machine": machine,
        "recording": str(args.recording),
        "intrinsics": args.intrinsics,
        "initial_checkpoint": str(args.init),
        "image_size": [args.height, args.width],
        "split_fractions": [0.7, 0.1, 0.2],
        "recipes": recipes,
        "chosen_on_validation": args.test or previous.get("chosen_on_validation"),
    }
    print(bench_common.write_result(f"real_recording_{args.label}", payload))


if __name__ == "__main__":
    main()
