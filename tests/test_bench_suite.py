"""The maintained benches of bench/ (bench/README.md): each runs once at its smallest setting and writes
``<suite>--<machine>.json`` following bench/results/schema.json; the kept result files follow it too.

The smoke runs are subprocesses (as the benches are run: ``python bench/<script>``) writing into a
temporary ``$BENCH_RESULTS_DIR`` with ``BENCH_SMOKE=1`` (a small matmul ceiling); they take minutes
together, hence ``slow``. The checks of the validator, of the kept files and of which scripts are
covered are fast.
"""

from __future__ import annotations

import copy
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from m4depthu.model.checkpoint import save_network
from tests import helpers

REPO = Path(__file__).resolve().parents[1]
BENCH = REPO / "bench"
sys.path.insert(0, str(BENCH))
import bench_common as bc  # noqa: E402

#: The smallest run of every maintained bench: script -> (suite it is given, arguments). ``{ckpt}``
#: is an untrained tiny network's checkpoint, ``{tmp}`` the test's scratch folder.
SMOKE: dict[str, tuple[str, list[str]]] = {
    "bench_inference.py": (
        "smoke_inference",
        ["--sizes", "64x64", "--frames", "1", "--ab", "--profile", "--profile-frames", "1"],
    ),
    "bench_training.py": (
        "smoke_training",
        ["--size", "64x64", "--batches", "1", "--frames", "2", "--iterations", "1", "--warmup", "0"],
    ),
    "bench_training_conv_bound.py": (
        "smoke_training_conv_bound",
        ["--size", "64x64", "--frames", "2", "--rounds", "1"],
    ),
    "bench_deploy_bf16.py": (
        "smoke_deploy_int8",
        ["--precision", "int8", "--sizes", "64x64", "--frames", "1", "--skip-accuracy"],
    ),
    "bench_int8_bound.py": ("smoke_int8_bound", ["--size", "64x64", "--rounds", "1"]),
    "int8_kernel_probe.py": ("smoke_int8_kernel_probe", []),
    "int8_depth_agreement.py": (
        "smoke_int8_depth_agreement",
        [
            "--checkpoint",
            "{ckpt}",
            "--schemes",
            "native",
            "--max-frames",
            "10",
            "--",
            "paths.cache_dir={tmp}/data_cache",
            "data.synthetic.resolution=32",
            "data.synthetic.trajectories_per_climate=5",
            "+data.synthetic.duration_s=2",
        ],
    ),
    "bench_graphed_step.py": (
        "smoke_graphed_step",
        ["--device", "cpu", "--size", "64x64", "--frames", "5", "--rounds", "1"],
    ),
    "bench_under_load.py": (
        "smoke_under_load",
        [
            "--configs",
            "torch_default",
            "--competitors",
            "0",
            "--tasks",
            "stream",
            "--rounds",
            "1",
            "--frames",
            "2",
            "--stream-size",
            "64x64",
        ],
    ),
    "bench_dataloading.py": (
        "smoke_dataloading",
        ["--fake", "--root", "{tmp}/loading", "--resolution", "64", "--size", "64", "--batches", "1", "--workers", "0"],
    ),
    "bench_ause.py": ("smoke_ause", ["--pixels", "20000", "--size", "32"]),
    "bench_synthetic.py": (
        "smoke_synthetic",
        [
            "--skip-frame",
            "--resolution",
            "32",
            "--trajectories-per-climate",
            "1",
            "--duration-s",
            "1",
            "--workers",
            "1",
        ],
    ),
    "training_step_time.py": ("smoke_training_step_time", ["--size", "64x64", "--batch", "1", "--steps", "1"]),
    "keyframe_baseline.py": (
        "smoke_keyframe_baseline",
        [
            "--ckpt",
            "{ckpt}",
            "--baselines",
            "0,1",
            "--trajectories",
            "1",
            "--duration",
            "0.3",
            "--resolution",
            "32",
            "--cache",
            "{tmp}/frames",
        ],
    ),
    "ros_latency.py": (
        "smoke_ros_latency",
        ["--sizes", "64x64", "--predictor-frames", "1", "--latency-frames", "1", "--rate-seconds", "0.3"],
    ),
}
#: training_seeds.py trains for minutes: its smoke run re-reads a fake finished run (--check-only).
SEEDS_SCRIPT = "training_seeds.py"
#: Fine-tuning on a recording: smoke-run on the real sample the tests carry, from a small checkpoint.
RECORDING_SCRIPT = "real_recordings.py"
#: Scripts of bench/ that the smoke runs do not start, and why.
NOT_RUN = {
    "bench_common.py": "the shared helpers: every smoke run goes through them",
    "cpu_suite.sh": "runs the benches above at full size; its commands are checked against the scripts",
    "gpu_check.sh": "needs a GPU",
    "gpu_prepare.sh": "copies packages for gpu_check.sh",
    "ab_trees.sh": "compares two commits through git worktrees",
    "ab_training_step.sh": "compares two commits through git worktrees",
    "ab_synthetic_generation.sh": "compares two commits through git worktrees",
}


