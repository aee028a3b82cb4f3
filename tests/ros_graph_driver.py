"""Drives the real ``m4depthu-ros`` node in a ROS 2 graph and records what it publishes.

Run inside a private network namespace (tests/test_ros_graph.py does:
``unshare -rn sh -c 'ip link set lo up; python tests/ros_graph_driver.py CHECKPOINT OUT'``).
It starts the node (``python -m m4depthu.ros``), plays the scenarios of :func:`scenarios` against
it with a test node, and pickles to OUT: every image the node published, a diagnostics snapshot
after each scenario, the node's log and exit status, and the runs with bad parameters. Then a
second, short node session with ``pose_type:=odom`` (:data:`ODOM_NODE_PARAMETERS`) plays
:func:`odom_scenario` (OUT's ``odom_session``: its images, snapshot, diagnostics, log and exit status).

The scenarios are plain data (importable without rclpy): the test recomputes the expected maps
with ``Predictor.step`` from the same images, intrinsics and poses.
"""

from __future__ import annotations

import pickle
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np

HEIGHT, WIDTH = 40, 48  # not the network's 32x32: the node resizes, as Predictor does
K = (40.0, 42.0, 23.5, 19.5)  # fx, fy, cx, cy
FRAME_PERIOD_NS = 100_000_000  # 10 Hz stamps
# max_pose_delay: under the 0.1 s between frames (a pose 0.1 s away is too far), and as long as
# possible since it also bounds how long a frame waits for the pose after it on a busy machine.
NODE_PARAMETERS = ["cpu_threads:=1", "device:=cpu", "max_pose_delay:=0.09", "min_translation:=0.001"]
#: The second node session's extra parameters: nav_msgs/Odometry poses on ``odom``.
ODOM_NODE_PARAMETERS = ["pose_type:=odom"]
#: Runs with a bad parameter: one refused by the parsing, one by the network (the parsing of every
#: parameter, the required checkpoint's included, is tested without ROS in test_ros_parameters.py).
BAD_PARAMETER_RUNS: dict[str, list[str]] = {
    "interval_coverage": ["checkpoint:={checkpoint}", "interval_coverage:=1.5"],
    "input_size": ["checkpoint:={checkpoint}", "input_size:=[30,32]"],
}


# --- scenario data (no rclpy) -----------------------------------------------------------------------


def rgb_image(seed: int, t: int) -> np.ndarray:
    """A smooth moving uint8 RGB pattern (HEIGHT, WIDTH, 3)."""
    y, x = np.mgrid[:HEIGHT, :WIDTH].astype(np.float64)
    channels = [
        127 + 110 * np.sin(0.17 * (x + 2.5 * t + seed) * (1 + 0.2 * c) + 0.08 * y) * np.cos(0.06 * y - 0.5 * c + seed)
        for c in range(3)
    ]
    return np.round(np.stack(channels, -1)).astype(np.uint8)


def trajectory_pose(seed: int, seconds: float) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """Position (m) and unit quaternion (x, y, z, w) at ``seconds`` of a smooth forward trajectory."""
    s = seconds % 100.0
    position = (0.1 * seed + 0.4 * s, -0.15 * s, 2.5 * s)
    half = np.array([0.05 * s, 0.2 * s + 0.1 * seed, -0.03 * s]) / 2  # small rotation vector / 2
    angle = np.linalg.norm(half)
    axis = half / angle if angle > 0 else np.array([1.0, 0.0, 0.0])
    q = (*(np.sin(angle) * axis), np.cos(angle))
    return tuple(float(v) for v in position), tuple(float(v) for v in q)


def encode(rgb: np.ndarray, encoding: str, padding: int = 0) -> tuple[bytes, int]:
    """(data, step) of an RGB uint8/float32 image in ``encoding`` (rows padded by ``padding`` bytes)."""
    if encoding in ("rgb8", "32FC3"):
        pixels = rgb
    elif encoding == "bgr8":
        pixels = rgb[:, :, ::-1]
    elif encoding == "rgba8":
        pixels = np.concatenate([rgb, np.full(rgb.shape[:2] + (1,), 200, np.uint8)], -1)
    elif encoding == "bgra8":
        pixels = np.concatenate([rgb[:, :, ::-1], np.full(rgb.shape[:2] + (1,), 7, np.uint8)], -1)
    elif encoding == "mono8":
        pixels = rgb[:, :, :1]
    else:  # an unsupported encoding: any bytes
        pixels = rgb[:, :, :2]
    rows = np.ascontiguousarray(pixels).reshape(rgb.shape[0], -1).view(np.uint8)
    rows = np.concatenate([rows, np.zeros((rows.shape[0], padding), np.uint8)], 1)
    return rows.tobytes(), rows.shape[1]


