"""The ROS 2 node in a real ROS 2 graph: the node executable and a test node in a private network
namespace (``unshare -rn``, loopback only, its own ROS_DOMAIN_ID).

One session (tests/ros_graph_driver.py) starts ``python -m m4depthu.ros`` once and plays every
scenario, then a second, short one with ``pose_type:=odom``; the tests compare what they published
with ``Predictor.step`` on the same images, intrinsics and poses (bit for bit: both run with one CPU
thread).
"""

from __future__ import annotations

import importlib.util
import os
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from m4depthu.inference import Predictor
from m4depthu.model.checkpoint import save_network
from m4depthu.poses.association import pose_from_position_quaternion
from m4depthu.poses.rigid import make_pose
from tests import helpers
from tests import ros_graph_driver as driver

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]


def _namespace_problem() -> str | None:
    if importlib.util.find_spec("rclpy") is None:
        return 'rclpy is not importable (pip install -e ".[ros]", or source a ROS 2 installation)'
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return "unshare or ip (util-linux, iproute2) is missing: no private network namespace for DDS"
    probe = subprocess.run(["unshare", "-rn", "sh", "-c", "ip link set lo up"], capture_output=True, text=True)
    if probe.returncode != 0:
        return (
            f"unshare -rn is not permitted here ({probe.stderr.strip() or probe.returncode}): DDS tests need a "
            "private network"
        )
    return None


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    problem = _namespace_problem()
    if problem:
        pytest.skip(problem)
    folder = tmp_path_factory.mktemp("ros")
    checkpoint = folder / "tiny.ckpt"
    save_network(helpers.tiny_net(4), checkpoint, extra={"input_size": [32, 32]})
    out = folder / "session.pkl"
    env = {
        **os.environ,
        "ROS_DOMAIN_ID": str(os.getpid() % 100 + 1),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
    }
    command = (
        f'ip link set lo up && exec "{sys.executable}" '
        f'"{REPO / "tests" / "ros_graph_driver.py"}" "{checkpoint}" "{out}"'
    )
    run = subprocess.run(["unshare", "-rn", "sh", "-c", command], env=env, capture_output=True, text=True, timeout=400)
    assert run.returncode == 0 and out.is_file(), f"driver failed ({run.returncode}): {run.stderr[-3000:]}"
    with open(out, "rb") as f:
        result = pickle.load(f)
    result["checkpoint"] = checkpoint
    assert result["errors"] == [], (result["errors"], result["node_log"][-3000:])
    return result


# --- expectations ---------------------------------------------------------------------------------


def seconds(stamp_ns: int) -> float:
    """The node's stamp conversion (sec + 1e-9 nanosec)."""
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    return sec + 1e-9 * nanosec


def predictor(checkpoint) -> Predictor:
    return Predictor.from_checkpoint(checkpoint, device="cpu", cpu_threads=1)


def exact_pose(scenario: driver.Scenario, stamp_ns: int, kind: str = "pose") -> np.ndarray:
    """The pose message (``kind`` "pose": PoseStamped, "odom": Odometry) at the image's stamp, as the
    node reads it."""
    action = next(a for a in scenario.actions if a[0] == kind and a[1] == stamp_ns)
    return pose_from_position_quaternion(action[2], action[3], "test")


def hand_interpolated_pose(scenario: driver.Scenario, stamp_ns: int) -> np.ndarray:
    """Linear position and slerp rotation between the pose messages just before and after the stamp
    (scipy, independently of m4depthu.poses.association)."""
    poses = sorted((a for a in scenario.actions if a[0] == "pose"), key=lambda a: a[1])
    before = max((a for a in poses if a[1] < stamp_ns), key=lambda a: a[1])
    after = min((a for a in poses if a[1] > stamp_ns), key=lambda a: a[1])
    t0, t1, t = seconds(before[1]), seconds(after[1]), seconds(stamp_ns)
    weight = (t - t0) / (t1 - t0)
    rotation = Slerp([t0, t1], Rotation.from_quat([before[3], after[3]]))([t]).as_matrix()[0]
    position = (1 - weight) * np.array(before[2]) + weight * np.array(after[2])
    return make_pose(rotation, position)


def run_predictor(checkpoint, frames: list[tuple[driver.ImageSpec, np.ndarray]]) -> dict[int, object]:
    """Predictions of one trajectory: {stamp_ns: Prediction} for its frames after the first."""
    p = predictor(checkpoint)
    out = {}
    for index, (spec, pose) in enumerate(frames):
        result = p.step(spec.rgb, driver.K, pose=pose)
        assert result.valid == (index > 0), (spec.stamp_ns, result.status)
        if index > 0:
            out[spec.stamp_ns] = result
    return out


