"""``DepthNode``: the rclpy node (topics and behaviour: docs/ros.md).

Threads: the executor runs the subscriptions and the diagnostics timer (short callbacks: convert,
check, associate); one worker thread runs the network, one frame at a time, on the newest complete
frame (:mod:`m4depthu.ros.frame_scheduler`). Every frame received ends in exactly one counter:
estimated, first of a trajectory, dropped, or skipped with a cause.
"""

from __future__ import annotations

import threading
import time
import traceback
from collections import Counter

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image

from m4depthu.poses.association import PoseAssociationError, PoseBuffer
from m4depthu.ros.camera_info import CameraInfoError, intrinsics_for_image
from m4depthu.ros.frame_scheduler import Frame, FrameScheduler, Outcome
from m4depthu.ros.image_conversion import ImageConversionError, fill_float_image, image_to_rgb
from m4depthu.ros.parameters import DEFAULTS, DESCRIPTIONS, ParameterError, build_predictor, parse_parameters
from m4depthu.ros.pose_messages import pose_from_message, stamp_seconds
from m4depthu.ros.throttle import Throttle

NODE_NAME = "m4depthu"
OUTPUT_TOPICS: tuple[str, ...] = ("depth", "depth_uncertainty", "depth_lower", "depth_upper")
#: Why a frame got no estimate (diagnostics ``skipped_<cause>``); the first four are bad input.
SKIP_CAUSES: tuple[str, ...] = (
    "unsupported_encoding",
    "bad_image",
    "camera_info_size",
    "bad_camera_info",
    "bad_pose",
    "no_camera_info",
    "no_pose",
    "no_translation",
    "non_finite_output",
    "error",
)
BAD_INPUT_CAUSES = frozenset({"unsupported_encoding", "bad_image", "camera_info_size", "bad_camera_info", "bad_pose"})
WARNING_PERIOD_S = 10.0
DIAGNOSTICS_PERIOD_S = 1.0
#: Poses may come much faster than images: a deeper history than the sensor-data profile's 5.
POSE_QUEUE_DEPTH = 100