@dataclass
class ImageSpec:
    """One image the driver publishes; ``rgb`` is what Predictor.step gets for it."""

    stamp_ns: int
    encoding: str
    data: bytes
    step: int
    rgb: np.ndarray
    frame_id: str
    published: bool = True  # an estimate is expected for it (waited for)


@dataclass
class Scenario:
    """Actions: ("camera_info", width, height) | ("pose", stamp_ns, position, quaternion_xyzw) (a
    geometry_msgs/PoseStamped on ``pose``) | ("odom", stamp_ns, position, quaternion_xyzw) (a
    nav_msgs/Odometry on ``odom``, in its pose.pose) | ("image", ImageSpec) | ("wait_output", stamp_ns)
    (until the node published the 4 maps of that stamp) | ("sleep", seconds) | ("burst", seconds after
    each image; sleeps are skipped from there on) | ("wait_all",) (until the node published nothing for
    1 s)."""

    name: str
    actions: list[tuple] = field(default_factory=list)

    def images(self) -> list[ImageSpec]:
        return [a[1] for a in self.actions if a[0] == "image"]


def _stamp(base_s: int, index: int, offset_ns: int = 0) -> int:
    return base_s * 1_000_000_000 + index * FRAME_PERIOD_NS + offset_ns


def _frame(
    scenario: Scenario,
    seed: int,
    base_s: int,
    index: int,
    encoding: str = "rgb8",
    padding: int = 0,
    published: bool = True,
    pose: bool = True,
    rgb: np.ndarray | None = None,
    offset_ns: int = 0,
    pose_seconds: float | None = None,
) -> ImageSpec:
    """Append an image (and, with ``pose``, its pose at its stamp, or at ``pose_seconds``, before it)."""
    stamp = _stamp(base_s, index, offset_ns)
    rgb = rgb_image(seed, index) if rgb is None else rgb
    if encoding == "mono8":
        rgb = np.repeat(rgb[:, :, :1], 3, axis=2)
    data, step = encode(rgb, encoding, padding)
    spec = ImageSpec(stamp, encoding, data, step, rgb, f"camera_{scenario.name}", published)
    if pose:
        seconds = stamp * 1e-9 if pose_seconds is None else pose_seconds
        scenario.actions.append(("pose", stamp, *trajectory_pose(seed, seconds)))
    scenario.actions.append(("image", spec))
    # Waiting for the estimate (or, without one, long enough for the network to take the frame) keeps
    # the pace one the node follows: a frame arriving before the previous one was taken replaces it.
    scenario.actions.append(("wait_output", stamp) if published else ("sleep", 0.3))
    return spec


