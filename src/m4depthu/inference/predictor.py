"""Run a trained network on your own frames, one at a time (``Predictor``).

Each frame: the image (any size) is resized to the network input size with TF2 bilinear
(``geometry.resize_bilinear`` = cv2 ``INTER_LINEAR``), the intrinsics are scaled by the same
factors (``fx·W/W0``, ``fy·H/H0``, ``cx·W/W0``, ``cy·H/H0``; exact because pixel centres sit at
+0.5), ``M4DepthU.step`` runs with the streaming state kept here, and the maps are resized back to
the image's resolution with TF2 nearest (default: never blends a foreground and a background
depth into a "flying pixel") or bilinear.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from m4depthu.calibration.error_model import DepthErrorModel
from m4depthu.cpu_threads import DEFAULT_CPU_THREADS, threads_for_device
from m4depthu.devices import resolve_device
from m4depthu.geometry.resize import resize_bilinear, resize_nearest
from m4depthu.inference.precision import refiner_precision, set_refiner_precision
from m4depthu.model.checkpoint import load_network, read_checkpoint, trained_frame_spacing
from m4depthu.model.network import M4DepthU
from m4depthu.model.stream import DepthStream
from m4depthu.poses.rigid import (
    QUATERNION_NORM_TOLERANCE,
    check_poses,
    make_pose,
    matrix_to_quaternion,
    quaternion_to_matrix,
    relative_motion,
)

#: Metres the camera must move between estimated frames (below: no parallax, depth unobservable).
DEFAULT_MIN_TRANSLATION: float = 1e-3


def default_min_translation(checkpoint: dict) -> float:
    """``min_translation=auto``: the ``min_baseline`` a checkpoint was trained with (when it records
    one above 0), else :data:`DEFAULT_MIN_TRANSLATION`."""
    spacing = trained_frame_spacing(checkpoint) or {}
    baseline = spacing.get("min_baseline")
    return float(baseline) if isinstance(baseline, (int, float)) and baseline > 0 else DEFAULT_MIN_TRANSLATION


#: Network input (H, W) when neither the caller nor the checkpoint says otherwise (Mid-Air's).
DEFAULT_INPUT_SIZE: tuple[int, int] = (384, 384)
OUTPUT_INTERPOLATIONS: tuple[str, ...] = ("nearest", "bilinear")
#: Nominal coverage of ``Prediction.depth_lower`` / ``depth_upper``.
DEFAULT_INTERVAL_COVERAGE: float = 0.9
#: Refiner precision where none is given: the exact network (m4depthu.inference.precision).
DEFAULT_PRECISION: str = "float32"
#: The outputs the depth interval is computed from (m4depthu.calibration.error_model).
INTERVAL_INPUT_KEYS: tuple[str, ...] = ("depth", "uncertainty_depth", "rel_uncertainty_depth", "rel_uncertainty_para")

Intrinsics = Sequence[float] | np.ndarray | torch.Tensor


@dataclass(frozen=True)
class Prediction:
    """Estimates for one frame, at the resolution of the image that was given.

    Attributes:
        depth: (H0, W0) float32 metres.
        uncertainty: (H0, W0) float32 metres: the network's ``uncertainty_depth`` (Delta z · z in
            "relative" mode, sigma_z in "probabilistic" mode).
        rel_uncertainty: (H0, W0) float32 unitless: ``rel_uncertainty_depth`` (Delta z, or
            sigma_z / z). In "relative" mode this is the uncertainty the paper evaluates.
        valid: False when the frame has no estimate; ``status`` says why.
        frame_index: index of the frame within its trajectory (0 = first).
        outputs: every network output at the network resolution, (1, 1, H, W) tensors on the
            predictor's device (``M4DepthU.full_resolution_outputs`` keys); empty when the
            network did not run (``status="no_translation"``).
        depth_lower, depth_upper: (H0, W0) float32 metres: the central interval holding the depth
            with probability ``interval_coverage`` under the network's error model
            (m4depthu.calibration.error_model; U_rho: ``depth_upper = inf`` where the parallax
            interval reaches zero). Meaningful once the checkpoint carries a post-hoc calibration
            (``eval.py calibrate=true``): raw uncertainties of a beta < 1 loss are too wide by design.
        interval_coverage: the nominal coverage of that interval.
        status: ``"ok"``; ``"first_frame"`` (the network outputs its constant 1000 m prior,
            uncertainty 1000 m / relative 1: no estimate); ``"no_translation"`` (the camera moved
            less than ``min_translation`` since the last estimated frame: depth is unobservable,
            the network does not run, the maps are 0 and the state waits for real motion);
            ``"non_finite_output"`` (the network produced NaN/inf: the maps are returned as they
            are, but the frame does not enter the temporal state).
    """

    depth: np.ndarray
    uncertainty: np.ndarray
    rel_uncertainty: np.ndarray
    valid: bool
    frame_index: int
    outputs: dict[str, torch.Tensor] = field(repr=False)
    status: str = "ok"
    depth_lower: np.ndarray | None = field(default=None, repr=False)
    depth_upper: np.ndarray | None = field(default=None, repr=False)
    interval_coverage: float = DEFAULT_INTERVAL_COVERAGE


def intrinsics_vector(intrinsics: Intrinsics) -> np.ndarray:
    """``(fx, fy, cx, cy)`` or a 3x3 camera matrix ``K`` -> float64 (4,) ``fx, fy, cx, cy``."""
    k = np.asarray(intrinsics.detach().cpu() if isinstance(intrinsics, torch.Tensor) else intrinsics, dtype=np.float64)
    if k.shape == (3, 3):
        k = np.array([k[0, 0], k[1, 1], k[0, 2], k[1, 2]])
    if k.shape != (4,) or not np.isfinite(k).all() or k[0] <= 0 or k[1] <= 0:
        raise ValueError(f"intrinsics must be (fx, fy, cx, cy) with fx, fy > 0 or a 3x3 matrix K, got {k.tolist()}")
    return k


def image_to_tensor(image: np.ndarray | torch.Tensor) -> torch.Tensor:
    """An RGB image -> (1, 3, H0, W0) float32 in [0, 1] (nominally).

    Accepted: numpy (H0, W0, 3) uint8 (/255), uint16 (/65535) or float (as is); torch (3, H0, W0)
    or (1, 3, H0, W0) (uint8 /255, float as is). Note: OpenCV reads BGR; convert to RGB first.
    """
    if isinstance(image, torch.Tensor):
        tensor = image if image.ndim == 4 else image.unsqueeze(0)
        if tensor.ndim != 4 or tensor.shape[:2] != (1, 3):
            raise ValueError(f"a torch image must be (3, H, W) or (1, 3, H, W) RGB, got shape {tuple(image.shape)}")
        scale = 255.0 if tensor.dtype == torch.uint8 else 1.0
        tensor = tensor.to(torch.float32) / scale
        if not bool(torch.isfinite(tensor).all()):
            raise ValueError("the image holds NaN or inf values")
        return tensor
    array = np.asarray(image)
    if array.ndim != 3 or array.shape[2] != 3:
        raise ValueError(f"a numpy image must be (H, W, 3) RGB, got shape {array.shape}")
    scale = {np.dtype(np.uint8): 255.0, np.dtype(np.uint16): 65535.0}.get(array.dtype, 1.0)
    if not (np.issubdtype(array.dtype, np.floating) or scale != 1.0):
        raise ValueError(f"a numpy image must be uint8, uint16 or float, got dtype {array.dtype}")
    if scale == 1.0 and not np.isfinite(array).all():
        raise ValueError("the image holds NaN or inf values")
    tensor = torch.from_numpy(np.ascontiguousarray(array, dtype=np.float32)).permute(2, 0, 1).unsqueeze(0)
    return tensor / scale if scale != 1.0 else tensor


class Predictor:
    """Streaming depth + uncertainty estimation on a user's frames.

    Args:
        net: the network; it is moved to ``device`` and set to eval mode (in place).
        input_size: (H, W) fed to the network, multiples of 2^levels; None = ``DEFAULT_INPUT_SIZE``.
        device: where the network runs: "auto" (cuda if available, else cpu), "cpu", "cuda", "cuda:N".
        output_interpolation: "nearest" (default) or "bilinear", from the network size back to the
            image size.
        precision: "float32" (exact, default), "bf16" (refiners in bfloat16: faster on CPUs
            with AMX or AVX512-BF16; speed and accuracy cost in docs/performance.md), "int8" (CPU: most refiner convs
            in int8 after the first 8 frames, which run in float32 and calibrate) or "fp16" (CUDA);
            ``m4depthu.inference.precision``.
        min_translation: metres; a frame whose camera centre moved less than this since the last
            estimated frame gets no estimate (``status="no_translation"``): without translation
            there is no parallax and depth is unobservable. Its motion is carried over, so the
            next frame is estimated against the last estimated one.
        interval_coverage: nominal coverage in (0, 1) of the depth interval of each prediction
            (``Prediction.depth_lower`` / ``depth_upper``).
        cpu_threads: on the CPU, ``"auto"`` (default) times every frame and keeps torch's thread
            count at the fastest for the load now (``m4depthu.cpu_threads``: beside busy processes
            all threads collapse, one keeps its share); an integer fixes the count; ``"torch"``
            leaves torch's setting alone. The count is process-wide (``torch.set_num_threads``).

    Example::

        predictor = Predictor.from_checkpoint("m4depthu.ckpt", input_size=(384, 384))
        for image, pose in zip(images, poses):  # RGB (H0, W0, 3) uint8, T_wc (4, 4)
            result = predictor.step(image, (fx, fy, cx, cy), pose=pose)
            if result.valid:
                use(result.depth, result.uncertainty)
    """

    def __init__(
        self,
        net: M4DepthU,
        input_size: Sequence[int] | None = None,
        device: str | torch.device = "cpu",
        output_interpolation: str = "nearest",
        precision: str = DEFAULT_PRECISION,
        min_translation: float = DEFAULT_MIN_TRANSLATION,
        interval_coverage: float = DEFAULT_INTERVAL_COVERAGE,
        cpu_threads: str | int | None = DEFAULT_CPU_THREADS,
    ) -> None:
        if not 0.0 < interval_coverage < 1.0:
            raise ValueError(f"interval_coverage={interval_coverage} must be in (0, 1)")
        self.interval_coverage = float(interval_coverage)
        if not (np.isfinite(min_translation) and min_translation >= 0):
            raise ValueError(f"min_translation={min_translation} must be a finite distance >= 0 (metres)")
        self.min_translation = float(min_translation)
        if output_interpolation not in OUTPUT_INTERPOLATIONS:
            raise ValueError(f"output_interpolation={output_interpolation!r}; expected one of {OUTPUT_INTERPOLATIONS}")
        size = tuple(int(s) for s in (DEFAULT_INPUT_SIZE if input_size is None else input_size))
        multiple = 2**net.config.levels
        if len(size) != 2 or min(size) <= 0 or size[0] % multiple or size[1] % multiple:
            raise ValueError(f"input_size={list(size)} must be (H, W), both multiples of 2^levels = {multiple}")
        self.device = resolve_device(device)
        self.net = set_refiner_precision(net.to(self.device).eval(), precision)
        self.precision = refiner_precision(self.net)  # "auto" resolved to what runs
        self.input_size: tuple[int, int] = (size[0], size[1])
        self.output_interpolation = output_interpolation
        self._stream = DepthStream(self.net, threads_for_device(cpu_threads, self.device))
        self.reset()

    @classmethod
    def from_checkpoint(
        cls,
        path: str | Path,
        device: str | torch.device = "cpu",
        input_size: Sequence[int] | None = None,
        output_interpolation: str = "nearest",
        precision: str = DEFAULT_PRECISION,
        min_translation: float | None = None,
        interval_coverage: float = DEFAULT_INTERVAL_COVERAGE,
        cpu_threads: str | int | None = DEFAULT_CPU_THREADS,
    ) -> Predictor:
        """Load a checkpoint written by training or ``save_network`` (see ``Predictor``).

        ``input_size=None`` takes the checkpoint's ``m4depthu["input_size"]`` entry when it has one
        (training checkpoints store their training resolution; ``save_network(net, path,
        extra={"input_size": [H, W]})``), else ``DEFAULT_INPUT_SIZE``. ``min_translation=None``
        takes the frame spacing the checkpoint was trained with where it records one (a
        fine-tuning on a recording: :func:`~m4depthu.model.checkpoint.trained_frame_spacing`),
        else ``DEFAULT_MIN_TRANSLATION``.
        """
        checkpoint = read_checkpoint(path)
        if input_size is None:
            input_size = checkpoint["m4depthu"].get("input_size")
        if min_translation is None:
            min_translation = default_min_translation(checkpoint)
        device = resolve_device(device)  # "auto" names no torch device: load onto what it resolves to
        return cls(
            load_network(path, map_location=device),
            input_size,
            device,
            output_interpolation,
            precision,
            min_translation,
            interval_coverage,
            cpu_threads,
        )

    @property
    def calibrated(self) -> bool:
        """Whether the network's uncertainty carries a post-hoc calibration (``eval.py calibrate=true``)."""
        return self.net.uncertainty_calibration is not None

    @property
    def uncertainty_mode(self) -> str:
        return self.net.uncertainty_mode

    def reset(self) -> None:
        """Forget the trajectory: the next frame starts a new one (and is not valid)."""
        self._stream.reset()
        self._previous_pose: np.ndarray | None = None  # pose of the last estimated frame
        self._carried: np.ndarray | None = None  # motion (4, 4) of skipped frames, relative inputs
        self._frame_index = 0

    def prepare(
        self, image: np.ndarray | torch.Tensor, intrinsics: Intrinsics
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Resize an image to the network size and scale its intrinsics.

        Returns:
            ``(image (1, 3, H, W), focal (1, 2), principal (1, 2))`` float32 on the device.
        """
        return self._prepare(image_to_tensor(image), intrinsics)

    def _prepare(self, tensor: torch.Tensor, intrinsics: Intrinsics) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        tensor = tensor.to(self.device)
        original = tensor.shape[-2:]
        height, width = self.input_size
        if tuple(original) != (height, width):
            tensor = resize_bilinear(tensor, (height, width))
        fx, fy, cx, cy = intrinsics_vector(intrinsics)
        sx, sy = width / original[1], height / original[0]
        focal = torch.tensor([[fx * sx, fy * sy]], dtype=torch.float32, device=self.device)
        principal = torch.tensor([[cx * sx, cy * sy]], dtype=torch.float32, device=self.device)
        return tensor, focal, principal

    def _motion(self, pose, rotation, translation) -> tuple[np.ndarray, np.ndarray]:
        """Motion (quaternion (4,), translation (3,)) from the last estimated frame to this one.

        Pure: the caller commits ``self._pending_pose`` / ``self._pending_step`` once it knows the
        frame's outcome.
        """
        self._pending_pose = self._pending_step = None
        if pose is not None and (rotation is not None or translation is not None):
            raise ValueError("give either pose (world-from-camera 4x4) or rotation + translation, not both")
        if pose is not None:
            pose = check_poses(np.asarray(pose, dtype=np.float64)[None], "pose")[0]
            if self._stream.state is not None and self._previous_pose is None:
                raise ValueError("this trajectory was fed relative motions so far: keep doing so, or reset() first")
            self._pending_pose = pose
            if self._stream.state is None:
                return np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3)
            return relative_motion(self._previous_pose, pose)
        if self._stream.state is None:
            return np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3)  # ignored on a trajectory's first frame
        if rotation is None or translation is None:
            raise ValueError("frames after the first need the motion: pose=..., or rotation=... and translation=...")
        rotation = np.asarray(rotation, dtype=np.float64).reshape(-1)
        translation = np.asarray(translation, dtype=np.float64).reshape(-1)
        if (
            rotation.shape != (4,)
            or not np.isfinite(rotation).all()
            or abs(np.linalg.norm(rotation) - 1.0) > QUATERNION_NORM_TOLERANCE
        ):
            raise ValueError(f"rotation must be a finite unit quaternion (w, x, y, z), got {rotation.tolist()}")
        if translation.shape != (3,) or not np.isfinite(translation).all():
            raise ValueError(f"translation must be 3 finite numbers (metres), got {translation.tolist()}")
        step = make_pose(quaternion_to_matrix(rotation / np.linalg.norm(rotation)), translation)
        if self._carried is not None:
            step = self._carried @ step  # from the last estimated frame, through the skipped ones
        self._pending_step = step
        return matrix_to_quaternion(step[:3, :3]), step[:3, 3].copy()

    @torch.no_grad()
    def step(
        self,
        image: np.ndarray | torch.Tensor,
        intrinsics: Intrinsics,
        pose: np.ndarray | None = None,
        rotation: Sequence[float] | np.ndarray | None = None,
        translation: Sequence[float] | np.ndarray | None = None,
        new_trajectory: bool = False,
    ) -> Prediction:
        """Estimate depth and uncertainty of one frame.

        Args:
            image: RGB frame (see ``image_to_tensor``), any size (H0, W0).
            intrinsics: (fx, fy, cx, cy) or K (3, 3), in pixels of *this* image.
            pose: world-from-camera (4, 4), OpenCV camera axes; the motion from the previous frame
                is derived here (``poses.relative_motion``). Or, instead:
            rotation: quaternion (w, x, y, z) current -> previous camera, and
            translation: (3,) metres, current camera centre in the previous camera frame.
            new_trajectory: start a new trajectory at this frame (as ``reset()`` before it).

        Returns:
            ``Prediction`` at (H0, W0); ``valid`` is False on a trajectory's first frame.
        """
        if new_trajectory:
            self.reset()
        first = self._stream.state is None
        tensor = image_to_tensor(image)
        original = tensor.shape[-2:]
        tensor, focal, principal = self._prepare(tensor, intrinsics)
        q, t = self._motion(pose, rotation, translation)  # last: it updates the stored pose
        rotation_t = torch.tensor(q, dtype=torch.float32, device=self.device).view(1, 4)
        translation_t = torch.tensor(t, dtype=torch.float32, device=self.device).view(1, 3)
        index = self._frame_index
        self._frame_index += 1
        size = (int(original[0]), int(original[1]))
        if not first and float(np.linalg.norm(t)) < self.min_translation:
            # Unobservable: keep the state of the last estimated frame and carry the motion over.
            if self._pending_step is not None:
                self._carried = self._pending_step
            empty = np.zeros(size, dtype=np.float32)
            return Prediction(
                empty,
                empty.copy(),
                empty.copy(),
                valid=False,
                frame_index=index,
                outputs={},
                status="no_translation",
                depth_lower=empty.copy(),
                depth_upper=empty.copy(),
                interval_coverage=self.interval_coverage,
            )
        frame = {
            "image": tensor,
            "rotation": rotation_t,
            "translation": translation_t,
            "focal": focal,
            "principal": principal,
            "new_traj": first,
        }
        outputs, _, state = self._stream.try_step(frame)  # kept below only if its outputs are finite
        maps = [self._to_image_size(outputs[k], size) for k in ("depth", "uncertainty_depth", "rel_uncertainty_depth")]
        # the interval of the resized model parameters (resizing the bounds would blend inf into NaN)
        model_maps = {k: self._resized(outputs[k].double(), size) for k in INTERVAL_INPUT_KEYS}
        lower, upper = DepthErrorModel.from_outputs(model_maps, self.net.uncertainty_mode).interval(
            self.interval_coverage
        )
        interval = {
            "depth_lower": lower[0, 0].float().cpu().numpy(),
            "depth_upper": upper[0, 0].float().cpu().numpy(),
            "interval_coverage": self.interval_coverage,
        }
        if not all(np.isfinite(m).all() for m in maps):
            if first:
                self.reset()  # nothing to keep: the next frame starts the trajectory again
            elif self._pending_step is not None:
                self._carried = self._pending_step  # the next frame is estimated against the last good one
            return Prediction(
                *maps, valid=False, frame_index=index, outputs=outputs, status="non_finite_output", **interval
            )
        self._stream.commit(state)
        self._carried = None
        self._previous_pose = self._pending_pose  # None after relative motions
        return Prediction(
            *maps,
            valid=not first,
            frame_index=index,
            outputs=outputs,
            status="first_frame" if first else "ok",
            **interval,
        )

    def _resized(self, x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        if tuple(x.shape[-2:]) != size:
            x = resize_nearest(x, size) if self.output_interpolation == "nearest" else resize_bilinear(x, size)
        return x

    def _to_image_size(self, x: torch.Tensor, size: tuple[int, int]) -> np.ndarray:
        return self._resized(x, size)[0, 0].float().cpu().numpy()
