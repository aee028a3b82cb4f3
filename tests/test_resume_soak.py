"""Soak: a tiny run killed three times (in a training step, in a validation, between a top-k and the
last checkpoint) and resumed with ckpt_path=auto each time ends exactly as the uninterrupted run:
the same weights and optimizer state (bit for bit, 1 thread), best checkpoint and test metrics."""

from __future__ import annotations

import random
from pathlib import Path

import pytest

from m4depthu import result_files
from tests.resume_kill import assert_same, kill_at, run_folder, tiny_train, training_state


def _kills(seed: int = 29, steps: int = 12) -> list[tuple[int, str]]:
    """Three kill moments of a fixed-seed draw: distinct steps, each run gets further than the last."""
    rng = random.Random(seed)
    chosen = sorted(rng.sample(range(1, steps), 3))
    # A validation (every 2 steps) follows even steps only; one kill of each kind where possible.
    kinds = ["validation", "save"]
    return [(step, kinds.pop(rng.randrange(len(kinds))) if step % 2 == 0 and kinds else "train") for step in chosen]


@pytest.mark.slow
def test_a_run_killed_three_times_ends_as_the_uninterrupted_run(tmp_path):
    whole = tiny_train(tmp_path / "a", "whole")
    kills = _kills()
    for number, (step, where) in enumerate(kills):
        assert (
            tiny_train(tmp_path / "b", f"segment{number}", "ckpt_path=auto", callbacks=kill_at(step, where)) is None
        ), (step, where)
        folder = run_folder(tmp_path / "b", f"segment{number}") / "checkpoints"
        if (folder / "last.ckpt").is_file():  # what a kill during its next save would leave: removed on resume
            result_files.temporary_path(folder / "last.ckpt").write_bytes(b"half a checkpoint")
    resumed = tiny_train(tmp_path / "b", "final", "ckpt_path=auto")

    final = run_folder(tmp_path / "b", "final") / "checkpoints" / "last.ckpt"
    assert_same(
        training_state(final), training_state(run_folder(tmp_path / "a", "whole") / "checkpoints" / "last.ckpt")
    )
    assert training_state(final)["global_step"] == 12
    assert Path(resumed.best_checkpoint).name == Path(whole.best_checkpoint).name, kills
    assert resumed.best_score == whole.best_score
    assert resumed.test_metrics == whole.test_metrics and resumed.test_metrics
    assert not list((tmp_path / "b").rglob("*.tmp.ckpt"))
