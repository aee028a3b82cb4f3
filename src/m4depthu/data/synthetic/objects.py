"""Vertical scene objects (trees, buildings) and their analytic ray intersections.

World frame is NED (north, east, down); objects are described with *altitudes* (``-down``).
Rays are ``P(t) = O + t * D`` with ``D`` the world direction of the camera ray ``(x, y, 1)``, so the
ray parameter ``t`` is directly the z-depth along the optical axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .noise import sample_periodic, spectral_noise
from .terrain import Terrain

MAT_TERRAIN, MAT_TRUNK, MAT_FOLIAGE, MAT_WALL, MAT_ROOF = 0, 1, 2, 3, 4


@dataclass
class Objects:
    """All objects of a scene (arrays of equal length per kind).

    Trees: trunk cylinder (radius ``trunk_r``) from below the ground to ``crown_base``, cone crown of
    base radius ``crown_r`` from ``crown_base`` to ``top`` (altitudes, metres). Buildings: boxes of half
    sizes ``half`` (north-ish, east-ish, metres) rotated by ``yaw`` (rad) about the vertical, from
    altitude ``bottom`` to ``roof``. ``tint`` is the per-object RGB base colour in [0, 1].
    """

    tree_ne: np.ndarray  # (T, 2)
    trunk_r: np.ndarray  # (T,)
    crown_r: np.ndarray  # (T,)
    ground: np.ndarray  # (T,) altitude of the ground at the tree
    crown_base: np.ndarray  # (T,)
    top: np.ndarray  # (T,)
    tree_tint: np.ndarray  # (T, 3)
    bld_ne: np.ndarray  # (B, 2)
    half: np.ndarray  # (B, 2)
    yaw: np.ndarray  # (B,)
    bottom: np.ndarray  # (B,)
    roof: np.ndarray  # (B,)
    bld_tint: np.ndarray  # (B, 3)


def _min_dist_to_path(points: np.ndarray, path_ne: np.ndarray) -> np.ndarray:
    d2 = ((points[:, None, :] - path_ne[None, :, :]) ** 2).sum(-1)
    return np.sqrt(d2.min(axis=1)) if len(points) else np.zeros(0)


def place_objects(
    rng: np.random.Generator,
    terrain: Terrain,
    path_ne: np.ndarray,
    *,
    margin_m: float = 150.0,
    tree_density: float = 1 / 90.0,
    building_density: float = 1 / 4000.0,
    foliage_palette: np.ndarray,
    wall_palette: np.ndarray,
    clearance_m: float = 4.0,
) -> Objects:
    """Scatter trees (in forest patches) and buildings (in clusters) around a flight path.

    Objects closer (horizontally) than their radius + ``clearance_m`` to the path are removed so the
    drone never flies through one.

    Args:
        path_ne: (P, 2) horizontal path samples (north, east) in metres.
        margin_m: objects are placed in the path's bounding box grown by this margin.
        tree_density, building_density: candidates per square metre before masking.
        foliage_palette, wall_palette: (K, 3) RGB colours to pick tints from.
    """
    lo = path_ne.min(axis=0) - margin_m
    hi = path_ne.max(axis=0) + margin_m
    area = float(np.prod(hi - lo))
    mask_tile = spectral_noise(rng, 64, beta=3.0)
    mask_cell = 12.0

    n_t = rng.poisson(area * tree_density)
    ne = rng.uniform(lo, hi, (n_t, 2))
    forest = sample_periodic(mask_tile, ne[:, 1] / mask_cell, ne[:, 0] / mask_cell)
    keep = forest > rng.uniform(-0.6, 1.2, n_t)
    ne = ne[keep]
    n_t = len(ne)
    height = rng.uniform(4.0, 14.0, n_t)
    crown_r = height * rng.uniform(0.18, 0.32, n_t)
    trunk_r = np.maximum(0.12, crown_r * rng.uniform(0.08, 0.14, n_t))
    keep = _min_dist_to_path(ne, path_ne) > crown_r + clearance_m
    ne, height, crown_r, trunk_r = ne[keep], height[keep], crown_r[keep], trunk_r[keep]
    ground = terrain.height(ne[:, 0], ne[:, 1]).astype(np.float64)
    crown_base = ground + height * rng.uniform(0.2, 0.35, len(ne))
    tree_tint = foliage_palette[rng.integers(0, len(foliage_palette), len(ne))]
    tree_tint = np.clip(tree_tint * rng.uniform(0.8, 1.2, (len(ne), 1)), 0, 1)

    n_b = rng.poisson(area * building_density)
    bne = rng.uniform(lo, hi, (n_b, 2))
    village = sample_periodic(mask_tile, bne[:, 1] / mask_cell + 17.0, bne[:, 0] / mask_cell + 5.0)
    bne = bne[village > -0.3]
    half = rng.uniform(2.5, 8.0, (len(bne), 2))
    radius = np.linalg.norm(half, axis=1)
    keep = _min_dist_to_path(bne, path_ne) > radius + clearance_m
    bne, half, radius = bne[keep], half[keep], radius[keep]
    # Keep trees out of buildings.
    if len(bne) and len(ne):
        d = np.sqrt(((ne[:, None] - bne[None]) ** 2).sum(-1)) - radius[None] - crown_r[:, None]
        ok = (d > 0).all(axis=1)
        ne, crown_r, trunk_r = ne[ok], crown_r[ok], trunk_r[ok]
        height, ground, crown_base, tree_tint = height[ok], ground[ok], crown_base[ok], tree_tint[ok]
    yaw = rng.uniform(0, np.pi, len(bne))
    # The box sits on the lowest ground point of its footprint (no floating corners).
    corners = np.stack(
        [
            bne + s * radius[:, None] * np.array([np.cos(a), np.sin(a)])
            for s in (0.0, 1.0)
            for a in np.linspace(0, 2 * np.pi, 8, endpoint=False)
        ],
        1,
    )
    base = terrain.height(corners[..., 0], corners[..., 1]).min(axis=1).astype(np.float64)
    roof = base + rng.uniform(4.0, 16.0, len(bne)) + (terrain.height(bne[:, 0], bne[:, 1]) - base)
    bld_tint = wall_palette[rng.integers(0, len(wall_palette), len(bne))]
    return Objects(
        ne, trunk_r, crown_r, ground, crown_base, ground + height, tree_tint, bne, half, yaw, base - 1.0, roof, bld_tint
    )


def _smallest_positive(t1: np.ndarray, ok1: np.ndarray, t2: np.ndarray, ok2: np.ndarray) -> np.ndarray:
    a = np.where(ok1 & (t1 > 1e-3), t1, np.inf)
    b = np.where(ok2 & (t2 > 1e-3), t2, np.inf)
    return np.minimum(a, b)


def hit_vertical_cylinder(
    o: np.ndarray, d: np.ndarray, c: np.ndarray, r: float | np.ndarray, a0: float | np.ndarray, a1: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Ray / vertical cylinder (side + top cap). o: (3,) NED, d: (n, 3) NED, c: (2,) north/east.

    One cylinder for all rays, or one per ray: ``c`` (n, 2) and ``r``, ``a0``, ``a1`` (n,) (the
    same arithmetic element by element, so the same values as one call per cylinder).

    Returns (t (n,), normal (n, 3) NED); ``t = inf`` where missed.
    """
    ox, oy = o[0] - c[..., 0], o[1] - c[..., 1]
    dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
    A = dx * dx + dy * dy
    B = 2 * (ox * dx + oy * dy)
    C = ox * ox + oy * oy - r * r
    disc = B * B - 4 * A * C
    sq = np.sqrt(np.maximum(disc, 0))
    ts = (-B - sq) / (2 * A + 1e-12)
    alt = -(o[2] + ts * dz)
    side = np.where((disc > 0) & (alt >= a0) & (alt <= a1) & (ts > 1e-3), ts, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        tc = (-a1 - o[2]) / dz
    px, py = ox + tc * dx, oy + tc * dy
    cap = np.where((px * px + py * py <= r * r) & (tc > 1e-3) & (dz > 0), tc, np.inf)
    t = np.minimum(side, cap)
    tf = np.where(np.isfinite(t), t, 0.0)
    nx, ny = ox + tf * dx, oy + tf * dy
    n = np.stack([nx, ny, np.zeros_like(nx)], -1) / np.asarray(r)[..., None]
    n[cap < side] = (0.0, 0.0, -1.0)
    return t, n


def hit_vertical_cone(
    o: np.ndarray,
    d: np.ndarray,
    c: np.ndarray,
    R: float | np.ndarray,
    a_base: float | np.ndarray,
    a_top: float | np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Ray / upright cone (apex at altitude ``a_top``, base disc of radius ``R`` at ``a_base``);
    one cone for all rays or one per ray, as :func:`hit_vertical_cylinder`."""
    k = R / (a_top - a_base)
    ox, oy = o[0] - c[..., 0], o[1] - c[..., 1]
    m = a_top + o[2]  # a_top - altitude(origin)
    dx, dy = d[:, 0], d[:, 1]
    da = -d[:, 2]
    A = dx * dx + dy * dy - k * k * da * da
    B = 2 * (ox * dx + oy * dy) + 2 * k * k * m * da
    C = ox * ox + oy * oy - k * k * m * m
    disc = B * B - 4 * A * C
    sq = np.sqrt(np.maximum(disc, 0))
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-B - sq) / (2 * A)
        t2 = (-B + sq) / (2 * A)
    alt1 = -(o[2] + t1 * d[:, 2])
    alt2 = -(o[2] + t2 * d[:, 2])
    ok = disc > 0
    side = _smallest_positive(t1, ok & (alt1 >= a_base) & (alt1 <= a_top), t2, ok & (alt2 >= a_base) & (alt2 <= a_top))
    with np.errstate(divide="ignore", invalid="ignore"):
        tb = (-a_base - o[2]) / d[:, 2]
    bx, by = ox + tb * dx, oy + tb * dy
    base = np.where((bx * bx + by * by <= R * R) & (tb > 1e-3) & (da > 0), tb, np.inf)
    t = np.minimum(side, base)
    tf = np.where(np.isfinite(t), t, 0.0)
    px, py = ox + tf * dx, oy + tf * dy
    rad = np.sqrt(px * px + py * py) + 1e-9
    # Outward cone normal: radial component 1, upward component k (i.e. down = -k).
    n = np.stack([px / rad, py / rad, -np.full_like(px, k)], -1) / np.sqrt(1 + k * k)[..., None]
    n[base < side] = (0.0, 0.0, 1.0)
    return t, n


def hit_box(
    o: np.ndarray, d: np.ndarray, c: np.ndarray, half: np.ndarray, yaw: float, a0: float, a1: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray / yawed vertical box (slab method).

    Returns (t (n,), normal (n, 3) NED, wall coordinate (n,) metres along the hit face, for texturing).
    """
    cs, sn = np.cos(yaw), np.sin(yaw)
    rel = o[:2] - c
    lo_ = np.array([cs * rel[0] + sn * rel[1], -sn * rel[0] + cs * rel[1], o[2]])
    ld = np.stack([cs * d[:, 0] + sn * d[:, 1], -sn * d[:, 0] + cs * d[:, 1], d[:, 2]], -1)
    bmin = np.array([-half[0], -half[1], -a1])
    bmax = np.array([half[0], half[1], -a0])
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / ld
        ta = (bmin - lo_) * inv
        tb = (bmax - lo_) * inv
    tmin = np.nan_to_num(np.minimum(ta, tb), nan=-np.inf)
    tmax = np.nan_to_num(np.maximum(ta, tb), nan=np.inf)
    axis = tmin.argmax(axis=1)
    tn = tmin.max(axis=1)
    tf = tmax.min(axis=1)
    t = np.where((tn <= tf) & (tn > 1e-3), tn, np.inf)
    sign = -np.sign(ld[np.arange(len(ld)), axis])
    nl = np.zeros_like(ld)
    nl[np.arange(len(ld)), axis] = sign
    n = np.stack([cs * nl[:, 0] - sn * nl[:, 1], sn * nl[:, 0] + cs * nl[:, 1], nl[:, 2]], -1)
    hp = lo_ + np.where(np.isfinite(t), t, 0)[:, None] * ld
    u = np.where(axis == 0, hp[:, 1], hp[:, 0])
    return t, n, u
