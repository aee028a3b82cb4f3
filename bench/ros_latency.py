"""End-to-end latency of the ROS 2 node (image published -> depth received) against
``Predictor.step`` alone, and how many frames a 10 Hz and a 30 Hz camera lose.

    python bench/ros_latency.py [--sizes 384x384,64x64] [--cpu-kind zen3] [--cpu-threads auto]

For each size (network input = image size; 64x64 is the default training run's size), an
untrained network of the default configuration (latency does not depend on the weights) is
saved to a temporary checkpoint, then:

1. ``Predictor.step`` alone is timed in this process (a moving camera, poses given);
2. the node executable (``python -m m4depthu.ros``) runs in a private network namespace
   (``unshare -rn``, loopback only) beside a publisher/subscriber test node in the same
   namespace, which (a) publishes one frame at a time and waits for its depth (latency), then
   (b) publishes at 10 Hz and (c) at 30 Hz for ``--rate-seconds`` each and counts the frames
   that got a depth (the node estimates the newest frame and drops the ones that arrive while
   the network runs).

Writes results/<--name>--<machine>.json; prints the CPU (model and flags) and the load
average first: on a shared machine the figures move with the neighbours' load.
"""

from __future__ import annotations

import argparse
import array
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
REPO = Path(__file__).resolve().parents[1]
FX_FRACTION = 0.8  # focal length as a fraction of the width
SPEED_M_S = 1.0  # forward camera speed


def frame(size: tuple[int, int], index: int) -> np.ndarray:
    """A smooth moving uint8 RGB pattern (H, W, 3)."""
    h, w = size
    y, x = np.mgrid[:h, :w].astype(np.float32)
    channels = [
        127 + 110 * np.sin(0.05 * (x + 3 * index) * (1 + 0.2 * c) + 0.03 * y) * np.cos(0.02 * y - 0.5 * c)
        for c in range(3)
    ]
    return np.round(np.stack(channels, -1)).astype(np.uint8)


def world_from_camera(seconds: float) -> np.ndarray:
    pose = np.eye(4)
    pose[2, 3] = SPEED_M_S * seconds
    return pose


def intrinsics(size: tuple[int, int]) -> tuple[float, float, float, float]:
    h, w = size
    return (FX_FRACTION * w, FX_FRACTION * w, w / 2, h / 2)


def summary(values: list[float]) -> dict:
    ordered = sorted(values)
    if not ordered:
        return {}
    return {
        "median_ms": round(1e3 * statistics.median(ordered), 2),
        "p10_ms": round(1e3 * ordered[int(0.1 * (len(ordered) - 1))], 2),
        "p90_ms": round(1e3 * ordered[int(0.9 * (len(ordered) - 1))], 2),
        "n": len(ordered),
    }


def time_predictor(checkpoint: Path, size: tuple[int, int], frames: int, cpu_threads: str) -> dict:
    from m4depthu.inference import Predictor

    predictor = Predictor.from_checkpoint(checkpoint, device="cpu", cpu_threads=cpu_threads)
    images = [frame(size, i) for i in range(8)]
    seconds = []
    for i in range(frames + 3):
        start = time.perf_counter()
        predictor.step(images[i % 8], intrinsics(size), pose=world_from_camera(i / 10.0))
        if i >= 3:  # the first frames warm the allocator and (auto) the thread governor up
            seconds.append(time.perf_counter() - start)
    return summary(seconds)


# --- inside the network namespace ------------------------------------------------------------------


