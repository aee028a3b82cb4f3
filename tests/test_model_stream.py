"""DepthStream: the one implementation of the streaming rule (state kept, reset on new_traj)."""

import torch

from m4depthu.model import M4DepthU
from m4depthu.model.stream import DepthStream, frame_at


def _batch(frames: int, new_traj: list[bool]) -> dict:
    torch.manual_seed(0)
    return {
        "image": torch.rand(1, frames, 3, 32, 32),
        "rotation": torch.tensor([[1.0, 0, 0, 0]]).repeat(1, frames, 1).view(1, frames, 4),
        "translation": torch.tensor([0.0, 0.0, 0.4]).repeat(1, frames, 1).view(1, frames, 3),
        "focal": torch.tensor([[20.0, 20.0]]),
        "principal": torch.tensor([[16.0, 16.0]]),
        "new_traj": torch.tensor([new_traj]),
    }


@torch.no_grad()
def test_stream_equals_explicit_steps_and_resets_where_told():
    torch.manual_seed(1)
    net = M4DepthU(levels=3, encoder_channels=(8, 8, 16)).eval()
    batch = _batch(5, [False, False, True, False, False])  # frame 0 starts one untold (no state)
    stream = DepthStream(net)
    got = [(t, out["depth"], new) for t, out, new in stream.frames(batch)]
    assert [new for _, _, new in got] == [True, False, True, False, False]
    state = None
    for t, depth, new in got:
        f = frame_at(batch, t)
        expected, state = net.step(f["image"], f["rotation"], f["translation"], f["focal"], f["principal"], new, state)
        torch.testing.assert_close(depth, expected["depth"], rtol=0, atol=0)
    assert stream.state is not None
    stream.reset()
    assert stream.starts_trajectory(frame_at(batch, 1))


@torch.no_grad()
def test_try_step_keeps_the_state_until_committed():
    torch.manual_seed(1)
    net = M4DepthU(levels=3, encoder_channels=(8, 8, 16)).eval()
    batch = _batch(3, [True, False, False])
    stream = DepthStream(net)
    stream.step(frame_at(batch, 0))
    before = stream.state
    out, new, state = stream.try_step(frame_at(batch, 1))
    assert not new and stream.state is before  # not kept yet
    stream.commit(state)
    assert stream.state is state
    torch.testing.assert_close(stream.evaluated_uncertainty(out), out["rel_uncertainty_depth"])
