"""``M4DepthU.step`` with static input and state buffers, replayed from CUDA graphs where possible.

Why: at batch 1 the coarse levels are launch-bound on a GPU (hundreds of small kernels per frame).
A CUDA graph replays a captured frame with one launch, but only on fixed memory: the inputs are
copied into static buffers and the state lives in static buffers too.

The state is double-buffered so that the streaming contract (``m4depthu.model.stream``), including
``try_step`` without ``commit``, holds: buffers A and B, one graph reading A and writing B and one
reading B and writing A. Passing the state returned last time (B) replays B→A; passing the one
before (A: the last frame was not committed) replays A→B again, A untouched; any other state is
copied into A first. A trajectory's first frame runs eagerly (no state to read) and its state is
copied into A.

What the caller gets is a view of the static buffers: **outputs and state are valid until the next
call of the other direction**; ``clone()`` what must be kept longer (DepthStream's use keeps only
the last state, which is safe).

Without CUDA (or with ``use_graphs=False``, or when a capture fails) the same buffer logic runs
eagerly, which is how the CPU tests check it against plain ``step``.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import torch

from m4depthu.model.network import LevelState, M4DepthU, StreamingState

log = logging.getLogger(__name__)

INPUT_NAMES = ("image", "rotation", "translation", "focal", "principal")


def _same_storage(a: StreamingState, b: StreamingState) -> bool:
    return len(a) == len(b) and all(
        x.data_ptr() == y.data_ptr() and x.shape == y.shape for sa, sb in zip(a, b) for x, y in zip(sa, sb)
    )


def _same_storage_shapes(a: StreamingState, b: StreamingState) -> bool:
    return len(a) == len(b) and all(
        x.shape == y.shape and x.dtype == y.dtype for sa, sb in zip(a, b) for x, y in zip(sa, sb)
    )


def _clone_state(state: StreamingState) -> StreamingState:
    return tuple(LevelState(*(t.clone() for t in level)) for level in state)


def _copy_state(target: StreamingState, source: StreamingState) -> None:
    for lt, ls in zip(target, source):
        for t, s in zip(lt, ls):
            t.copy_(s)


class GraphedStep:
    """Callable like ``net.step(image, rotation, translation, focal, principal, new_traj, state)``.

    Args:
        net: the network (eval mode; it is not modified).
        use_graphs: None = capture CUDA graphs when the inputs are on a CUDA device; False = never
            (static buffers, eager execution); True = require them (a failed capture raises).
        warmup: eager runs on a side stream before each capture (cuDNN/cuBLAS choose their kernels).

    Attributes:
        graphed: whether the steady-state frames replay CUDA graphs.
    """

    def __init__(self, net: M4DepthU, use_graphs: bool | None = None, warmup: int = 3) -> None:
        self.net = net
        self.use_graphs = use_graphs
        self.warmup = warmup
        self.graphed = False
        self._inputs: dict[str, torch.Tensor] | None = None
        self._states: list[StreamingState] = []  # [A, B]
        self._outputs: list[dict[str, torch.Tensor] | None] = [None, None]  # written by A→B, B→A
        self._graphs: list[torch.cuda.CUDAGraph | None] = [None, None]

    # ------------------------------------------------------------------ buffers
    def _shapes_match(self, tensors: Sequence[torch.Tensor]) -> bool:
        assert self._inputs is not None
        return all(
            self._inputs[n].shape == t.shape and self._inputs[n].dtype == t.dtype and self._inputs[n].device == t.device
            for n, t in zip(INPUT_NAMES, tensors)
        )

    def _allocate(self, tensors: Sequence[torch.Tensor], state: StreamingState) -> None:
        self._inputs = {n: t.detach().clone() for n, t in zip(INPUT_NAMES, tensors)}
        self._states = [_clone_state(state), _clone_state(state)]
        self._outputs = [None, None]
        self._graphs = [None, None]
        self.graphed = False

    def _run(self, source: int) -> tuple[dict[str, torch.Tensor], StreamingState]:
        assert self._inputs is not None
        return self.net.step(*(self._inputs[n] for n in INPUT_NAMES), False, self._states[source])

    def _eager(self, source: int) -> dict[str, torch.Tensor]:
        outputs, state = self._run(source)
        _copy_state(self._states[1 - source], state)
        return outputs

    def _capture(self, source: int) -> None:
        """Capture the graph source→other (its outputs are static tensors owned by the graph)."""
        stream = torch.cuda.Stream()
        stream.wait_stream(torch.cuda.current_stream())
        with torch.cuda.stream(stream):
            for _ in range(self.warmup):
                self._run(source)
        torch.cuda.current_stream().wait_stream(stream)
        graph = torch.cuda.CUDAGraph()
        with torch.cuda.graph(graph):
            outputs, state = self._run(source)
            _copy_state(self._states[1 - source], state)
        self._graphs[source], self._outputs[source] = graph, outputs

    def _wants_graphs(self) -> bool:
        assert self._inputs is not None
        on_cuda = self._inputs["image"].is_cuda
        if self.use_graphs and not on_cuda:
            raise ValueError("GraphedStep(use_graphs=True) needs inputs on a CUDA device")
        return bool(on_cuda and self.use_graphs is not False)

    def _replay(self, source: int) -> dict[str, torch.Tensor]:
        if self._graphs[source] is None and self._wants_graphs():
            # Warm-up and capture read the buffers but write no state (a capture records, it does
            # not execute): the replay below computes this frame.
            try:
                self._capture(source)
                self.graphed = True
            except Exception as error:  # noqa: BLE001 - any capture failure falls back to eager
                if self.use_graphs:
                    raise
                log.warning("CUDA graph capture failed (%s); streaming eagerly with static buffers", error)
                self.use_graphs = False
                self._graphs = [None, None]
                self.graphed = False
        graph = self._graphs[source]
        if graph is None:
            return self._eager(source)
        graph.replay()
        outputs = self._outputs[source]
        assert outputs is not None
        return outputs

    # ------------------------------------------------------------------ the step
    @torch.inference_mode()
    def __call__(
        self,
        image: torch.Tensor,
        rotation: torch.Tensor,
        translation: torch.Tensor,
        focal: torch.Tensor,
        principal: torch.Tensor,
        new_traj: bool,
        state: StreamingState | None,
    ) -> tuple[dict[str, torch.Tensor], StreamingState]:
        tensors = (image, rotation, translation, focal, principal)
        if new_traj or state is None:
            if state is None and not new_traj:
                raise ValueError("step() without a state must start a trajectory (new_traj=True)")
            outputs, first = self.net.step(*tensors, True, None)
            if (
                self._inputs is None
                or not self._shapes_match(tensors)
                or not _same_storage_shapes(self._states[0], first)
            ):
                self._allocate(tensors, first)
            _copy_state(self._states[0], first)
            return outputs, self._states[0]
        if self._inputs is None or not self._shapes_match(tensors):
            self._allocate(tensors, state)
        if _same_storage(state, self._states[1]):
            source = 1
        elif _same_storage(state, self._states[0]):
            source = 0
        else:  # a state this object did not write
            _copy_state(self._states[0], state)
            source = 0
        for name, tensor in zip(INPUT_NAMES, tensors):
            self._inputs[name].copy_(tensor)
        outputs = self._replay(source)
        return outputs, self._states[1 - source]
