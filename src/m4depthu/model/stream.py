"""Streaming a network frame by frame: the one place that keeps and resets the temporal state.

The contract, written once. A **frame** is a mapping with

* ``image`` (B, 3, H, W) RGB in [0, 1], ``rotation`` (B, 4) quaternion (w, x, y, z) current ->
  previous camera, ``translation`` (B, 3) metres (current camera centre in the previous camera
  frame), ``focal`` and ``principal`` (B, 2) pixels of this image size;
* ``new_traj``: True (a bool, or a (B,) / (B, 1) tensor whose first entry is read) on the first
  frame of a trajectory.

The data pipeline's batches of sequences (``image`` (B, T, 3, H, W), ``new_traj`` (B, T), ...)
give their frames with :func:`frame_at`. The rule: **a frame starts a trajectory if it says so or
if the stream has no state** (after construction or ``reset()``); a trajectory's first frame
ignores its motion and yields the constant 1000 m prior, which is no estimate.

``DepthStream`` serves training's validation and test, eval.py, the Predictor, the benches and
the tests; ``m4depthu.inference.onnx_export.OnnxStreamer`` follows the same contract for an
exported graph.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Mapping
from typing import TYPE_CHECKING, Any

import torch

from m4depthu.model.network import M4DepthU, StreamingState

if TYPE_CHECKING:
    from m4depthu.cpu_threads import ThreadGovernor

FRAME_KEYS: tuple[str, ...] = ("image", "rotation", "translation", "focal", "principal")


def frame_at(batch: Mapping[str, Any], t: int, device: torch.device | str | None = None) -> dict[str, Any]:
    """Frame ``t`` of a batch of sequences (B, T, ...), optionally moved to ``device``.

    ``focal`` / ``principal`` are per sequence (B, 2); ``new_traj`` is (B, T).
    """
    move = (lambda x: x.to(device, non_blocking=True)) if device is not None else (lambda x: x)  # noqa: E731
    frame = {
        "image": move(batch["image"][:, t]),
        "rotation": move(batch["rotation"][:, t]),
        "translation": move(batch["translation"][:, t]),
        "focal": move(batch["focal"]),
        "principal": move(batch["principal"]),
        "new_traj": bool(batch["new_traj"][0, t]),
    }
    return frame


def says_new_trajectory(frame: Mapping[str, Any]) -> bool:
    """The frame's own ``new_traj`` flag (False when absent)."""
    flag = frame.get("new_traj", False)
    if isinstance(flag, torch.Tensor):
        return bool(flag.reshape(-1)[0])
    return bool(flag)


class DepthStream:
    """An ``M4DepthU`` streamed frame by frame (see the module docstring for the contract).

    Example::

        stream = DepthStream(net)
        for batch in loader:                          # B = 1, T frames per batch
            for t, outputs, new_traj in stream.frames(batch):
                use(outputs["depth"], stream.evaluated_uncertainty(outputs))
    """

    def __init__(self, net: M4DepthU, governor: ThreadGovernor | None = None) -> None:
        """``governor``: a CPU thread governor (``m4depthu.cpu_threads``) told the time of every
        continuation frame."""
        self.net = net
        self.state: StreamingState | None = None
        self.governor = governor

    def reset(self) -> None:
        """Forget the trajectory: the next frame starts a new one."""
        self.state = None

    def starts_trajectory(self, frame: Mapping[str, Any]) -> bool:
        return self.state is None or says_new_trajectory(frame)

    def try_step(self, frame: Mapping[str, Any]) -> tuple[dict[str, torch.Tensor], bool, StreamingState]:
        """Run the frame without keeping its state: ``(outputs, new_traj, state)``; keep the state
        with :meth:`commit` (callers that drop unusable frames, e.g. the Predictor)."""
        new_traj = self.starts_trajectory(frame)
        started = time.perf_counter()
        outputs, state = self.net.step(*(frame[k] for k in FRAME_KEYS), new_traj, None if new_traj else self.state)
        if self.governor is not None and not new_traj:  # a trajectory's first frame is another kind of work
            self.governor.observe(time.perf_counter() - started)
        return outputs, new_traj, state

    def commit(self, state: StreamingState) -> None:
        self.state = state

    def step(self, frame: Mapping[str, Any]) -> tuple[dict[str, torch.Tensor], bool]:
        """Run one frame and keep its state: ``(outputs, new_traj)``; outputs are the network's
        full-resolution maps (B, 1, H, W) (``M4DepthU.full_resolution_outputs``)."""
        outputs, new_traj, state = self.try_step(frame)
        self.state = state
        return outputs, new_traj

    def frames(
        self, batch: Mapping[str, Any], device: torch.device | str | None = None
    ) -> Iterator[tuple[int, dict[str, torch.Tensor], bool]]:
        """Stream the T frames of a batch of sequences in order: ``(t, outputs, new_traj)``."""
        for t in range(batch["image"].shape[1]):
            outputs, new_traj = self.step(frame_at(batch, t, device))
            yield t, outputs, new_traj

    def evaluated_uncertainty(self, outputs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """The uncertainty evaluated with depth (Δz or σ_z, by the network's mode)."""
        return self.net.prediction_uncertainty(outputs)