def _ros_problem() -> str | None:
    if importlib.util.find_spec("rclpy") is None:
        return "rclpy is not importable"
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return "unshare or ip is missing"
    probe = subprocess.run(
        ["unshare", "-rn", "sh", "-c", "ip link set lo up"], capture_output=True, text=True, check=False
    )
    return None if probe.returncode == 0 else "unshare -rn is not permitted here"


def _run(script: str, args: list[str], results: Path, timeout: int = 900) -> subprocess.CompletedProcess:
    env = {
        **os.environ,
        "BENCH_SMOKE": "1",
        "BENCH_RESULTS_DIR": str(results),
        "PYTHONPATH": os.pathsep.join([str(REPO / "src"), os.environ.get("PYTHONPATH", "")]),
    }
    return subprocess.run(
        [sys.executable, str(BENCH / script), *args],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


def _single_result(results: Path, suite: str, script: str, args: list[str]) -> dict:
    """The one file the run wrote, named after its suite and this machine, valid against the schema."""
    files = sorted(p.name for p in results.iterdir())
    expected = f"{suite}--{bc.machine_slug()}.json"
    assert files == [expected], f"{script} wrote {files}, expected [{expected!r}]"
    result = bc.read_result(results / expected)
    assert result["suite"] == suite and result["command"] == ["python", f"bench/{script}", *args]
    assert result["machine"]["environment"].get("BENCH_SMOKE") == "1"  # marked as a smoke run, not a measurement
    return result


def _valid_result() -> dict:
    return bc.make_result("x_suite", {"value": 1}, bc.machine_info(), ["python", "bench/x.py"])


# --- fast: coverage, the kept files, the validator ---------------------------------------------------


def test_every_script_of_bench_is_smoke_run_or_listed_with_its_reason():
    scripts = {p.name for p in BENCH.iterdir() if p.suffix in (".py", ".sh")}
    covered = set(SMOKE) | {SEEDS_SCRIPT, RECORDING_SCRIPT} | set(NOT_RUN)
    assert scripts == covered, (
        f"not covered: {sorted(scripts - covered)}; listed but absent: {sorted(covered - scripts)}"
    )
    assert not set(SMOKE) & set(NOT_RUN)


def test_the_drivers_run_only_scripts_that_exist_in_bench():
    for driver in ("cpu_suite.sh", "gpu_check.sh", "ab_trees.sh", "ab_training_step.sh", "ab_synthetic_generation.sh"):
        named = set(re.findall(r'\$\{?PY\}?"?\s+(?:bench/)?([A-Za-z0-9_]+\.py)\b', (BENCH / driver).read_text()))
        assert named, driver
        assert all((BENCH / name).is_file() for name in named), (
            driver,
            sorted(n for n in named if not (BENCH / n).is_file()),
        )


def test_every_kept_result_file_follows_the_schema_and_is_named_after_its_suite_and_machine():
    kept = sorted((BENCH / "results").iterdir())
    assert {p.name for p in kept if not p.name.endswith(".json") or "--" not in p.name} == {"schema.json"}
    assert len(kept) > 1
    for path in kept:
        if path.name != "schema.json":
            bc.read_result(path)  # raises naming the file and every error


def test_machine_slug_names_the_cpu_model_its_vector_isa_and_the_cpus():
    slug = bc.machine_slug
    assert (
        slug({"cpu_model": "Intel(R) Xeon(R) Processor", "cpus_visible": 2, "cpu_capability": "AVX512"})
        == "intel-xeon-avx512-2cpu"
    )
    assert (
        slug({"cpu_model": "Intel(R) Core(TM) i7-9750H CPU @ 2.60GHz", "cpus_visible": 12, "cpu_capability": "AVX2"})
        == "intel-core-i7-9750h-avx2-12cpu"
    )
    assert (
        slug({"cpu_model": "AMD Ryzen 7 5800X 8-Core Processor", "cpus_visible": 16})
        == "amd-ryzen-7-5800x-unknown-16cpu"
    )
    # The same model string on a Zen 3 (AVX2) and a Zen 4 (AVX-512) EPYC: two machines, two names.
    assert slug({"cpu_model": "AMD EPYC", "cpus_visible": 2, "cpu_capability": "AVX2"}) == "amd-epyc-avx2-2cpu"
    assert slug({"cpu_model": "AMD EPYC", "cpus_visible": 2, "cpu_capability": "AVX512"}) == "amd-epyc-avx512-2cpu"
    assert re.fullmatch(r"[a-z0-9-]+-[a-z0-9]+-\d+cpu", bc.machine_slug())


def test_results_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv("BENCH_RESULTS_DIR", raising=False)
    assert bc.results_dir() == BENCH / "results"
    monkeypatch.setenv("BENCH_RESULTS_DIR", str(tmp_path))
    assert bc.results_dir() == tmp_path
    assert bc.result_path("a_suite").parent == tmp_path


def test_write_result_puts_the_machine_in_the_envelope_and_the_rest_under_results(monkeypatch, tmp_path):
    monkeypatch.setenv("BENCH_RESULTS_DIR", str(tmp_path))
    machine = bc.machine_info()
    path = bc.write_result("a_suite", {"machine": machine, "speed": [1.5], "load_average_end": [9.0]})
    assert path == tmp_path / f"a_suite--{bc.machine_slug(machine)}.json"
    result = bc.read_result(path)
    assert result["machine"] == json.loads(json.dumps(machine)) and result["results"] == {"speed": [1.5]}
    assert result["schema_version"] == 1 and result["command"][0] == "python"
    with pytest.raises(ValueError, match="suite name 'a--b'"):
        bc.write_result("a--b", {"machine": machine})


@pytest.mark.parametrize(
    "break_it, message",
    [
        (lambda r: r.pop("machine"), "missing key 'machine'"),
        (lambda r: r["machine"].pop("cpu_flags"), r"\$.machine: missing key 'cpu_flags'"),
        (lambda r: r.update(schema_version=2), r"\$.schema_version: expected 1"),
        (lambda r: r.update(suite="a--b"), r"\$.suite: 'a--b' does not match"),
        (lambda r: r.update(created="2026-12-22 06:30 UTC"), r"\$.created: .* does not match"),
        (lambda r: r["machine"].update(cpus_visible="2"), r"\$.machine.cpus_visible: expected integer"),
        (lambda r: r["machine"].update(cpus_visible=True), r"\$.machine.cpus_visible: expected integer"),
        (lambda r: r.update(command=["python", 3]), r"\$.command\[1\]: expected string"),
        (lambda r: r.update(command=None), "null only in a file converted"),
        (lambda r: r.update(results=[1, 2]), r"\$.results: expected object"),
        (lambda r: r.update(extra=1), "unexpected key 'extra'"),
        (lambda r: r["machine"].update(environment={"X": 1}), r"\$.machine.environment.X: expected string"),
    ],
)
def test_the_validator_names_what_breaks_the_schema(break_it, message):
    result = _valid_result()
    assert bc.validate_result(result) == []
    broken = copy.deepcopy(result)
    break_it(broken)
    errors = bc.validate_result(broken)
    assert any(re.search(message, e) for e in errors), errors


def test_the_validator_checks_the_file_name_and_accepts_converted_files(tmp_path):
    result = _valid_result()
    good = tmp_path / f"x_suite--{bc.machine_slug(result['machine'])}.json"
    assert bc.validate_result(result, good) == []
    assert "its suite and machine give" in bc.validate_result(result, tmp_path / "x_suite.json")[0]
    converted = {**result, "command": None, "converted_from": "x_suite.json"}
    converted["machine"] = {**result["machine"], "cpu_flags": None}
    assert bc.validate_result(converted, good) == []
    good.write_text(json.dumps({**result, "suite": "other"}))
    with pytest.raises(ValueError, match=re.escape(str(good))):
        bc.read_result(good)


# --- slow: every maintained bench, once ---------------------------------------------------------------


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("ckpt") / "tiny.ckpt"
    save_network(helpers.tiny_net(4), path, extra={"input_size": [32, 32]})
    return path


@pytest.mark.slow
@pytest.mark.parametrize("script", sorted(SMOKE))
def test_a_maintained_bench_runs_once_and_writes_a_valid_result(script, checkpoint, tmp_path):
    if script == "ros_latency.py" and (problem := _ros_problem()):
        pytest.skip(problem)
    suite, template = SMOKE[script]
    args = [a.format(ckpt=checkpoint, tmp=tmp_path) for a in template]
    args = (
        [*args[: args.index("--")], "--name", suite, *args[args.index("--") :]]
        if "--" in args
        else [*args, "--name", suite]
    )
    results = tmp_path / "results"
    run = _run(script, args, results)
    assert run.returncode == 0, f"{script} failed ({run.returncode}):\n{run.stdout[-2000:]}\n{run.stderr[-3000:]}"
    assert "machine" in run.stdout.lower() or "cpu" in run.stdout.lower()  # the machine is printed first
    result = _single_result(results, suite, script, args)
    assert result["results"], script


def _fake_run(folder: Path, trained: dict[str, float], split: str = "val") -> None:
    """A finished run folder whose scores on ``split`` are already kept (what --check-only reads)."""
    untrained = {
        "AbsRel": 0.5,
        "AuSE_AbsRel": 0.2,
        "RMSE_log": 0.6,
        "AuSE_RMSE_log": 0.25,
        "Delta1": 0.4,
        "AuSE_Delta": 0.3,
        "RandomAuSE_AbsRel": 0.5,
        "RandomAuSE_RMSE_log": 0.5,
        "RandomAuSE_Delta": 0.5,
    }
    folder.mkdir(parents=True)
    (folder / f"finished_{split}.json").write_text(
        json.dumps(
            {
                "trained": {**untrained, **trained},
                "untrained": untrained,
                "checkpoint": str(folder / "step0000800-x.ckpt"),
            }
        )
    )


GOOD = {"AbsRel": 0.3, "RMSE_log": 0.4, "Delta1": 0.6, "AuSE_AbsRel": 0.1, "AuSE_RMSE_log": 0.2, "AuSE_Delta": 0.3}


@pytest.mark.slow
def test_training_seeds_check_only_scores_finished_runs_against_the_criteria(tmp_path):
    runs = tmp_path / "runs"
    _fake_run(runs / "seed7", GOOD)
    _fake_run(runs / "seed8", {**GOOD, "AbsRel": 0.7})  # worse than its untrained network on AbsRel
    _fake_run(runs / "seed9", {**GOOD, "AuSE_Delta": 0.5})  # AuSE_Delta as large as a random ordering's
    _fake_run(runs / "seed10", {**GOOD, "AuSE_Delta": 0.45}, split="test")  # 0.9x: misses the 0.8x criterion

    def scored(seeds: list[str], *extra: str) -> tuple[int, dict]:
        args = ["--seeds", *seeds, "--name", "t", "--check-only", "--runs-dir", str(runs), *extra]
        out = tmp_path / "results" / "_".join(seeds + list(extra)).replace("-", "")
        run = _run(SEEDS_SCRIPT, args, out)
        split = extra[extra.index("--split") + 1] if "--split" in extra else "val"
        return run.returncode, _single_result(out, f"training_seeds_t_{split}", SEEDS_SCRIPT, args)["results"]

    code, result = scored(["7"])
    assert code == 0 and result["all_criteria_met"] and result["runs"]["7"]["trained"]["AbsRel"] == 0.3
    assert result["spread"]["seeds_meeting_every_criterion"] == 1 and result["split"] == "val"
    code, result = scored(["7", "8"])  # one seed misses a criterion: the exit code says so, the file is written
    assert code == 1 and not result["all_criteria_met"] and result["seeds_failing"] == 1
    assert result["spread"]["seeds_meeting"]["beats untrained on AbsRel"] == 1
    assert result["spread"]["AbsRel"] == {"median": 0.5, "worst": 0.7, "min": 0.3, "max": 0.7}
    code, result = scored(["7", "8"], "--allowed-failures", "1")
    assert code == 0 and result["all_criteria_met"]
    code, result = scored(["7", "9"], "--allowed-failures", "1")  # a random-level AuSE fails the run, allowance or not
    assert code == 1 and result["ause_at_or_above_random"] == ["seed 9 AuSE_Delta"]
    # A collapsed run: no pixel within δ<1.25, so its AuSE and a random ordering's are both 0: no better than random.
    _fake_run(runs / "seed11", {**GOOD, "Delta1": 0.0, "AuSE_Delta": 0.0, "RandomAuSE_Delta": 0.0})
    code, result = scored(["7", "11"], "--allowed-failures", "1")
    assert code == 1 and result["ause_at_or_above_random"] == ["seed 11 AuSE_Delta"]
    code, result = scored(["10"], "--split", "test")  # the test flights' scores are kept apart from validation's
    assert (
        code == 1 and result["split"] == "test" and result["spread"]["AuSE_Delta_ratio"]["worst"] == pytest.approx(0.9)
    )


@pytest.mark.slow
def test_the_recording_bench_fine_tunes_judges_on_validation_and_reads_test_once(tmp_path):
    from m4depthu.model.checkpoint import save_network
    from m4depthu.model.network import M4DepthU
    from tests.data.recordings import SAMPLE, SAMPLE_INTRINSICS

    save_network(M4DepthU(), tmp_path / "start.ckpt")
    results = tmp_path / "results"
    args = [
        "--recording", str(SAMPLE), "--intrinsics", *map(str, SAMPLE_INTRINSICS),
        "--init", str(tmp_path / "start.ckpt"),
        "--label", "sample", "--height", "64", "--width", "64", "--threads", "1", "--work", str(tmp_path / "work"),
        "--recipe", "tiny", "trainer.max_steps=2 trainer.val_check_interval=1 data.min_baseline=0 data.train_offsets=1",
        "--test", "tiny",
    ]  # fmt: skip
    done = _run(RECORDING_SCRIPT, args, results)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    recipe = _single_result(results, "real_recording_sample", RECORDING_SCRIPT, args)["results"]["recipes"]["tiny"]
    assert recipe["fine_tune_seconds"] > 0 and set(recipe["val"]) == {"zero_shot", "fine_tuned", "constant"}
    assert {"zero_shot_calibrated", "fine_tuned_calibrated"} <= set(recipe["test"])
    assert recipe["val"]["constant"]["num_images"] == 3  # the 4 validation frames, the first unscored
