"""Test protocol of the reference (evaluation.md §1 and §4), fed frame after frame.

The protocol owns the metric objects and decides, for each streamed frame, what it feeds them:

* every frame (dense sets and KITTI): valid = (gt > min_depth) & (gt < max_depth),
  g = clip(gt, min_depth, max_depth), e = clip(est, min_depth, max_depth);
* **dense** sets (Mid-Air, TartanAir: sources with ``depth_is_sparse = False``): frames with
  ``new_traj`` are skipped; the others update the Eigen metrics with (e, g·valid) at full
  resolution, and only when ``i % ause_stride == 0`` the pooled AuSE with g, e, u, valid resized
  to half resolution with nearest-exact (odd rows/columns);
* **sparse** sets (KITTI, ``kitti_like``: sources with ``depth_is_sparse = True``): only frames
  with ``(i + 1) % kitti_stride == 0`` (KITTI: the 4th frame of each 4-frame sequence) update
  both the Eigen metrics and the AuSE, at full resolution; ``new_traj`` is not consulted.

Which rules apply is the dataset's frame source's to say (:class:`EvaluationRules`, read from the
class attributes of :class:`~m4depthu.data.base.FrameSource`): :meth:`EvaluationProtocol.for_source`.
:meth:`EvaluationProtocol.from_dataset_name` (sparse iff the name contains "kitti") is the
reference's rule, kept for explicit overrides (eval.py ``dataset_name``) and older callers.

``i`` is the 0-based running index of *all* frames fed since the last :meth:`reset` (skipped
frames included), so the AuSE subset depends on the file order, as in the reference. Under
DDP each process counts its own frames (each rank streams its own shard).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, NamedTuple, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from m4depthu.metrics.calibration import CalibrationMetrics
from m4depthu.metrics.depth import EIGEN_METRIC_NAMES, EigenDepthMetrics, eigen_per_image
from m4depthu.metrics.robustmvd import RobustMVDAuSE, RobustMVDMetrics
from m4depthu.metrics.sparsification import SparsificationAuSE

if TYPE_CHECKING:
    from m4depthu.data.base import FrameSource

Masking = Literal["eval", "validation"]
#: The output maps the calibration metrics read.
CALIBRATION_INPUT_KEYS = ("depth", "uncertainty_depth", "rel_uncertainty_depth", "rel_uncertainty_para")


@dataclass(frozen=True)
class EvaluationRules:
    """The protocol options a dataset decides, as its frame source declares them.

    Attributes:
        sparse: the sparse rules (``kitti_like``): ``FrameSource.depth_is_sparse``.
        scored_frame_stride: sparse rules: frames with ``(i + 1) % stride == 0`` are scored
            (``kitti_stride``): ``FrameSource.scored_frame_stride``; None = the protocol's default.
        max_depth, min_depth: the depth cap and floor in metres (``FrameSource.max_eval_depth``,
            ``min_eval_depth``); None = the protocol's defaults (80 m, 1e-3 m).
        ause_frame_stride: dense rules: every N-th frame feeds the AuSE (``ause_stride``):
            ``FrameSource.ause_frame_stride``; None = the protocol's default (4, the paper's).
    """

    sparse: bool = False
    scored_frame_stride: int | None = None
    max_depth: float | None = None
    min_depth: float | None = None
    ause_frame_stride: int | None = None

    @classmethod
    def of_source(cls, source: str | type[FrameSource] | FrameSource) -> EvaluationRules:
        """The rules of a registered dataset kind, a FrameSource class or an instance (its class attributes).

        Raises:
            UnknownDatasetKind: ``source`` is a string no source registered (naming the registered kinds).
            ValueError: a rule attribute out of range (naming the class and attribute).
        """
        from m4depthu.data.base import FrameSource
        from m4depthu.data.registry import get_source

        source_cls = (
            get_source(source) if isinstance(source, str) else (source if isinstance(source, type) else type(source))
        )
        if not issubclass(source_cls, FrameSource):
            raise TypeError(f"EvaluationRules.of_source: {source!r} is neither a dataset kind nor a FrameSource")
        name = f"{source_cls.__module__}.{source_cls.__qualname__}"
        stride, top, bottom = source_cls.scored_frame_stride, source_cls.max_eval_depth, source_cls.min_eval_depth
        if isinstance(stride, bool) or not isinstance(stride, int) or stride < 1:
            raise ValueError(f"{name}.scored_frame_stride={stride!r}: expected an integer >= 1")
        if not 0 <= bottom < top:
            raise ValueError(f"{name}: need 0 <= min_eval_depth < max_eval_depth, got {bottom!r}, {top!r}")
        ause = source_cls.ause_frame_stride
        if ause is not None and (isinstance(ause, bool) or not isinstance(ause, int) or ause < 1):
            raise ValueError(f"{name}.ause_frame_stride={ause!r}: expected an integer >= 1 or None")
        return cls(
            sparse=bool(source_cls.depth_is_sparse),
            scored_frame_stride=stride if source_cls.depth_is_sparse else None,
            max_depth=float(top),
            min_depth=float(bottom),
            ause_frame_stride=None if source_cls.depth_is_sparse else ause,
        )

    @classmethod
    def from_dataset_name(cls, name: str) -> EvaluationRules:
        """The reference's rule: sparse (KITTI) iff ``name`` contains "kitti" (case-insensitive)."""
        return cls(sparse="kitti" in name.lower())

    def protocol_kwargs(self) -> dict[str, Any]:
        """:class:`EvaluationProtocol` keyword arguments of these rules (unset ones left to its defaults)."""
        kwargs: dict[str, Any] = {"kitti_like": self.sparse}
        for key, value in (
            ("kitti_stride", self.scored_frame_stride),
            ("max_depth", self.max_depth),
            ("min_depth", self.min_depth),
            ("ause_stride", self.ause_frame_stride),
        ):
            if value is not None:
                kwargs[key] = value
        return kwargs