class DepthNode(Node):
    """Depth, uncertainty and depth interval of each estimated camera frame.

    Raises:
        ParameterError: a bad parameter (logged as one line first); nothing is subscribed then.
    """

    def __init__(self, node_name: str = NODE_NAME, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        for name, default in DEFAULTS.items():
            self.declare_parameter(
                name, default, ParameterDescriptor(description=DESCRIPTIONS[name], dynamic_typing=True, read_only=True)
            )
        try:
            self.parameters = parse_parameters({name: self.get_parameter(name).value for name in DEFAULTS})
            self.predictor = build_predictor(self.parameters)
        except ParameterError as error:
            self.get_logger().error(" ".join(str(error).split()))
            self.destroy_node()
            raise
        self._lock = threading.Condition()
        self._scheduler = FrameScheduler(PoseBuffer(self.parameters.max_pose_delay), self.parameters.max_pose_delay)
        self._counts: Counter[str] = Counter()
        self._period: Counter[str] = Counter()  # since the last diagnostics message
        self._latencies: list[float] = []
        self._steps: list[float] = []
        self._busy = False
        self._stopping = False
        self._last_estimated_stamp: float | None = None
        self._camera_info: CameraInfo | None = None
        self._throttle = Throttle(WARNING_PERIOD_S)

        self._outputs = {topic: self.create_publisher(Image, topic, 10) for topic in OUTPUT_TOPICS}
        self._diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        pose_qos = QoSProfile(
            depth=POSE_QUEUE_DEPTH,
            reliability=qos_profile_sensor_data.reliability,
            durability=qos_profile_sensor_data.durability,
            history=qos_profile_sensor_data.history,
        )
        pose_type, pose_message = ("pose", PoseStamped) if self.parameters.pose_type == "pose" else ("odom", Odometry)
        self.create_subscription(CameraInfo, "camera_info", self._on_camera_info, qos_profile_sensor_data)
        self.create_subscription(pose_message, pose_type, self._on_pose, pose_qos)
        self.create_subscription(Image, "image", self._on_image, qos_profile_sensor_data)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)
        self._worker = threading.Thread(target=self._run_worker, name="m4depthu-inference", daemon=True)
        self._worker.start()
        p = self.predictor
        self.get_logger().info(
            f"{self.parameters.checkpoint}: {p.uncertainty_mode} network at {p.input_size[0]}x{p.input_size[1]}, "
            f"{p.precision} on {p.device}; image {self.resolve_topic_name('image')}, pose "
            f"{self.resolve_topic_name(pose_type)} ({pose_message.__name__}), "
            f"camera_info {self.resolve_topic_name('camera_info')}"
        )
        if not p.calibrated:
            self.get_logger().warning(
                "the checkpoint carries no uncertainty calibration: depth_lower / depth_upper are the raw model's "
                "intervals, too wide by design after a beta < 1 loss (eval.py calibrate=true fits one)"
            )

    # --- callbacks (executor thread) -------------------------------------------------------------

    def _on_camera_info(self, message: CameraInfo) -> None:
        self._camera_info = message

    def _on_pose(self, message) -> None:
        stamp = stamp_seconds(message.header.stamp)
        with self._lock:
            self._counts["poses_received"] += 1
            try:
                _, pose = pose_from_message(message, self.parameters.pose_type)
                outcomes = self._scheduler.add_pose(stamp, pose)
            except PoseAssociationError as error:
                self._counts["poses_rejected"] += 1
                self._scheduler.reject_pose(stamp)
                self._warn("bad_pose", f"pose refused: {error}")
                return
            self._record(outcomes)
            self._lock.notify_all()

    def _on_image(self, message: Image) -> None:
        received = time.monotonic()
        stamp = stamp_seconds(message.header.stamp)
        with self._lock:
            self._counts["received"] += 1
            self._period["received"] += 1
        try:
            rgb = image_to_rgb(message)
            info = self._camera_info
            if info is None:
                raise CameraInfoError("no_camera_info", "no camera_info received yet")
            intrinsics = intrinsics_for_image(info, message.width, message.height)
        except (ImageConversionError, CameraInfoError) as error:
            with self._lock:
                self._skip(error.cause, stamp, str(error))
            return
        with self._lock:
            self._record(self._scheduler.add_frame(Frame(stamp, message.header, rgb, intrinsics, received)))
            self._lock.notify_all()

    # --- the network (worker thread) -------------------------------------------------------------

    def _run_worker(self) -> None:
        while True:
            with self._lock:
                while True:
                    if self._stopping:
                        return
                    self._record(self._scheduler.expire(time.monotonic()))
                    frame = self._scheduler.take()
                    if frame is not None:
                        self._busy = True
                        break
                    deadline = self._scheduler.next_deadline()
                    self._lock.wait(0.5 if deadline is None else min(0.5, max(0.0, deadline - time.monotonic())))
            try:
                self._estimate(frame)  # clears _busy when it counts the frame
            except Exception:  # noqa: BLE001 - a frame must never stop the node
                with self._lock:
                    if self._busy:
                        self._busy = False
                        self._skip("error", frame.stamp, traceback.format_exc().strip())

    def _estimate(self, frame: Frame) -> None:
        new_trajectory = self._last_estimated_stamp is not None and frame.stamp < self._last_estimated_stamp
        start = time.perf_counter()
        result = self.predictor.step(frame.image, frame.intrinsics, pose=frame.pose, new_trajectory=new_trajectory)
        seconds = time.perf_counter() - start
        if result.status in ("ok", "first_frame"):
            self._last_estimated_stamp = frame.stamp
        if result.valid:
            for topic, values in zip(
                OUTPUT_TOPICS, (result.depth, result.uncertainty, result.depth_lower, result.depth_upper)
            ):
                self._outputs[topic].publish(fill_float_image(Image(), values, frame.header))
        with self._lock:
            self._busy = False  # counted below, in the same critical section: the counters always add up
            self._steps.append(seconds)
            if result.valid:
                self._counts["estimated"] += 1
                self._period["estimated"] += 1
                self._latencies.append(time.monotonic() - frame.received)
            elif result.status == "first_frame":
                self._counts["trajectory_start"] += 1
            else:
                self._skip(
                    result.status,
                    frame.stamp,
                    {
                        "no_translation": f"the camera moved less than "
                        f"min_translation={self.predictor.min_translation} m "
                        "since the last estimated frame",
                        "non_finite_output": "the network produced NaN/inf",
                    }.get(result.status, result.status),
                )

    # --- bookkeeping (under the lock) ------------------------------------------------------------

    def _record(self, outcomes: list[Outcome]) -> None:
        for outcome in outcomes:
            if outcome.kind == "dropped":
                self._counts["dropped"] += 1
                self._period["dropped"] += 1
            else:
                self._skip(outcome.cause, outcome.frame.stamp, outcome.reason)

    def _skip(self, cause: str, stamp: float, reason: str) -> None:
        self._counts[f"skipped_{cause}"] += 1
        self._period[f"skipped_{cause}"] += 1
        if cause in BAD_INPUT_CAUSES or cause in ("no_camera_info", "no_pose", "non_finite_output", "error"):
            self._warn(cause, f"frame stamped {stamp:.6f} skipped ({cause}): {reason}")

    def _warn(self, cause: str, text: str) -> None:
        if self._throttle.ready(cause):
            log = self.get_logger().error if cause == "error" else self.get_logger().warning
            log(f"{text} [at most one message per {WARNING_PERIOD_S:g} s for {cause}; /diagnostics counts every frame]")

    def _publish_diagnostics(self) -> None:
        with self._lock:
            counts, period = Counter(self._counts), self._period
            latencies, steps = self._latencies, self._steps
            self._period, self._latencies, self._steps = Counter(), [], []
            held = self._scheduler.held + int(self._busy)
            restarts = self._scheduler.restarts
        skipped = {cause: counts[f"skipped_{cause}"] for cause in SKIP_CAUSES}
        values = {
            "frames_received": counts["received"],
            "frames_estimated": counts["estimated"],
            "frames_trajectory_start": counts["trajectory_start"],
            "frames_dropped": counts["dropped"],
            "frames_skipped": sum(skipped.values()),
            **{f"skipped_{cause}": n for cause, n in skipped.items()},
            "frames_in_progress": held,
            "poses_received": counts["poses_received"],
            "poses_rejected": counts["poses_rejected"],
            "stream_restarts": restarts,
            "estimated_per_s": f"{period['estimated'] / DIAGNOSTICS_PERIOD_S:.2f}",
            "latency_ms_mean": f"{1e3 * np.mean(latencies):.2f}" if latencies else "",
            "latency_ms_max": f"{1e3 * np.max(latencies):.2f}" if latencies else "",
            "inference_ms_mean": f"{1e3 * np.mean(steps):.2f}" if steps else "",
            "device": str(self.predictor.device),
            "precision": self.predictor.precision,
            "input_size": f"{self.predictor.input_size[0]}x{self.predictor.input_size[1]}",
        }
        bad = {cause: period[f"skipped_{cause}"] for cause in SKIP_CAUSES if period[f"skipped_{cause}"]}
        status = DiagnosticStatus(name=f"{self.get_name()}: depth estimation", hardware_id=str(self.predictor.device))
        if period["skipped_error"]:
            status.level, status.message = DiagnosticStatus.ERROR, "internal errors: " + _summary(bad)
        elif any(cause in BAD_INPUT_CAUSES for cause in bad) or (
            period["received"] and not period["estimated"] and not held
        ):
            status.level, status.message = (
                DiagnosticStatus.WARN,
                ("skipped: " + _summary(bad)) if bad else "no frame estimated",
            )
        else:
            status.level = DiagnosticStatus.OK
            status.message = "no image received" if not period["received"] else "ok"
        status.values = [KeyValue(key=key, value=str(value)) for key, value in values.items()]
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [status]
        self._diagnostics.publish(array)

    def stop(self) -> None:
        """Stop the worker (after the frame it is estimating)."""
        with self._lock:
            self._stopping = True
            self._lock.notify_all()
        self._worker.join(timeout=30.0)


def _summary(causes: dict[str, int]) -> str:
    return ", ".join(f"{cause} {n}" for cause, n in causes.items()) or "none"
