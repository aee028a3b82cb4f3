"""Synthetic Mid-Air: the rendered depth and the hdf5 motion are geometrically consistent."""

from __future__ import annotations

from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
import torch

from m4depthu.data.synthetic import CLIMATES, decode_disparity, generate_synthetic_midair, render, trajectory_scene
from m4depthu.data.synthetic.objects import Objects
from m4depthu.data.synthetic.quaternion import quat_conjugate, quat_from_euler_zyx, quat_multiply, quat_to_matrix
from m4depthu.data.synthetic.scene import Scene, make_textures
from m4depthu.data.synthetic.terrain import Terrain
from m4depthu.geometry.warp import reproject

RES = 128


def _split_row_motion(att: np.ndarray, pos: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Motion of split row k exactly as data.md §2.3 (body -> camera permutation included)."""
    qa, qb = att[16 * k], att[16 * k + 16]
    rot_body = quat_multiply(quat_conjugate(qa), qb)
    trans_body = quat_to_matrix(quat_conjugate(qa)) @ (pos[16 * k + 16] - pos[16 * k])
    rot_cam = rot_body[[0, 2, 3, 1]]
    trans_cam = trans_body[[1, 2, 0]]
    return rot_cam, trans_cam


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return generate_synthetic_midair(
        tmp_path_factory.mktemp("synwarp"),
        seed=5,
        resolution=RES,
        trajectories_per_climate=1,
        duration_s=1.5,
        climates=("sunny", "fall"),
        workers=1,
    )


def _load(base: Path, name: str, frame: int) -> tuple[torch.Tensor, torch.Tensor]:
    img = cv2.imread(str(base / "color_left" / name / f"{frame:06d}.JPEG"))[..., ::-1] / 255.0
    png = cv2.imread(str(base / "stereo_disparity" / name / f"{frame:06d}.PNG"), cv2.IMREAD_UNCHANGED)
    return (
        torch.tensor(img.copy(), dtype=torch.float32).permute(2, 0, 1)[None],
        torch.tensor(decode_disparity(png))[None, None],
    )


def _blur(img: torch.Tensor) -> torch.Tensor:
    """3x3 binomial blur: removes the resampling noise of pixel-scale texture, keeps misalignments."""
    k = torch.tensor([1.0, 2.0, 1.0])
    k = (k[:, None] * k[None, :] / 16.0).expand(img.shape[1], 1, 3, 3)
    return torch.nn.functional.conv2d(
        torch.nn.functional.pad(img, (1, 1, 1, 1), mode="replicate"), k, groups=img.shape[1]
    )


@pytest.mark.parametrize(
    "set_name,climate,name",
    [("Kite_training", "sunny", "trajectory_0000"), ("PLE_training", "fall", "trajectory_4000")],
)
def test_warp_with_gt_depth_and_motion_beats_wrong_depth(dataset: Path, set_name, climate, name) -> None:
    """Previous frame warped into the current one (split-row motion, pixel centres at +0.5)."""
    base = dataset / set_name / climate
    with h5py.File(base / "sensor_records.hdf5", "r") as f:
        att = f[name]["groundtruth"]["attitude"][()]
        pos = f[name]["groundtruth"]["position"][()]
    focal = torch.tensor([[RES / 2, RES / 2]])
    scales = {"gt": 1.0, "x1.2": 1.2, "x0.83": 1 / 1.2, "x1.5": 1.5}
    errors: dict[str, list[float]] = {k: [] for k in [*scales, "const", "still"]}
    for k in range((len(att) - 16) // 16):
        prev, _ = _load(base, name, 4 * k)
        cur, depth = _load(base, name, 4 * k + 4)
        q, t = _split_row_motion(att, pos, k)
        q = torch.tensor(q, dtype=torch.float32)[None]
        t = torch.tensor(t, dtype=torch.float32)[None]
        # Where parallax is measurable (< 40 m; the sky and far hills barely move with depth).
        near = (depth[:, 0] < 40.0).float()
        assert near.mean() > 0.05
        cases = {key: depth * s for key, s in scales.items()}
        cases["const"] = torch.full_like(depth, float(depth[depth < 40].median()))
        for key, dep in cases.items():
            err = (_blur(reproject(prev, dep, q, t, focal, focal)) - _blur(cur)).abs().mean(1)
            errors[key].append(float((err * near).sum() / near.sum()))
        errors["still"].append(float(((_blur(prev) - _blur(cur)).abs().mean(1) * near).sum() / near.sum()))
    e = {k: float(np.mean(v)) for k, v in errors.items()}
    # The gt depth is the best depth scale (a ray-length depth or a wrong axis permutation is not).
    assert e["gt"] < e["x1.2"] and e["gt"] < e["x0.83"], e
    # Measured (seed 5, 128 px): gt / x1.5 = 0.46-0.51, gt / const = 0.55, gt / still = 0.1-0.2.
    assert e["gt"] < 0.65 * e["x1.5"], e
    assert e["gt"] < 0.7 * e["const"], e
    assert e["gt"] < 0.25 * e["still"], e
    assert e["gt"] < 0.02, e


def _flat_scene() -> Scene:
    rng = np.random.default_rng(0)
    terrain = Terrain(grid=np.zeros((64, 64), np.float32), cell=1.0, h_min=0.0, h_max=0.0)
    z = np.zeros((0,))
    objects = Objects(
        np.zeros((0, 2)), z, z, z, z, z, np.zeros((0, 3)), np.zeros((0, 2)), np.zeros((0, 2)), z, z, z, np.zeros((0, 3))
    )
    return Scene(terrain, objects, CLIMATES["sunny"], *make_textures(rng))


def test_depth_is_z_depth_not_ray_length() -> None:
    scene = _flat_scene()
    h = 7.0
    # Looking straight down (pitch -90 deg) at a flat ground: every pixel's z-depth is exactly h.
    q_down = quat_from_euler_zyx(np.array(0.3), np.array(-np.pi / 2), np.array(0.0))
    _, depth = render(scene, np.array([3.0, -2.0, -h]), q_down, 32)
    np.testing.assert_allclose(depth, h, rtol=1e-4)
    # Level camera: ground pixel row v (centre v + 0.5) sees z = h * f / (v + 0.5 - c); sky above.
    q_level = quat_from_euler_zyx(np.array(1.0), np.array(0.0), np.array(0.0))
    _, depth = render(scene, np.array([0.0, 0.0, -h]), q_level, 32)
    v = np.arange(32) + 0.5 - 16.0
    for row in range(20, 32):
        np.testing.assert_allclose(depth[row], h * 16.0 / v[row], rtol=1e-3)
    assert np.all(depth[:16] == 1000.0)


def test_flights_keep_clear_of_the_terrain() -> None:
    scene, flight = trajectory_scene(11, CLIMATES["sunny"], 2, 1000)
    north, east, down = flight.position.T
    agl = -down - scene.terrain.height(north, east)
    assert agl.min() >= 2.9
    assert agl.max() < 60.0
    yaw_rate = np.diff(np.unwrap(2 * np.arctan2(flight.attitude[:, 3], flight.attitude[:, 0])))
    assert np.abs(yaw_rate).max() < 0.05  # smooth at 100 Hz (< 5 rad/s)


def test_per_ray_objects_give_the_values_of_one_call_per_object() -> None:
    """The renderer intersects all trees in one call (one cylinder / cone per ray): the same bits
    as a call per tree."""
    from m4depthu.data.synthetic.objects import hit_vertical_cone, hit_vertical_cylinder

    rng = np.random.default_rng(3)
    origin = np.array([0.0, 0.0, -8.0])  # NED: 8 m up, looking north, objects ahead
    rays = np.c_[np.ones(400), rng.uniform(-0.3, 0.3, 400), rng.uniform(-0.2, 0.6, 400)]
    centres = np.c_[rng.uniform(15, 25, 4), rng.uniform(-4, 4, 4)]
    radius, low, high = rng.uniform(1.5, 3, 4), rng.uniform(-1, 1, 4), rng.uniform(6, 12, 4)
    owner = np.repeat(np.arange(4), 100)
    for hit in (hit_vertical_cylinder, hit_vertical_cone):
        t_all, n_all = hit(origin, rays, centres[owner], radius[owner], low[owner], high[owner])
        assert np.isfinite(t_all).sum() > 20  # the rays do hit the objects
        for i in range(4):
            t, n = hit(origin, rays[owner == i], centres[i], radius[i], low[i], high[i])
            np.testing.assert_array_equal(t_all[owner == i], t)
            np.testing.assert_array_equal(n_all[owner == i], n)


def test_nearest_hit_is_the_painters_choice_ties_included() -> None:
    """``keep_nearest`` on all candidates = offering them object after object in rank order, each
    replacing only what it is strictly nearer than (the terrain first)."""
    from m4depthu.data.synthetic.render import _Surfaces

    rng = np.random.default_rng(0)
    terrain = rng.choice([5.0, 9.0, np.inf], 50)
    pixels = rng.integers(0, 50, 300)
    rank = rng.integers(0, 12, 300)
    depth = rng.choice([4.0, 5.0, 7.0, 9.0, np.inf], 300)  # many ties, with each other and the terrain
    normal, tint, wall_u = rng.normal(size=(300, 3)), rng.uniform(size=(300, 3)), rng.uniform(size=300)
    material = rng.integers(1, 5, 300)
    batched = _Surfaces(terrain.copy())
    batched.keep_nearest(pixels, rank, depth, normal, material, tint, wall_u)
    painter = _Surfaces(terrain.copy())
    for r in range(12):  # one object per rank; an object covers each pixel at most once
        for j in np.nonzero(rank == r)[0]:
            p = pixels[j]
            if (
                depth[j] < painter.depth[p]
                and not ((pixels[:j] == p) & (rank[:j] == r) & (depth[:j] <= depth[j])).any()
            ):
                painter.depth[p], painter.normal[p], painter.material[p] = depth[j], normal[j], material[j]
                painter.tint[p], painter.wall_u[p] = tint[j], wall_u[j]
    assert (batched.depth != terrain).any() and (batched.depth == terrain).any()
    for name in ("depth", "normal", "material", "tint", "wall_u"):
        np.testing.assert_array_equal(getattr(batched, name), getattr(painter, name), err_msg=name)
