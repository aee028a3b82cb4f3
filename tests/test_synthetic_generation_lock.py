"""Two runs that start together on an empty cache generate the synthetic set (and its splits) once."""

from __future__ import annotations

import multiprocessing

import pytest

KWARGS = dict(seed=0, resolution=32, trajectories_per_climate=3, duration_s=4.0, climates=("sunny",), workers=1)


def _prepare(root: str, barrier, results) -> None:
    """One run's data preparation, started with the other one (the barrier); reports whether it generated."""
    import logging

    from m4depthu.data.datamodule import prepare_synthetic_midair

    said = []

    class Note(logging.Handler):
        def emit(self, record):
            said.append(record.getMessage())

    logger = logging.getLogger("m4depthu.data.synthetic.generate")
    logger.setLevel(logging.INFO)
    logger.addHandler(Note())
    barrier.wait()
    prepare_synthetic_midair(root, **KWARGS)
    results.put(sum("Generating the synthetic" in line for line in said))


@pytest.mark.slow
def test_two_first_runs_generate_the_set_once(tmp_path):
    from m4depthu.data.synthetic import MARKER_NAME

    root = tmp_path / "cache" / "synthetic"
    ctx = multiprocessing.get_context("spawn")
    barrier, results = ctx.Barrier(2), ctx.Queue()
    runs = [ctx.Process(target=_prepare, args=(str(root), barrier, results)) for _ in range(2)]
    for run in runs:
        run.start()
    for run in runs:
        run.join(120)
    assert [run.exitcode for run in runs] == [0, 0]
    assert sorted(results.get(timeout=5) for _ in runs) == [0, 1]  # one generated, the other found it complete
    assert (root / MARKER_NAME).is_file() and (root / "splits" / "train_data").is_dir()
    assert (tmp_path / "cache" / ".synthetic.lock").is_file()


def test_the_lock_is_reentrant_in_a_process(tmp_path):
    from m4depthu.data.synthetic.generate import generation_lock

    with generation_lock(tmp_path / "synthetic"), generation_lock(tmp_path / "synthetic"):
        pass  # prepare_synthetic_midair holds it around the generator, which takes it too