def scenarios() -> list[Scenario]:
    """The scenarios, in the order they run. Each starts at an earlier stamp than the previous one
    (a stream restart), hence with a new trajectory."""
    out = []

    missing = Scenario("missing_camera_info")  # first: no camera_info has been published yet
    for i in range(3):
        _frame(missing, 0, 1000, i, published=False)
    out.append(missing)

    exact = Scenario("exact")  # poses at the images' stamps; every encoding; a padded row step
    exact.actions.append(("camera_info", WIDTH, HEIGHT))
    for i, (encoding, padding) in enumerate(
        [("rgb8", 0), ("bgr8", 0), ("rgba8", 0), ("bgra8", 0), ("mono8", 0), ("rgb8", 8)]
    ):
        _frame(exact, 1, 900, i, encoding, padding, published=i > 0)
    out.append(exact)

    interpolated = Scenario("interpolated")  # poses 20 ms before and 15 ms after each image, none at it
    for i in range(6):
        stamp = _stamp(800, i)
        interpolated.actions.append(("pose", stamp - 20_000_000, *trajectory_pose(2, (stamp - 20_000_000) * 1e-9)))
        _frame(interpolated, 2, 800, i, published=i > 0, pose=False)
        after = ("pose", stamp + 15_000_000, *trajectory_pose(2, (stamp + 15_000_000) * 1e-9))
        interpolated.actions.insert(len(interpolated.actions) - 1, after)  # before waiting for the estimate
    out.append(interpolated)

    bad = Scenario("bad_input")
    _frame(bad, 3, 700, 0, published=False)
    _frame(bad, 3, 700, 1)
    _frame(bad, 3, 700, 2, encoding="yuv422", published=False)
    _frame(bad, 3, 700, 3)
    bad.actions.append(("camera_info", WIDTH + 2, HEIGHT))
    _frame(bad, 3, 700, 4, published=False)
    bad.actions.append(("camera_info", WIDTH, HEIGHT))
    _frame(bad, 3, 700, 5, encoding="32FC3", rgb=rgb_image(3, 5).astype(np.float32) / 255.0)
    bad.actions.append(("pose", _stamp(700, 6), (float("nan"), 0.0, 1.0), (0.0, 0.0, 0.0, 1.0)))
    _frame(bad, 3, 700, 6, published=False, pose=False)  # it waits max_pose_delay for a pose, then is skipped
    _frame(bad, 3, 700, 7)
    position, _ = trajectory_pose(3, _stamp(700, 8) * 1e-9)
    bad.actions.append(("pose", _stamp(700, 8), position, (0.0, 0.0, 0.3, 1.0)))  # norm 1.04
    _frame(bad, 3, 700, 8, published=False, pose=False)
    _frame(bad, 3, 700, 9)
    nan_image = rgb_image(3, 10).astype(np.float32) / 255.0
    nan_image[5, 7, 1] = np.nan
    _frame(bad, 3, 700, 10, encoding="32FC3", rgb=nan_image, published=False)
    _frame(bad, 3, 700, 11)
    _frame(bad, 3, 700, 12, published=False, pose_seconds=_stamp(700, 11) * 1e-9)  # frame 11's pose: no translation
    _frame(bad, 3, 700, 13)
    out.append(bad)

    restart = Scenario("restart")  # a run, then a second run stamped earlier than its last frame
    for i in range(4):
        _frame(restart, 4, 600, i, published=i > 0)
    for i in range(4):  # stamped between the first run's frames: only the restart rule separates the runs
        _frame(restart, 5, 600, i, published=i > 0, offset_ns=50_000_000)
    out.append(restart)

    dropped = Scenario("dropped")  # a first frame, then 40 frames at 200 Hz: faster than the network
    _frame(dropped, 6, 500, 0, published=False)
    dropped.actions.append(("burst", 0.005))
    for i in range(1, 41):
        _frame(dropped, 6, 500, i, published=False)
    dropped.actions.append(("wait_all",))
    out.append(dropped)
    return out


def odom_scenario() -> Scenario:
    """The second node session's (``pose_type:=odom``): Odometry poses on ``odom`` at the images'
    stamps and, before each, a PoseStamped on ``pose`` at the same stamp but of another, three times
    faster trajectory, which the node must not read."""
    odom = Scenario("odom")
    odom.actions.append(("camera_info", WIDTH, HEIGHT))
    for i in range(4):
        stamp = _stamp(400, i)
        odom.actions.append(("pose", stamp, *trajectory_pose(8, 3 * stamp * 1e-9)))
        odom.actions.append(("odom", stamp, *trajectory_pose(7, stamp * 1e-9)))
        _frame(odom, 7, 400, i, published=i > 0, pose=False)
    return odom


# --- the ROS 2 side ---------------------------------------------------------------------------------


def _run_bad_parameters(checkpoint: str) -> dict[str, subprocess.Popen]:
    runs = {}
    for name, parameters in BAD_PARAMETER_RUNS.items():
        args = [sys.executable, "-m", "m4depthu.ros", "--ros-args"]
        for p in parameters:
            args += ["-p", p.format(checkpoint=checkpoint)]
        runs[name] = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    return runs