def inside(args: argparse.Namespace) -> int:
    """Start the node, measure, print one JSON line."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import CameraInfo, Image

    size = tuple(int(v) for v in args.size.split("x"))
    node = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "m4depthu.ros",
            "--ros-args",
            "-p",
            f"checkpoint:={args.checkpoint}",
            "-p",
            "device:=cpu",
            "-p",
            f"cpu_threads:={args.cpu_threads}",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    rclpy.init()
    driver = rclpy.create_node("m4depthu_latency_bench")
    qos = QoSProfile(depth=10)
    image_pub = driver.create_publisher(Image, "image", qos)
    info_pub = driver.create_publisher(CameraInfo, "camera_info", qos)
    pose_pub = driver.create_publisher(PoseStamped, "pose", qos)
    arrived: dict[int, float] = {}
    lock = threading.Lock()

    def on_depth(message):
        now = time.monotonic()
        with lock:
            arrived[message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec] = now

    depth_sub = driver.create_subscription(Image, "depth", on_depth, qos)
    executor = SingleThreadedExecutor()
    executor.add_node(driver)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    images = [frame(size, i) for i in range(8)]
    data = [np.ascontiguousarray(im).tobytes() for im in images]
    fx, fy, cx, cy = intrinsics(size)
    sent: dict[int, float] = {}
    index = [0]

    def publish() -> int:
        i = index[0]
        index[0] += 1
        stamp_ns = 1_000_000_000 + i * 20_000_000  # 50 Hz stamps: the motion per frame does not matter here
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        pose = PoseStamped()
        pose.header.stamp.sec, pose.header.stamp.nanosec = sec, nanosec
        pose.pose.position.z = SPEED_M_S * stamp_ns * 1e-9
        pose.pose.orientation.w = 1.0
        pose_pub.publish(pose)
        image = Image(height=size[0], width=size[1], encoding="rgb8", step=3 * size[1])
        image.header.stamp.sec, image.header.stamp.nanosec = sec, nanosec
        image.header.frame_id = "camera"
        image.data = array.array("B", data[i % 8])
        sent[stamp_ns] = time.monotonic()
        image_pub.publish(image)
        return stamp_ns

    result: dict = {}
    try:
        deadline = time.monotonic() + 120
        while not (
            image_pub.get_subscription_count()
            and pose_pub.get_subscription_count()
            and info_pub.get_subscription_count()
            and depth_sub.get_publisher_count()
        ):
            if time.monotonic() > deadline or node.poll() is not None:
                raise RuntimeError(
                    f"the node did not start: {node.stderr.read() if node.poll() is not None else 'timeout'}"
                )
            time.sleep(0.05)
        info = CameraInfo(width=size[1], height=size[0])
        info.k = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
        info_pub.publish(info)
        time.sleep(0.5)

        # (a) one frame at a time: published -> depth received
        latencies = []
        for i in range(args.latency_frames + 3):
            stamp = publish()
            if i == 0:
                # The trajectory's first frame gets no depth (the node publishes nothing for it):
                # waiting for one would only run into the timeout. Let the node process it.
                time.sleep(1.0)
                continue
            end = time.monotonic() + 60
            while time.monotonic() < end:
                with lock:
                    if stamp in arrived:
                        break
                time.sleep(0.0005)
            if i >= 3:
                with lock:
                    if stamp in arrived:
                        latencies.append(arrived[stamp] - sent[stamp])
        result["latency"] = summary(latencies)

        # (b, c) a camera at a fixed rate
        for rate in (10, 30):
            stamps = []
            start = time.monotonic()
            count = int(round(rate * args.rate_seconds))
            for i in range(count):
                target = start + i / rate
                time.sleep(max(0.0, target - time.monotonic()))
                stamps.append(publish())
            time.sleep(3.0 if size[0] < 256 else 6.0)  # the last frame's estimate
            with lock:
                got = [s for s in stamps if s in arrived]
                lat = [arrived[s] - sent[s] for s in got]
            result[f"camera_{rate}hz"] = {
                "frames_published": count,
                "frames_estimated": len(got),
                "frames_lost": count - len(got),
                "lost_fraction": round(1 - len(got) / count, 3),
                "estimated_per_s": round(len(got) / args.rate_seconds, 2),
                "latency": summary(lat),
            }
            time.sleep(0.5)
    finally:
        node.send_signal(2)
        try:
            node.wait(timeout=30)
        except subprocess.TimeoutExpired:
            node.kill()
        executor.shutdown(timeout_sec=10)
        spinner.join(timeout=10)
        driver.destroy_node()
        rclpy.try_shutdown()
    print("RESULT " + json.dumps(result), flush=True)
    return 0


# --- outside ---------------------------------------------------------------------------------------


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="384x384,64x64")
    parser.add_argument("--name", default="ros_latency", help="suite name of the result file")
    parser.add_argument(
        "--cpu-kind",
        default=None,
        help="a label of the CPU recorded in the results (the file name has the machine slug)",
    )
    parser.add_argument("--cpu-threads", default="auto", help="the node's and the Predictor's cpu_threads")
    parser.add_argument("--predictor-frames", type=int, default=20)
    parser.add_argument("--latency-frames", type=int, default=15)
    parser.add_argument("--rate-seconds", type=float, default=4.0)
    parser.add_argument("--inside", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--checkpoint", help=argparse.SUPPRESS)
    parser.add_argument("--size", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.inside:
        return inside(args)

    from bench_common import describe_cpu, load_average, machine_info, write_result

    from m4depthu.model import M4DepthU
    from m4depthu.model.checkpoint import save_network

    info = machine_info()
    print(f"CPU: {describe_cpu(info)}, {info['cpus_visible']} CPUs visible; load average {load_average()}", flush=True)
    payload = {
        "machine": info,
        "network": "untrained, default configuration (M4DepthU(), relative uncertainty)",
        "cpu_threads": args.cpu_threads,
        "cpu_kind": args.cpu_kind,
        "sizes": {},
    }
    env = {
        **os.environ,
        "ROS_DOMAIN_ID": str(os.getpid() % 100 + 1),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "PYTHONPATH": os.pathsep.join([str(REPO / "src"), os.environ.get("PYTHONPATH", "")]),
    }
    with tempfile.TemporaryDirectory() as folder:
        for text in args.sizes.split(","):
            size = tuple(int(v) for v in text.split("x"))
            checkpoint = Path(folder) / f"untrained_{text}.ckpt"
            save_network(M4DepthU(uncertainty_mode="relative"), checkpoint, extra={"input_size": list(size)})
            entry = {"load_average_before": load_average()}
            entry["predictor_step"] = time_predictor(checkpoint, size, args.predictor_frames, args.cpu_threads)
            print(f"{text}: Predictor.step {entry['predictor_step']}", flush=True)
            inner = (
                f'ip link set lo up && exec "{sys.executable}" "{Path(__file__).resolve()}" --inside '
                f'--checkpoint "{checkpoint}" --size {text} --cpu-threads {args.cpu_threads} '
                f'--latency-frames {args.latency_frames} --rate-seconds {args.rate_seconds}'
            )
            run = subprocess.run(
                ["unshare", "-rn", "sh", "-c", inner], env=env, capture_output=True, text=True, timeout=900
            )
            line = next((ln for ln in run.stdout.splitlines() if ln.startswith("RESULT ")), None)
            if line is None:
                raise SystemExit(f"the ROS part failed ({run.returncode}): {run.stderr[-2000:]}")
            entry.update(json.loads(line[len("RESULT ") :]))
            entry["load_average_after"] = load_average()
            print(f"{text}: node {json.dumps({k: v for k, v in entry.items() if k != 'predictor_step'})}", flush=True)
            payload["sizes"][text] = entry
    path = write_result(args.name, payload)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