class _MaskedFrame(NamedTuple):
    """One scored frame, (1, 1, H, W) each: raw estimate and ground truth, the clipped ``e``, ``g``,
    the ``valid`` mask, and the Eigen metrics' inputs ``x`` (estimate) and ``y`` (ground truth)."""

    est: Tensor
    gt: Tensor
    e: Tensor
    g: Tensor
    valid: Tensor
    x: Tensor
    y: Tensor


class EvaluationProtocol(nn.Module):
    """Streaming evaluator: Eigen metrics + pooled AuSE (+ optional Robust MVD AuSE).

    Args:
        kitti_like: True for the sparse rules (KITTI: sparse LiDAR, 4th-frame rule,
            full-resolution AuSE); False for dense sets (Mid-Air, TartanAir). A dataset's frame
            source decides it: :meth:`for_source`.
        max_depth: the 80 m cut-off (gt >= max_depth is invalid; est/gt clipped to it).
        min_depth: 1e-3 m (gt <= min_depth is invalid; est/gt clipped to it).
        ause_stride: dense sets: the AuSE receives frames with ``i % ause_stride == 0``.
        ause_downscale: dense sets: integer factor of the nearest-exact downscaling before the
            AuSE (2 = half resolution; 1 = none).
        kitti_stride: KITTI: only frames with ``(i + 1) % kitti_stride == 0`` are evaluated.
        skip_new_traj: dense sets: skip ``new_traj`` frames entirely (reference: True).
        masking: ``"eval"`` (reference eval mode, Eigen metrics on (e, g·valid));
            ``"validation"`` (reference validation / ``test_step``: Eigen metrics on
            (clip(est)·[gt <= max_depth], gt·[gt <= max_depth]), gt not clipped). The AuSE
            always uses the eval-mode g, e, valid.
        robustmvd_ause: also feed a :class:`RobustMVDAuSE` with the AuSE frames
            (e, g·valid, u), at the AuSE resolution.
        robustmvd_metrics: also feed :class:`RobustMVDMetrics` (the Robust MVD benchmark's AbsRel,
            inliers < 1.03 and AuSE: ``RMVD_*``) with every evaluated frame's raw estimate, ground
            truth and uncertainty (its own clip and masks, not the 80 m ones); replaces
            ``robustmvd_ause``.
        random_ause: also compute the AuSE of the same predictions ordered by a random
            uncertainty (uniform, seeded at every :meth:`reset`): ``RandomAuSE_AbsRel``,
            ``RandomAuSE_RMSE_log``, ``RandomAuSE_Delta``. A learned uncertainty is informative
            only where its AuSE is well below these (the AuSE is 0 for the oracle ordering).
        rmse_log_mask, empty_image: passed to :class:`EigenDepthMetrics`.
        uncertainty_mode: the evaluated network's mode; when given, the AuSE pixels also feed
            :class:`CalibrationMetrics` (NLL, coverage, miscalibration area, sharpness) with the
            ``outputs`` passed to :meth:`update`. None = no calibration metrics.
        keep_calibration_pixels: the calibration metrics also keep every pixel's uncertainty and
            standardised error, for fitting a post-hoc calibration (m4depthu.calibration.fit).
    """

    def __init__(
        self,
        kitti_like: bool = False,
        max_depth: float = 80.0,
        min_depth: float = 1e-3,
        ause_stride: int = 4,
        ause_downscale: int = 2,
        kitti_stride: int = 4,
        skip_new_traj: bool = True,
        masking: Masking = "eval",
        robustmvd_ause: bool = False,
        rmse_log_mask: Literal["reference", "valid"] = "reference",
        empty_image: Literal["zero", "skip"] = "zero",
        random_ause: bool = False,
        uncertainty_mode: str | None = None,
        keep_calibration_pixels: bool = False,
        robustmvd_metrics: bool = False,
    ) -> None:
        super().__init__()
        if masking not in ("eval", "validation"):
            raise ValueError(f"masking must be 'eval' or 'validation', got {masking!r}")
        for name, v in (
            ("ause_stride", ause_stride),
            ("ause_downscale", ause_downscale),
            ("kitti_stride", kitti_stride),
        ):
            if int(v) < 1:
                raise ValueError(f"{name} must be a positive integer, got {v}")
        if not 0 <= min_depth < max_depth:
            raise ValueError(f"need 0 <= min_depth < max_depth, got {min_depth}, {max_depth}")
        self.kitti_like = kitti_like
        self.max_depth = float(max_depth)
        self.min_depth = float(min_depth)
        self.ause_stride = int(ause_stride)
        self.ause_downscale = int(ause_downscale)
        self.kitti_stride = int(kitti_stride)
        self.skip_new_traj = skip_new_traj
        self.masking = masking
        self._eigen_kwargs = {"rmse_log_mask": rmse_log_mask, "empty_image": empty_image}
        self.eigen = EigenDepthMetrics(**self._eigen_kwargs)
        self.ause = SparsificationAuSE()
        self.rmvd = RobustMVDAuSE() if robustmvd_ause and not robustmvd_metrics else None
        self.rmvd_metrics = RobustMVDMetrics() if robustmvd_metrics else None
        self.random_ause = SparsificationAuSE() if random_ause else None
        self.calibration = (
            CalibrationMetrics(uncertainty_mode, self.min_depth, self.max_depth, keep_pixels=keep_calibration_pixels)
            if uncertainty_mode
            else None
        )
        self._random: torch.Generator | None = None
        self._traj: dict[str, EigenDepthMetrics] = {}
        self.frame_index = 0  # running index i of the next frame

    def enable_robustmvd_metrics(self) -> None:
        """Turn ``robustmvd_metrics`` on (a data set whose benchmark defines them, e.g. data=kitti_rmvd)."""
        if self.rmvd_metrics is None:
            self.rmvd = None
            self.rmvd_metrics = RobustMVDMetrics().to(self.eigen.device)

    @classmethod
    def for_source(
        cls, source: str | type[FrameSource] | FrameSource | EvaluationRules, **kwargs: Any
    ) -> EvaluationProtocol:
        """The protocol with the evaluation rules of a dataset's frame source.

        Args:
            source: a registered dataset kind (``"kitti"``), a FrameSource class, an instance (whose
                ``configure_protocol``, if it has one, then adds its split's own rules, e.g.
                data=kitti_rmvd's key frames), or :class:`EvaluationRules` already made.
            **kwargs: other EvaluationProtocol options; they replace the source's rules where they
                name the same option (e.g. ``kitti_stride=1``).

        Raises:
            UnknownDatasetKind: a kind that no source registered.
        """
        rules = source if isinstance(source, EvaluationRules) else EvaluationRules.of_source(source)
        protocol = cls(**{**rules.protocol_kwargs(), **kwargs})
        configure = (
            None if isinstance(source, (str, type, EvaluationRules)) else getattr(source, "configure_protocol", None)
        )
        if configure is not None:
            configure(protocol)
        return protocol

    @classmethod
    def from_dataset_name(cls, name: str, **kwargs: Any) -> EvaluationProtocol:
        """Reference rule: KITTI-like iff the dataset name contains "kitti" (case-insensitive).

        Kept for explicit overrides (eval.py ``dataset_name``) and older callers; where the
        dataset kind is known, :meth:`for_source` takes the rules from its frame source.
        """
        return cls(**{**EvaluationRules.from_dataset_name(name).protocol_kwargs(), **kwargs})

    def _select_frame(self, i: int, new_traj: bool) -> tuple[bool, bool]:
        """(score the frame, feed the AuSE) for frame index i: the frame selection of the rules."""
        if self.kitti_like:
            ok = (i + 1) % self.kitti_stride == 0
            return ok, ok
        if self.skip_new_traj and new_traj:
            return False, False
        return True, i % self.ause_stride == 0

    def _downscale(self, x: Tensor) -> Tensor:
        if self.kitti_like or self.ause_downscale == 1:
            return x
        h, w = x.shape[-2:]
        size = (h // self.ause_downscale, w // self.ause_downscale)
        return F.interpolate(x, size=size, mode="nearest-exact")

    @torch.no_grad()
    def update(
        self,
        depth_est: Tensor,
        uncertainty: Tensor,
        depth_gt: Tensor,
        new_traj: bool | Tensor | Sequence[bool],
        traj_key: str | Sequence[str] | None = None,
        return_frame_metrics: bool = False,
        outputs: Mapping[str, Tensor] | None = None,
    ) -> list[dict[str, float] | None] | None:
        """Feed B consecutive frames of the stream (B = 1 in the reference eval loop).

        Args:
            depth_est: (B, 1, H, W) estimated depth [m].
            uncertainty: (B, 1, H, W) uncertainty (relative or probabilistic, any unit).
            depth_gt: (B, 1, H, W) ground-truth depth [m], 0 = invalid.
            new_traj: bool (B = 1) or (B,) bools: first frame of a trajectory.
            traj_key: trajectory name(s) (one str, or B strs); when given, the frame also
                updates a separate :class:`EigenDepthMetrics` for that key (not synced across
                processes; for per-trajectory CSVs in eval.py).
            return_frame_metrics: if True, return per frame a dict of its Eigen values plus
                ``frame_index`` and ``ause`` (1.0 if it fed the AuSE), or None for a frame that
                was not evaluated (costs a device sync per frame).
            outputs: the network's full-resolution maps (``M4DepthU.step``), (B, 1, H, W) each,
                for the calibration metrics (needed when the protocol has an ``uncertainty_mode``).
        """
        nt, keys = self._check_inputs(depth_est, uncertainty, depth_gt, new_traj, traj_key, outputs)
        results: list[dict[str, float] | None] = []
        for b in range(len(nt)):
            i = self.frame_index
            self.frame_index += 1
            do_err, do_ause = self._select_frame(i, nt[b])
            if not do_err:
                results.append(None)
                continue
            frame = self._mask(depth_est[b : b + 1], depth_gt[b : b + 1])
            u = uncertainty[b : b + 1]
            self._accumulate_eigen(frame, u, keys[b])
            if do_ause:
                maps = (
                    None
                    if self.calibration is None
                    else {k: v[b : b + 1] for k, v in outputs.items() if k in CALIBRATION_INPUT_KEYS}
                )
                self._accumulate_ause(frame, u, maps)
            results.append(self._frame_row(frame, i, do_ause) if return_frame_metrics else None)
        return results if return_frame_metrics else None

    def _check_inputs(
        self,
        depth_est: Tensor,
        uncertainty: Tensor,
        depth_gt: Tensor,
        new_traj: bool | Tensor | Sequence[bool],
        traj_key: str | Sequence[str] | None,
        outputs: Mapping[str, Tensor] | None,
    ) -> tuple[list[bool], list[str | None]]:
        """Check the shapes and lengths of :meth:`update`'s arguments; returns the B ``new_traj``
        flags and the B trajectory keys (None = no per-trajectory metrics)."""
        shape = depth_est.shape
        if depth_est.dim() != 4 or shape[1] != 1:
            raise ValueError(f"depth_est must have shape (B, 1, H, W), got {tuple(shape)}")
        for name, t in (("uncertainty", uncertainty), ("depth_gt", depth_gt)):
            if t.shape != shape:
                raise ValueError(f"{name} shape {tuple(t.shape)} does not match depth_est shape {tuple(shape)}")
        b_size = shape[0]
        nt = torch.as_tensor(new_traj, dtype=torch.bool).reshape(-1).tolist()
        if len(nt) != b_size:
            raise ValueError(f"new_traj has {len(nt)} entries for a batch of {b_size} frames")
        if self.calibration is not None and outputs is None:
            raise ValueError(
                "this protocol computes calibration metrics (uncertainty_mode is set): pass the network's outputs"
            )
        if traj_key is None or isinstance(traj_key, str):
            return nt, [traj_key] * b_size
        keys = list(traj_key)
        if len(keys) != b_size:
            raise ValueError(f"traj_key has {len(keys)} entries for a batch of {b_size} frames")
        return nt, keys

    def _mask(self, est: Tensor, gt: Tensor) -> _MaskedFrame:
        """The valid pixels and clipped maps of one scored frame (module docstring), and the Eigen
        metrics' inputs of the ``masking`` mode."""
        lo, hi = self.min_depth, self.max_depth
        valid = (gt > lo) & (gt < hi)
        g = gt.clamp(lo, hi)
        e = est.clamp(lo, hi)
        if self.masking == "eval":
            y, x = g * valid, e
        else:
            keep = gt <= hi
            y, x = gt * keep, e * keep
        return _MaskedFrame(est, gt, e, g, valid, x, y)

    def _accumulate_eigen(self, frame: _MaskedFrame, u: Tensor, key: str | None) -> None:
        """Feed a scored frame to the Eigen metrics, the Robust MVD metrics (raw maps) and the
        per-trajectory metrics of ``key``."""
        self.eigen.update(frame.x, frame.y)
        if self.rmvd_metrics is not None:
            self.rmvd_metrics.update(frame.est, frame.gt, u)
        if key is not None:
            m = self._traj.get(key)
            if m is None:
                m = EigenDepthMetrics(sync_on_compute=False, **self._eigen_kwargs).to(frame.est.device)
                self._traj[key] = m
            m.update(frame.x, frame.y)

    def _accumulate_ause(self, frame: _MaskedFrame, u: Tensor, outputs: Mapping[str, Tensor] | None) -> None:
        """Feed a frame selected for the AuSE, at the AuSE resolution (:meth:`_downscale`), to the
        pooled AuSE, the Robust MVD AuSE, the random-ordering AuSE and the calibration metrics
        (``outputs``: this frame's calibration input maps, None without calibration metrics)."""
        gs, es, us = self._downscale(frame.g), self._downscale(frame.e), self._downscale(u)
        vs = self._downscale(frame.valid.to(frame.g.dtype)) > 0.5
        self.ause.update(es, gs, us, vs)
        if self.rmvd is not None:
            self.rmvd.update(es, gs * vs, us, vs)
        if self.random_ause is not None:
            self.random_ause.update(es, gs, self._random_like(us), vs)
        if self.calibration is not None and outputs is not None:
            self.calibration.update({k: self._downscale(v) for k, v in outputs.items()}, gs, vs)

    def _frame_row(self, frame: _MaskedFrame, i: int, fed_ause: bool) -> dict[str, float]:
        """A scored frame's Eigen values plus ``frame_index`` and ``ause`` (1.0 if it fed the AuSE)."""
        values, _ = eigen_per_image(frame.x, frame.y, self._eigen_kwargs["rmse_log_mask"])
        row = {name: float(values[0, k]) for k, name in enumerate(EIGEN_METRIC_NAMES)}
        row["frame_index"] = float(i)
        row["ause"] = 1.0 if fed_ause else 0.0
        return row

    def _random_like(self, u: Tensor) -> Tensor:
        if self._random is None or self._random.device != u.device:
            self._random = torch.Generator(device=u.device).manual_seed(0)
        return torch.rand(u.shape, generator=self._random, device=u.device, dtype=torch.float32)

    def compute(self) -> dict[str, Tensor]:
        """Eigen metrics (``AbsRel`` … ``Delta3``), ``AuSE_AbsRel``, ``AuSE_RMSE_log``,
        ``AuSE_Delta`` (NaN if fewer than 999 AuSE pixels) and, if enabled, ``RMVD_AuSE`` and
        ``RandomAuSE_*``; plus ``num_images`` (frames in the Eigen mean) and ``AuSE_num_pixels``.

        A stage that saw no (AuSE) frame, e.g. ``fast_dev_run``, gets the metrics' empty values
        (NaN, counts 0) without torchmetrics' "compute before update" warning: the counts say it."""
        with warnings.catch_warnings():
            warnings.filterwarnings(
                "ignore", message=r"The ``compute`` method of metric .* was called before the ``update``"
            )
            return self._compute()

    def _compute(self) -> dict[str, Tensor]:
        out: dict[str, Tensor] = dict(self.eigen.compute())
        out.update(self.ause.compute())
        if self.rmvd is not None:
            out["RMVD_AuSE"] = self.rmvd.compute()["RMVD_AuSE"]
        if self.rmvd_metrics is not None:
            out.update(self.rmvd_metrics.compute())
        if self.random_ause is not None:
            out.update(
                {
                    k.replace("AuSE_", "RandomAuSE_"): v
                    for k, v in self.random_ause.compute().items()
                    if k.startswith("AuSE_") and k != "AuSE_num_pixels"
                }
            )
        if self.calibration is not None:
            out.update(self.calibration.compute())
        return out

    def sparsification_curves(self) -> dict[str, dict[str, Tensor]]:
        """Pooled AuSE curves, see :meth:`SparsificationAuSE.sparsification_curves`."""
        return self.ause.sparsification_curves()

    def calibration_curve(self) -> dict[str, list[float]] | None:
        """Observed against nominal coverage (reliability diagram), or None without calibration metrics."""
        return self.calibration.calibration_curve() if self.calibration is not None else None

    def coverage_by_depth(self) -> list[dict[str, float]] | None:
        """Observed coverage per gt-depth range, or None without calibration metrics."""
        return self.calibration.coverage_by_depth() if self.calibration is not None else None

    def compute_per_trajectory(self) -> dict[str, dict[str, Tensor]]:
        """``{traj_key: {Eigen metric: value, "num_images": n}}`` in first-seen order."""
        return {key: dict(m.compute()) for key, m in self._traj.items()}

    def reset(self) -> None:
        """Clear all metric states, per-trajectory metrics and the frame index."""
        self.eigen.reset()
        self.ause.reset()
        if self.rmvd is not None:
            self.rmvd.reset()
        if self.rmvd_metrics is not None:
            self.rmvd_metrics.reset()
        if self.random_ause is not None:
            self.random_ause.reset()
        if self.calibration is not None:
            self.calibration.reset()
        self._random = None
        self._traj.clear()
        self.frame_index = 0