def main(checkpoint: str, out_path: str) -> int:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import CameraInfo, Image

    started = time.monotonic()
    bad_runs = _run_bad_parameters(checkpoint)
    nodes: dict[str, tuple[subprocess.Popen, object, str]] = {}  # session: (process, log, log path), while running

    def start_node(session: str, extra: list[str]) -> subprocess.Popen:
        log_path = out_path + (".node.log" if session == "main" else f".{session}.node.log")
        log = open(log_path, "w")
        node_args = [sys.executable, "-m", "m4depthu.ros", "--ros-args", "-p", f"checkpoint:={checkpoint}"]
        for p in NODE_PARAMETERS + extra:
            node_args += ["-p", p]
        process = subprocess.Popen(node_args, stdout=log, stderr=subprocess.STDOUT)
        nodes[session] = (process, log, log_path)
        return process

    def stop_node(session: str) -> tuple[int | str, str]:
        """(exit status, log) of a session's node after a SIGINT (a clean shutdown)."""
        process, log, log_path = nodes.pop(session)
        process.send_signal(2)
        try:
            returncode: int | str = process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
            returncode = "killed"
        log.close()
        with open(log_path) as f:
            return returncode, f.read()

    process = start_node("main", [])

    rclpy.init()
    driver = rclpy.create_node("m4depthu_test_driver")
    reliable = QoSProfile(depth=200)
    image_pub = driver.create_publisher(Image, "image", reliable)
    info_pub = driver.create_publisher(CameraInfo, "camera_info", reliable)
    pose_pub = driver.create_publisher(PoseStamped, "pose", reliable)
    odom_pub = driver.create_publisher(Odometry, "odom", reliable)
    lock = threading.Lock()
    session = ["main"]  # the session whose node is running: tags what is received
    received: list[dict] = []
    diagnostics: list[tuple[float, dict, str]] = []

    def on_output(topic):
        def callback(message):
            with lock:
                received.append(
                    {
                        "topic": topic,
                        "stamp_ns": message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec,
                        "frame_id": message.header.frame_id,
                        "encoding": message.encoding,
                        "height": message.height,
                        "width": message.width,
                        "step": message.step,
                        "is_bigendian": message.is_bigendian,
                        "data": bytes(message.data),
                        "time": time.time(),
                        "session": session[0],
                    }
                )

        return callback

    def on_diagnostics(message):
        values = {kv.key: kv.value for status in message.status for kv in status.values}
        levels = [
            int.from_bytes(status.level, "little") if isinstance(status.level, bytes) else int(status.level)
            for status in message.status
        ]
        stamp = message.header.stamp.sec + 1e-9 * message.header.stamp.nanosec
        with lock:
            diagnostics.append(
                (
                    stamp,
                    {
                        **values,
                        "_level": max(levels),
                        "_message": message.status[0].message,
                        "_name": message.status[0].name,
                    },
                    session[0],
                )
            )

    outputs = [
        driver.create_subscription(Image, topic, on_output(topic), reliable)
        for topic in ("depth", "depth_uncertainty", "depth_lower", "depth_upper")
    ]
    subscriptions = outputs + [driver.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 50)]
    executor = SingleThreadedExecutor()
    executor.add_node(driver)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()

    def join(process, publishers) -> None:
        """Until the node subscribed to every one of ``publishers`` and publishes every output."""
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and process.poll() is None:
            matched = all(p.get_subscription_count() > 0 for p in publishers) and all(
                s.get_publisher_count() > 0 for s in subscriptions
            )
            if matched:
                break
            time.sleep(0.05)
        else:
            raise RuntimeError(f"the node did not join the graph (exit status {process.poll()})")
        time.sleep(0.3)  # let the new matches settle before the first message

    def header(stamp_ns, frame_id):
        from std_msgs.msg import Header

        h = Header(frame_id=frame_id)
        h.stamp.sec, h.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        return h

    def wait_for(stamp_ns, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with lock:
                if sum(r["stamp_ns"] == stamp_ns for r in received) >= 4:
                    return True
            time.sleep(0.002)
        return False

    def play(scenario: Scenario) -> dict:
        """Its actions, then {"diagnostics": a snapshot once the node settled, "seconds": ...}."""
        begun = time.monotonic()
        burst = None
        for action in scenario.actions:
            kind = action[0]
            if kind == "camera_info":
                info = CameraInfo(width=action[1], height=action[2])
                info.header.frame_id = f"camera_{scenario.name}"
                info.k = [K[0], 0.0, K[2], 0.0, K[1], K[3], 0.0, 0.0, 1.0]
                info_pub.publish(info)
                time.sleep(0.1)  # camera_info and image are separate topics: keep their order
            elif kind in ("pose", "odom"):
                if kind == "pose":
                    message = PoseStamped(header=header(action[1], "world"))
                    pose = message.pose
                else:
                    message = Odometry(header=header(action[1], "world"), child_frame_id=f"camera_{scenario.name}")
                    pose = message.pose.pose
                pose.position.x, pose.position.y, pose.position.z = action[2]
                o = pose.orientation
                o.x, o.y, o.z, o.w = action[3]
                (pose_pub if kind == "pose" else odom_pub).publish(message)
                time.sleep(0.005 if burst is None else 0.0)  # the pose first, then its image
            elif kind == "image":
                spec = action[1]
                message = Image(
                    header=header(spec.stamp_ns, spec.frame_id),
                    height=HEIGHT,
                    width=WIDTH,
                    encoding=spec.encoding,
                    step=spec.step,
                )
                message.data = spec.data
                image_pub.publish(message)
                if burst is not None:
                    time.sleep(burst)
            elif kind == "wait_output":
                if not wait_for(action[1], 10.0):
                    result["errors"].append(f"{scenario.name}: no estimate for stamp {action[1]}")
            elif kind == "sleep" and burst is None:
                time.sleep(action[1])
            elif kind == "burst":
                burst = action[1]
            elif kind == "wait_all":
                quiet_since = time.monotonic()
                last = len(received)
                while time.monotonic() - quiet_since < 1.0:
                    time.sleep(0.05)
                    with lock:
                        if len(received) != last:
                            last, quiet_since = len(received), time.monotonic()
        time.sleep(0.3)
        settled = time.time()
        end = time.monotonic() + 5
        snapshot = None
        while time.monotonic() < end and snapshot is None:
            time.sleep(0.05)
            with lock:
                snapshot = next((d for s, d, _ in diagnostics if s >= settled), None)
        return {"diagnostics": snapshot, "seconds": time.monotonic() - begun}

    result: dict = {"scenarios": {}, "errors": []}
    odom_session: dict = {}
    result["odom_session"] = odom_session
    try:
        join(process, (image_pub, info_pub, pose_pub))
        result["startup_s"] = time.monotonic() - started
        for scenario in scenarios():
            result["scenarios"][scenario.name] = play(scenario)
        result["node_returncode"], result["node_log"] = stop_node("main")

        # The second session: the first node left the graph, then one with pose_type:=odom joins it.
        odom_started = time.monotonic()
        deadline = time.monotonic() + 10
        while (
            image_pub.get_subscription_count()
            or any(s.get_publisher_count() for s in outputs)
            or pose_pub.get_subscription_count()
        ):
            if time.monotonic() > deadline:
                raise RuntimeError("the first node's subscriptions and publishers stay in the graph after it exited")
            time.sleep(0.02)
        with lock:
            session[0] = "odom"
        odom_process = start_node("odom", ODOM_NODE_PARAMETERS)
        join(odom_process, (image_pub, info_pub, odom_pub))
        odom_session["startup_s"] = time.monotonic() - odom_started
        odom_session["subscribers"] = {
            "pose": pose_pub.get_subscription_count(),
            "odom": odom_pub.get_subscription_count(),
        }
        odom_session["scenario"] = play(odom_scenario())  # as result["scenarios"][name]
        odom_session["returncode"], odom_session["node_log"] = stop_node("odom")
    except Exception as error:  # noqa: BLE001 - reported to the test
        result["errors"].append(f"{type(error).__name__}: {error}")
    finally:
        for name, record, key in (("main", result, "node_returncode"), ("odom", odom_session, "returncode")):
            if name in nodes:  # after an error
                record[key], record["node_log"] = stop_node(name)
        result["bad_parameters"] = {}
        for name, run in bad_runs.items():
            output, _ = run.communicate(timeout=60)
            result["bad_parameters"][name] = {"returncode": run.returncode, "output": output}
        executor.shutdown(timeout_sec=10)  # the spinning thread returns
        spinner.join(timeout=10)
        driver.destroy_node()
        rclpy.try_shutdown()
    with lock:
        result["received"] = [r for r in received if r["session"] == "main"]
        result["diagnostics"] = [(s, d) for s, d, tag in diagnostics if tag == "main"]
        odom_session["received"] = [r for r in received if r["session"] == "odom"]
        odom_session["diagnostics"] = [(s, d) for s, d, tag in diagnostics if tag == "odom"]
    result["total_s"] = time.monotonic() - started
    with open(out_path, "wb") as f:
        pickle.dump(result, f)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2]))
