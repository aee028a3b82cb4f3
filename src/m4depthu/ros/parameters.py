"""The ROS 2 node's parameters: names, defaults, validation, and the ``Predictor`` they build.

Pure Python (no rclpy): the node hands over the values ROS parsed. ROS types a command-line value by
its text (``cpu_threads:=1`` arrives as an integer, ``cpu_threads:=auto`` as a string,
``interval_coverage:=1`` as an integer), so each parameter accepts every form its meaning allows.
A bad value raises :class:`ParameterError`, whose one-line message starts with the parameter.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from m4depthu.cpu_threads import DEFAULT_CPU_THREADS, CpuThreadsError, parse_cpu_threads
from m4depthu.devices import DeviceError, resolve_device
from m4depthu.errors import UserError
from m4depthu.inference.predictor import DEFAULT_INTERVAL_COVERAGE, DEFAULT_MIN_TRANSLATION, Predictor
from m4depthu.poses.association import DEFAULT_MAX_POSE_DELAY

#: The node's ``precision`` values -> ``Predictor``'s (``m4depthu.inference.precision``).
PRECISIONS: dict[str, str] = {"fp32": "float32", "bf16": "bf16", "int8": "int8", "fp16": "fp16", "auto": "auto"}
POSE_TYPES: tuple[str, ...] = ("pose", "odom")

#: Every parameter with its default (None: unset; ``checkpoint`` has none and is required).
DEFAULTS: dict[str, object] = {
    "checkpoint": "",
    "input_size": None,
    "precision": "fp32",
    "interval_coverage": DEFAULT_INTERVAL_COVERAGE,
    "min_translation": "auto",
    "max_pose_delay": DEFAULT_MAX_POSE_DELAY,
    "pose_type": "pose",
    "cpu_threads": DEFAULT_CPU_THREADS,
    "device": "auto",
}

DESCRIPTIONS: dict[str, str] = {
    "checkpoint": "path of the m4depthu checkpoint (required)",
    "input_size": "network input [H, W], multiples of 2^levels; unset: the checkpoint's training size",
    "precision": "fp32 | bf16 | int8 | fp16 (CUDA) | auto",
    "interval_coverage": "nominal coverage in (0, 1) of depth_lower / depth_upper",
    "min_translation": (
        "metres the camera must move since the last estimated frame (else skipped); auto: the spacing "
        f"the checkpoint was trained with, where it records one, else {DEFAULT_MIN_TRANSLATION}"
    ),
    "max_pose_delay": "seconds: largest gap between an image stamp and the poses it is interpolated from",
    "pose_type": "pose (geometry_msgs/PoseStamped on 'pose') | odom (nav_msgs/Odometry on 'odom')",
    "cpu_threads": "auto | a positive number of torch threads",
    "device": "auto | cpu | cuda | cuda:N",
}


class ParameterError(UserError, ValueError):
    """A node parameter with a value it cannot take (the message starts with the parameter)."""


@dataclass(frozen=True)
class NodeParameters:
    """Validated parameters; ``precision`` is the ``Predictor``'s name (``fp32`` -> ``float32``),
    ``device`` the resolved one (``auto`` -> ``cpu`` or ``cuda``)."""

    checkpoint: str
    input_size: tuple[int, int] | None
    precision: str
    interval_coverage: float
    min_translation: float | None  # None: auto (the checkpoint's training spacing)
    max_pose_delay: float
    pose_type: str
    cpu_threads: str | int
    device: str


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _text(name: str, value: object, choices: tuple[str, ...] | None = None) -> str:
    if not isinstance(value, str):
        expected = " | ".join(choices) if choices else "a string"
        raise ParameterError(f"{name}={value!r}: expected {expected}")
    if choices is not None and value not in choices:
        raise ParameterError(f"{name}={value!r}: expected one of {' | '.join(choices)}")
    return value


def _number(name: str, value: object, low: float, high: float, low_open: bool, high_open: bool, unit: str) -> float:
    if not _is_number(value) or not math.isfinite(float(value)):
        raise ParameterError(f"{name}={value!r}: expected a finite number ({unit})")
    x = float(value)
    if (x < low or (low_open and x == low)) or (x > high or (high_open and x == high)):
        interval = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
        raise ParameterError(f"{name}={value!r}: must lie in {interval} ({unit})")
    return x


def _input_size(value: object) -> tuple[int, int] | None:
    if value is not None and not isinstance(value, str | bytes) and hasattr(value, "__iter__"):
        value = list(value)  # rclpy gives integer arrays as array.array
    if value is None or (isinstance(value, list | tuple) and len(value) == 0):
        return None
    if (
        not isinstance(value, list)
        or len(value) != 2
        or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in value)
    ):
        raise ParameterError(
            f"input_size={value!r}: expected [H, W], two positive integers (e.g. input_size:=[384,384])"
        )
    return int(value[0]), int(value[1])


def parse_parameters(values: Mapping[str, object]) -> NodeParameters:
    """Validate the node's parameter values (missing keys take :data:`DEFAULTS`).

    Raises:
        ParameterError: the first bad value, named in the message. The device is checked here
            (``cuda`` where there is none); the checkpoint's existence and the network's constraints
            on ``input_size`` / ``precision`` are checked by :func:`build_predictor`.
    """
    merged = {**DEFAULTS, **{k: v for k, v in values.items() if k in DEFAULTS}}
    checkpoint = merged["checkpoint"]
    if not isinstance(checkpoint, str) or not checkpoint.strip():
        raise ParameterError(
            f"checkpoint={checkpoint!r}: required, the path of an m4depthu checkpoint "
            "(--ros-args -p checkpoint:=best.ckpt)"
        )
    precision = _text("precision", merged["precision"], tuple(PRECISIONS))
    try:
        cpu_threads = parse_cpu_threads(merged["cpu_threads"])
    except CpuThreadsError as error:
        raise ParameterError(
            f"cpu_threads={merged['cpu_threads']!r}: use auto or a positive number of threads"
        ) from error
    device = _text("device", merged["device"])
    try:
        device = str(resolve_device(device))  # "auto" resolved: from_checkpoint loads onto it
    except DeviceError as error:
        raise ParameterError(str(error)) from error
    return NodeParameters(
        checkpoint=checkpoint,
        input_size=_input_size(merged["input_size"]),
        precision=PRECISIONS[precision],
        interval_coverage=_number(
            "interval_coverage", merged["interval_coverage"], 0.0, 1.0, True, True, "a probability"
        ),
        min_translation=None
        if merged["min_translation"] == "auto"
        else _number("min_translation", merged["min_translation"], 0.0, math.inf, False, True, "metres"),
        max_pose_delay=_number("max_pose_delay", merged["max_pose_delay"], 0.0, math.inf, False, True, "seconds"),
        pose_type=_text("pose_type", merged["pose_type"], POSE_TYPES),
        cpu_threads=cpu_threads,
        device=device,
    )


def build_predictor(parameters: NodeParameters) -> Predictor:
    """The ``Predictor`` the parameters describe; problems raise :class:`ParameterError` naming the
    parameter (``checkpoint`` for an unreadable file, ``input_size`` / ``precision`` for values the
    network or this machine cannot take)."""
    from m4depthu.model.checkpoint import CheckpointError  # torch-heavy: only once the values are valid

    try:
        return Predictor.from_checkpoint(
            parameters.checkpoint,
            device=parameters.device,
            input_size=parameters.input_size,
            precision=parameters.precision,
            min_translation=parameters.min_translation,
            interval_coverage=parameters.interval_coverage,
            cpu_threads=parameters.cpu_threads,
        )
    except CheckpointError as error:
        raise ParameterError(f"checkpoint={parameters.checkpoint!r}: {error}") from error
    except ValueError as error:  # the Predictor's messages start with the option at fault
        message = " ".join(str(error).split())
        raise ParameterError(message.replace("precision='float32'", "precision='fp32'")) from error
