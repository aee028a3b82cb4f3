"""``OnnxStreamer``: drive an exported streaming step with onnxruntime, keeping the state."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from m4depthu.inference.onnx_interface import MOTION_INPUT_NAMES, OUTPUT_NAMES, _initial_values, state_names
from m4depthu.model.stream import FRAME_KEYS, says_new_trajectory


class OnnxStreamer:
    """Minimal onnxruntime driver of an exported step that keeps the state (CPU by default).

    ``step_frame(frame)`` follows ``m4depthu.model.stream``'s contract (the frame's ``new_traj`` or
    a missing state starts a trajectory), as ``DepthStream.step`` does for the PyTorch network.
    """

    def __init__(self, path: str | Path, providers: list[str] | None = None) -> None:
        import onnxruntime

        self.session = onnxruntime.InferenceSession(str(path), providers=providers or ["CPUExecutionProvider"])
        meta = self.session.get_modelmeta().custom_metadata_map
        self.levels = int(meta["levels"])
        self.height, self.width = int(meta["height"]), int(meta["width"])
        self._shapes = {i.name: i.shape for i in self.session.get_inputs()}
        self.reset()

    def reset(self) -> None:
        self._state: list[np.ndarray] | None = None

    def step(self, image, rotation, translation, focal, principal) -> dict[str, np.ndarray]:
        """One frame (numpy float32, batch 1, as the graph inputs); starts a trajectory after
        ``reset()``. Returns the ``OUTPUT_NAMES`` maps (1, 1, H, W)."""
        first = self._state is None
        names = state_names(self.levels)
        state = self._state or _initial_values(names, [self._shapes[n] for n in names])
        feed = dict(zip(MOTION_INPUT_NAMES, (image, rotation, translation, focal, principal, np.array([first]))))
        feed.update(zip(names, state))
        feed = {k: np.asarray(v, dtype=bool if k == "new_traj" else np.float32) for k, v in feed.items()}
        results = self.session.run(None, feed)
        self._state = results[len(OUTPUT_NAMES) :]
        return dict(zip(OUTPUT_NAMES, results[: len(OUTPUT_NAMES)]))

    def step_frame(self, frame: Mapping[str, Any]) -> tuple[dict[str, np.ndarray], bool]:
        """One frame as a mapping (tensors or arrays, batch 1): ``(outputs, new_traj)``."""
        if says_new_trajectory(frame):
            self.reset()
        new_traj = self._state is None
        as_numpy = lambda x: x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)  # noqa: E731
        return self.step(*(as_numpy(frame[k]) for k in FRAME_KEYS)), new_traj