def published(session, stamp_ns: int) -> dict[str, np.ndarray]:
    """{topic: (H, W) float32} the node published with this stamp (checks the message fields)."""
    maps = {}
    for message in session["received"]:
        if message["stamp_ns"] != stamp_ns:
            continue
        assert message["topic"] not in maps, f"{message['topic']} published twice for {stamp_ns}"
        assert (message["encoding"], message["height"], message["width"]) == ("32FC1", driver.HEIGHT, driver.WIDTH)
        assert message["step"] == driver.WIDTH * 4 and message["is_bigendian"] == int(sys.byteorder == "big")
        maps[message["topic"]] = np.frombuffer(message["data"], dtype=np.float32).reshape(driver.HEIGHT, driver.WIDTH)
        maps["frame_id"] = message["frame_id"]
    return maps


def stamps_published(session, scenario: driver.Scenario) -> list[int]:
    mine = {spec.stamp_ns for spec in scenario.images()}
    return sorted({m["stamp_ns"] for m in session["received"] if m["stamp_ns"] in mine})


def assert_equal_maps(session, expected: dict, exact: bool = True) -> None:
    for stamp, result in expected.items():
        maps = published(session, stamp)
        assert set(maps) == {"depth", "depth_uncertainty", "depth_lower", "depth_upper", "frame_id"}, stamp
        pairs = [
            ("depth", result.depth),
            ("depth_uncertainty", result.uncertainty),
            ("depth_lower", result.depth_lower),
            ("depth_upper", result.depth_upper),
        ]
        for topic, value in pairs:
            if exact:
                np.testing.assert_array_equal(maps[topic], value, err_msg=f"{topic} at {stamp}")
            else:
                np.testing.assert_allclose(maps[topic], value, rtol=1e-5, atol=1e-6, err_msg=f"{topic} at {stamp}")


def scenario(name: str) -> driver.Scenario:
    return next(s for s in driver.scenarios() if s.name == name)


def counts_delta(session, name: str) -> dict[str, int]:
    """Diagnostics counters gained during a scenario."""
    names = [s.name for s in driver.scenarios()]
    after = session["scenarios"][name]["diagnostics"]
    before = session["scenarios"][names[names.index(name) - 1]]["diagnostics"] if names.index(name) else {}
    return {k: int(v) - int(before.get(k, 0)) for k, v in after.items() if not k.startswith("_") and str(v).isdigit()}


# --- tests ----------------------------------------------------------------------------------------


def test_exact_poses_give_predictor_step_bit_for_bit(session):
    s = scenario("exact")
    frames = [(spec, exact_pose(s, spec.stamp_ns)) for spec in s.images()]
    expected = run_predictor(session["checkpoint"], frames)
    assert stamps_published(session, s) == sorted(expected)  # all but the trajectory's first frame
    assert_equal_maps(session, expected)
    assert {published(session, stamp)["frame_id"] for stamp in expected} == {"camera_exact"}


def test_interpolated_poses_give_the_hand_interpolated_motion(session):
    s = scenario("interpolated")
    frames = [(spec, hand_interpolated_pose(s, spec.stamp_ns)) for spec in s.images()]
    expected = run_predictor(session["checkpoint"], frames)
    assert stamps_published(session, s) == sorted(expected)
    assert_equal_maps(session, expected, exact=False)
    # The nearest pose (20 ms before) is a different motion: the comparison above can tell them apart.
    nearest = [(spec, hand_interpolated_pose(s, spec.stamp_ns - 19_000_000)) for spec in s.images()]
    other = run_predictor(session["checkpoint"], nearest)
    stamp = sorted(expected)[-1]
    assert np.abs(published(session, stamp)["depth"] - other[stamp].depth).max() > 1e-3


def test_bad_input_is_skipped_counted_and_the_node_goes_on(session):
    s = scenario("bad_input")
    specs = {spec.stamp_ns: spec for spec in s.images()}
    good = [spec for spec in s.images() if spec.published]
    first = s.images()[0]
    frames = [(spec, exact_pose(s, spec.stamp_ns)) for spec in [first] + good]
    expected = run_predictor(session["checkpoint"], frames)  # skipped frames never reach the network
    assert stamps_published(session, s) == sorted(expected) == sorted(spec.stamp_ns for spec in good)
    assert_equal_maps(session, expected)
    delta = counts_delta(session, "bad_input")
    assert delta["skipped_unsupported_encoding"] == 1
    assert delta["skipped_camera_info_size"] == 1
    assert delta["skipped_bad_pose"] == 2 and delta["poses_rejected"] == 2  # NaN position, non-unit quaternion
    assert delta["skipped_bad_image"] == 1  # NaN in a 32FC3 image
    assert delta["skipped_no_translation"] == 1
    assert delta["frames_estimated"] == len(good) and delta["frames_dropped"] == 0
    assert delta["frames_received"] == len(specs)
    log = session["node_log"]
    for cause in ("unsupported_encoding", "camera_info_size", "bad_pose", "bad_image"):
        assert f"({cause})" in log or f"for {cause};" in log, cause
    warnings = [d["_message"] for _, d in session["diagnostics"] if d["_level"] == 1]  # DiagnosticStatus.WARN
    assert any("unsupported_encoding 1" in m for m in warnings), warnings


