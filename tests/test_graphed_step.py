"""GraphedStep's static buffers on the CPU (eager): the same outputs and states as plain ``step``,
try-without-commit, foreign states and resolution changes. The CUDA-graph replay itself needs a GPU
(bench/gpu_check.sh compares it with the eager step there)."""

from __future__ import annotations

import pytest
import torch

from m4depthu.model.graphed_step import GraphedStep
from tests.helpers import tiny_net


def frames(n: int, size: int = 64, seed: int = 0) -> list[tuple[torch.Tensor, ...]]:
    g = torch.Generator().manual_seed(seed)
    out = []
    for _ in range(n):
        image = torch.rand(1, 3, size, size, generator=g)
        rotation = torch.nn.functional.normalize(
            torch.tensor([[1.0, 0.0, 0.0, 0.0]]) + 0.02 * torch.randn(1, 4, generator=g), dim=1
        )
        translation = torch.tensor([[0.05, -0.02, 0.6]]) + 0.05 * torch.randn(1, 3, generator=g)
        focal = torch.tensor([[size / 2, size / 2]])
        principal = torch.tensor([[size / 2, size / 2]])
        out.append((image, rotation, translation, focal, principal))
    return out


def assert_same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=key)


@torch.inference_mode()
def test_equals_plain_step_along_a_stream_with_a_reset():
    net = tiny_net()
    graphed = GraphedStep(net)
    state_plain = state_graphed = None
    pointers = set()
    for t, frame in enumerate(frames(7)):
        new_traj = t in (0, 4)
        plain, state_plain = net.step(*frame, new_traj, None if new_traj else state_plain)
        got, state_graphed = graphed(*frame, new_traj, None if new_traj else state_graphed)
        assert_same(plain, got)
        for level_plain, level_graphed in zip(state_plain, state_graphed):
            for x, y in zip(level_plain, level_graphed):
                torch.testing.assert_close(x, y, rtol=0, atol=0)
        pointers.add(state_graphed[0].features.data_ptr())
    assert len(pointers) == 2 and not graphed.graphed  # two static state buffers, no graph on the CPU


@torch.inference_mode()
def test_a_frame_that_is_not_committed_leaves_the_state_it_read():
    net = tiny_net()
    graphed = GraphedStep(net)
    sequence = frames(4)
    _, s0 = net.step(*sequence[0], True, None)
    _, g0 = graphed(*sequence[0], True, None)
    _, s1 = net.step(*sequence[1], False, s0)
    _, g1 = graphed(*sequence[1], False, g0)
    # Frame 2 tried from g1 and dropped, then frame 3 from g1 again (the Predictor's try_step).
    graphed(*sequence[2], False, g1)
    plain, _ = net.step(*sequence[3], False, s1)
    got, _ = graphed(*sequence[3], False, g1)
    assert_same(plain, got)


@torch.inference_mode()
def test_a_state_it_did_not_write_is_copied_in():
    net = tiny_net()
    graphed = GraphedStep(net)
    sequence = frames(3)
    _, s0 = net.step(*sequence[0], True, None)
    graphed(*sequence[1], True, None)
    plain, _ = net.step(*sequence[2], False, s0)
    got, _ = graphed(*sequence[2], False, s0)
    assert_same(plain, got)
    assert all(x.data_ptr() != y.data_ptr() for x, y in zip(s0[0], graphed._states[0][0]))  # s0 not aliased


@torch.inference_mode()
def test_resolution_change_reallocates():
    net = tiny_net()
    graphed = GraphedStep(net)
    for size in (64, 128, 64):
        sequence = frames(3, size=size, seed=size)
        state_plain = state_graphed = None
        for t, frame in enumerate(sequence):
            plain, state_plain = net.step(*frame, t == 0, state_plain)
            got, state_graphed = graphed(*frame, t == 0, state_graphed)
            assert_same(plain, got)
            assert got["depth"].shape[-1] == size


def test_refusals():
    net = tiny_net()
    frame = frames(1)[0]
    with pytest.raises(ValueError, match="new_traj=True"):
        GraphedStep(net)(*frame, False, None)
    with pytest.raises(ValueError, match="CUDA"):
        strict = GraphedStep(net, use_graphs=True)
        _, state = strict(*frame, True, None)
        strict(*frame, False, state)