def test_missing_camera_info_skips_frames_with_one_throttled_warning(session):
    s = scenario("missing_camera_info")
    assert stamps_published(session, s) == []
    delta = counts_delta(session, "missing_camera_info")
    assert delta["skipped_no_camera_info"] == delta["frames_received"] == len(s.images())
    assert session["node_log"].count("(no_camera_info)") == 1  # three frames within 10 s: one warning


def test_bag_restart_starts_a_new_trajectory(session):
    s = scenario("restart")
    images = s.images()
    runs = [images[:4], images[4:]]
    assert runs[1][0].stamp_ns < runs[0][-1].stamp_ns  # the second run goes back in time
    expected = {}
    for run in runs:
        expected.update(run_predictor(session["checkpoint"], [(spec, exact_pose(s, spec.stamp_ns)) for spec in run]))
    assert stamps_published(session, s) == sorted(expected)
    assert_equal_maps(session, expected)
    assert counts_delta(session, "restart")["stream_restarts"] == 2  # into this scenario, then within it


def test_a_faster_publisher_drops_frames_and_dropping_is_exact(session):
    s = scenario("dropped")
    images = s.images()
    stamps = stamps_published(session, s)
    delta = counts_delta(session, "dropped")
    assert delta["frames_dropped"] >= 1 and len(stamps) < len(images) - 1
    assert stamps[-1] == images[-1].stamp_ns  # the newest frame waits, not the oldest
    by_stamp = {spec.stamp_ns: spec for spec in images}
    frames = [(spec, exact_pose(s, spec.stamp_ns)) for spec in [images[0]] + [by_stamp[t] for t in stamps]]
    assert_equal_maps(session, run_predictor(session["checkpoint"], frames))  # motion from the last estimated frame
    assert delta["frames_received"] == (
        delta["frames_estimated"] + delta["frames_trajectory_start"] + delta["frames_dropped"] + delta["frames_skipped"]
    )


def test_every_frame_is_accounted_for_and_the_node_exits_cleanly(session):
    final = session["scenarios"]["dropped"]["diagnostics"]
    counted = sum(
        int(final[k])
        for k in (
            "frames_estimated",
            "frames_trajectory_start",
            "frames_dropped",
            "frames_skipped",
            "frames_in_progress",
        )
    )
    assert int(final["frames_received"]) == counted
    assert int(final["frames_estimated"]) == len({m["stamp_ns"] for m in session["received"]})
    assert session["node_returncode"] == 0
    assert "Traceback" not in session["node_log"]


@pytest.mark.parametrize("parameter", sorted(driver.BAD_PARAMETER_RUNS))
def test_a_bad_parameter_is_one_line_and_exit_status_2(session, parameter):
    run = session["bad_parameters"][parameter]
    lines = run["output"].strip().splitlines()
    assert run["returncode"] == 2, run["output"]
    assert len(lines) == 1 and f"{parameter}=" in lines[0] and "ERROR" in lines[0], run["output"]


def test_pose_type_odom_reads_odometry_on_odom_and_ignores_pose(session):
    odom = session["odom_session"]  # its own node, started with pose_type:=odom
    s = driver.odom_scenario()
    frames = [(spec, exact_pose(s, spec.stamp_ns, "odom")) for spec in s.images()]
    expected = run_predictor(session["checkpoint"], frames)
    assert stamps_published(odom, s) == sorted(expected)  # all but the trajectory's first frame
    assert_equal_maps(odom, expected)  # depth, depth_uncertainty (and the bounds): the Odometry poses', bit for bit
    assert {published(odom, stamp)["frame_id"] for stamp in expected} == {"camera_odom"}
    # The PoseStamped messages on `pose` (same stamps, a three times faster trajectory) give other maps:
    # the comparison above tells them apart, and the node has no subscription on `pose`.
    other = run_predictor(session["checkpoint"], [(spec, exact_pose(s, spec.stamp_ns, "pose")) for spec in s.images()])
    stamp = sorted(expected)[-1]
    assert np.abs(published(odom, stamp)["depth"] - other[stamp].depth).max() > 1e-3
    assert odom["subscribers"] == {"pose": 0, "odom": 1}
    final = odom["scenario"]["diagnostics"]
    assert int(final["poses_received"]) == len(s.images())  # the Odometry messages only
    assert int(final["frames_estimated"]) == len(expected) and int(final["frames_skipped"]) == 0
    assert "pose /odom (Odometry)" in odom["node_log"]
    assert odom["returncode"] == 0 and "Traceback" not in odom["node_log"]
