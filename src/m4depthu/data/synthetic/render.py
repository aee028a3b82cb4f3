"""Vectorised ray caster: exact z-depth and shaded colour of a scene seen from a Mid-Air camera.

Camera model (as Mid-Air): square image of side W, 90 deg field of view, fx = fy = cx = cy = W / 2,
pixel (v, u) centred at (u + 0.5, v + 0.5). Camera axes x right, y down, z forward are the body
axes (x forward, y right, z down) permuted: camera (x, y, z) = body (y, z, x).
The ray of a pixel is ``P(t) = C + t * R_wc @ (x_n, y_n, 1)``, so ``t`` is the z-depth.
"""

from __future__ import annotations

import numpy as np

from .noise import sample_periodic
from .objects import (
    MAT_FOLIAGE,
    MAT_ROOF,
    MAT_TERRAIN,
    MAT_TRUNK,
    MAT_WALL,
    hit_box,
    hit_vertical_cone,
    hit_vertical_cylinder,
)
from .quaternion import quat_to_matrix
from .scene import Scene

SKY_DEPTH_M = 1000.0  # depth written for the sky and for anything farther than MAX_DEPTH_M
MAX_DEPTH_M = 600.0  # terrain farther than this (ray parameter) is not searched
# camera (x right, y down, z forward) -> body (x forward, y right, z down)
CAM_TO_BODY = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
_MAX_SLOPE = 1.5  # assumed terrain slope bound for the safe marching step
_RELAX = 1.6  # over-relaxation of that step (thin-ridge misses: < 0.1 % of pixels)
_MINREL = 0.008  # minimum step, fraction of the distance
_NEAR = 0.05  # near plane (metres) used to clip object bounding boxes
# corner pairs of the 12 edges of the boxes made by _object_boxes
_EDGES = np.array([[0, 1], [2, 3], [4, 5], [6, 7], [0, 2], [1, 3], [4, 6], [5, 7], [0, 4], [1, 5], [2, 6], [3, 7]])
_DETAIL_TEXEL_M = (0.03, 0.12, 0.48, 1.92, 7.68)


def camera_rays(resolution: int) -> np.ndarray:
    """(W*W, 3) camera-frame ray directions (x_n, y_n, 1), row-major over (v, u)."""
    f = c = resolution / 2.0
    g = (np.arange(resolution) + 0.5 - c) / f
    yn, xn = np.meshgrid(g, g, indexing="ij")
    return np.stack([xn.ravel(), yn.ravel(), np.ones(resolution * resolution)], -1)


def camera_to_world(attitude: np.ndarray) -> np.ndarray:
    """(3, 3) rotation camera -> world NED of a body->world quaternion (w, x, y, z)."""
    return quat_to_matrix(np.asarray(attitude, dtype=np.float64)) @ CAM_TO_BODY


def march_terrain(
    scene: Scene, origin: np.ndarray, rays: np.ndarray, max_iter: int = 400, bisections: int = 14
) -> np.ndarray:
    """Z-depth (n,) of the first terrain intersection of rays ``origin + t rays`` (``inf`` if none < MAX_DEPTH_M).

    Sphere-tracing-like: the step is the vertical clearance divided by the fastest the clearance can
    shrink for slopes <= _MAX_SLOPE (times _RELAX), but at least _MINREL * t; the first sign change
    is refined by bisection, so the returned depth lies on the terrain to float32 precision.
    """
    terrain = scene.terrain
    n = len(rays)
    # float32 is plenty here (positions < ~2 km -> < 0.2 mm rounding) and twice as fast.
    start = origin.astype(np.float32)
    direction = rays.astype(np.float32)
    altitude0 = -start[2]  # altitude of the camera (NED: z down)
    climb = -direction[:, 2]  # altitude gained per unit of t along each ray
    hmax = np.float32(terrain.h_max + 0.01)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_enter = np.where(altitude0 > hmax, np.where(climb < 0, (altitude0 - hmax) / -climb, np.inf), 0.0)
        t_leave = np.where(climb > 0, (hmax - altitude0) / climb, np.inf)
    t_leave = np.minimum(t_leave, MAX_DEPTH_M)
    rate = np.abs(climb) + _MAX_SLOPE * np.hypot(direction[:, 0], direction[:, 1])
    out = np.full(n, np.inf)
    idx = np.nonzero(t_enter < t_leave)[0]
    t = t_enter[idx]
    t_prev = t.copy()
    lo_list, hi_list, id_list = [], [], []
    for _ in range(max_iter):
        if len(idx) == 0:
            break
        dirs = direction[idx]
        clearance = (altitude0 + t * climb[idx]) - terrain.height(start[0] + t * dirs[:, 0], start[1] + t * dirs[:, 1])
        hit = clearance <= 0
        if hit.any():
            lo_list.append(t_prev[hit])
            hi_list.append(t[hit])
            id_list.append(idx[hit])
        step = np.maximum(
            np.float32(_RELAX) * clearance / rate[idx], np.maximum(np.float32(_MINREL) * t, np.float32(0.01))
        )
        t_prev = t
        t = t + step
        alive = (~hit) & (t_prev < t_leave[idx])
        idx, t, t_prev = idx[alive], t[alive], t_prev[alive]
    if not id_list:
        return out
    lo = np.concatenate(lo_list)
    hi = np.concatenate(hi_list)
    ids = np.concatenate(id_list)
    dirs = direction[ids]
    for _ in range(bisections):
        mid = np.float32(0.5) * (lo + hi)
        clearance = (altitude0 + mid * climb[ids]) - terrain.height(
            start[0] + mid * dirs[:, 0], start[1] + mid * dirs[:, 1]
        )
        below = clearance <= 0
        hi = np.where(below, mid, hi)
        lo = np.where(below, lo, mid)
    out[ids] = hi
    return out.astype(np.float64)


def _object_boxes(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Per object (trees then buildings): (K, 8, 3) NED bounding-box corners and (K,) kind (0 tree, 1 bld)."""
    objects = scene.objects

    def corners(north_east, radius, altitude_low, altitude_high):
        sign_north = np.array([-1, 1, -1, 1, -1, 1, -1, 1])[None, :]
        sign_east = np.array([-1, -1, 1, 1, -1, -1, 1, 1])[None, :]
        upper = np.array([0, 0, 0, 0, 1, 1, 1, 1])[None, :]
        north = north_east[:, :1] + sign_north * radius[:, None]
        east = north_east[:, 1:] + sign_east * radius[:, None]
        down = -(altitude_low[:, None] + upper * (altitude_high - altitude_low)[:, None])
        return np.stack([north, east, down], -1)

    trees = corners(objects.tree_ne, objects.crown_r, objects.ground - 1.0, objects.top)
    buildings = corners(objects.bld_ne, np.linalg.norm(objects.half, axis=1), objects.bottom, objects.roof)
    return np.concatenate([trees, buildings]), np.r_[np.zeros(len(trees), int), np.ones(len(buildings), int)]


class _Surfaces:
    """What each ray hit: z-depth (inf = nothing), material, normal, tint, wall coordinate."""

    def __init__(self, depth: np.ndarray) -> None:
        n_pix = len(depth)
        self.depth = depth
        self.material = np.zeros(n_pix, dtype=np.int8)
        self.normal = np.zeros((n_pix, 3))
        self.tint = np.zeros((n_pix, 3))
        self.wall_u = np.zeros(n_pix)

    def keep_nearest(self, pixels, rank, depth, normal, material, tint, wall_u) -> None:
        """Write, per pixel, the nearest of the candidate hits if it is nearer than what the pixel
        holds; equal depths go to the lowest ``rank``. The same as offering the candidates one
        object after the other in rank order, each replacing only what it is strictly nearer than."""
        if not len(pixels):
            return
        order = np.lexsort((rank, depth, pixels))  # by pixel, then depth, then rank
        first = np.ones(len(order), dtype=bool)
        first[1:] = pixels[order[1:]] != pixels[order[:-1]]
        best = order[first]
        best = best[depth[best] < self.depth[pixels[best]]]
        p = pixels[best]
        self.depth[p] = depth[best]
        self.normal[p] = normal[best]
        self.material[p] = material[best]
        self.tint[p] = tint[best]
        self.wall_u[p] = wall_u[best]


def _projected_boxes(boxes: np.ndarray, origin: np.ndarray, cam_to_world: np.ndarray, focal: float):
    """Pixel extents of the object boxes clipped by the near plane.

    Returns:
        ``(u, v, z_min, in_view)``: (K, 20) pixel coordinates of the corners in front of the near
        plane and of the 12 edges' crossings of it (NaN for the others), (K,) nearest z (0 if the
        box straddles the near plane) and whether the box is in front and within MAX_DEPTH_M.
    """
    corners = (boxes - origin) @ cam_to_world  # (K, 8, 3) camera coordinates
    z = corners[..., 2]
    in_view = (z > _NEAR).any(axis=1) & ((np.linalg.norm(boxes - origin, axis=-1).min(axis=1)) < MAX_DEPTH_M)
    a, b = corners[:, _EDGES[:, 0]], corners[:, _EDGES[:, 1]]
    za, zb = a[..., 2], b[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        edge_fraction = (_NEAR - za) / (zb - za)
    crossings = a + edge_fraction[..., None] * (b - a)
    crossings[~((za - _NEAR) * (zb - _NEAR) < 0)] = np.nan
    points = np.concatenate([np.where((z > _NEAR)[..., None], corners, np.nan), crossings], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = focal * points[..., 0] / points[..., 2] + focal
        v = focal * points[..., 1] / points[..., 2] + focal
    z_min = np.where((z <= _NEAR).any(axis=1), 0.0, z.min(axis=1))
    return u, v, z_min, in_view


def _hit_trees(objects, trees: np.ndarray, origin: np.ndarray, rays: np.ndarray):
    """Depth, normal, material, tint and wall coordinate of each ray against its tree ``trees[i]``
    (trunk + crown)."""
    centre = objects.tree_ne[trees]
    trunk_depth, trunk_normal = hit_vertical_cylinder(
        origin, rays, centre, objects.trunk_r[trees], objects.ground[trees] - 1.0, objects.crown_base[trees]
    )
    crown_depth, crown_normal = hit_vertical_cone(
        origin, rays, centre, objects.crown_r[trees], objects.crown_base[trees], objects.top[trees]
    )
    crown = crown_depth < trunk_depth
    depth = np.where(crown, crown_depth, trunk_depth)
    normal = np.where(crown[:, None], crown_normal, trunk_normal)
    material = np.where(crown, MAT_FOLIAGE, MAT_TRUNK)
    tint = np.where(crown[:, None], objects.tree_tint[trees], np.array([0.30, 0.20, 0.12]))
    return depth, normal, material, tint, np.zeros(len(rays))


def _hit_building(scene: Scene, i: int, origin: np.ndarray, rays: np.ndarray):
    """Depth, normal, material, tint and wall coordinate of rays against building ``i``."""
    objects = scene.objects
    depth, normal, wall_u = hit_box(
        origin, rays, objects.bld_ne[i], objects.half[i], objects.yaw[i], objects.bottom[i], objects.roof[i]
    )
    roof = normal[:, 2] < -0.5
    material = np.where(roof, MAT_ROOF, MAT_WALL)
    tint = np.where(roof[:, None], np.asarray(scene.climate.roof), objects.bld_tint[i])
    return depth, normal, material, tint, wall_u


def _intersect_objects(
    scene: Scene,
    origin: np.ndarray,
    rays: np.ndarray,
    cam_to_world: np.ndarray,
    focal: float,
    resolution: int,
    surfaces: _Surfaces,
) -> None:
    """Trees and buildings, each tested only on the pixels inside its projected bounding box where
    the terrain is farther than the box's nearest point; the nearest hit of each pixel is kept,
    ties going to the object whose box is nearest (the order of a front-to-back painter). All
    trees are intersected in one vectorised call (per-tree calls cost more in overhead than in
    arithmetic); buildings are few and each has its own call."""
    boxes, kind = _object_boxes(scene)
    if not len(boxes):
        return
    u, v, z_min, in_view = _projected_boxes(boxes, origin, cam_to_world, focal)
    order = np.nonzero(in_view)[0][np.argsort(z_min[in_view], kind="stable")]
    if not len(order):
        return
    # Pixel windows of the boxes in view (the clips to [0, resolution] keep every empty window empty).
    u0 = np.clip(np.floor(np.nanmin(u[order], axis=1)), 0, resolution).astype(np.int64)
    u1 = np.clip(np.ceil(np.nanmax(u[order], axis=1)) + 1, 0, resolution).astype(np.int64)
    v0 = np.clip(np.floor(np.nanmin(v[order], axis=1)), 0, resolution).astype(np.int64)
    v1 = np.clip(np.ceil(np.nanmax(v[order], axis=1)) + 1, 0, resolution).astype(np.int64)
    n_trees = len(scene.objects.tree_ne)
    tree_pixels, tree_ids, tree_ranks, building_hits = [], [], [], []
    for rank, k in enumerate(order):
        if u0[rank] >= u1[rank] or v0[rank] >= v1[rank]:
            continue
        pixels = (np.arange(v0[rank], v1[rank])[:, None] * resolution + np.arange(u0[rank], u1[rank])[None, :]).ravel()
        pixels = pixels[
            surfaces.depth[pixels] > z_min[k]
        ]  # the terrain's depth: no object is written before keep_nearest
        if len(pixels) == 0:
            continue
        if kind[k] == 0:
            tree_pixels.append(pixels)
            tree_ids.append(np.full(len(pixels), k))
            tree_ranks.append(np.full(len(pixels), rank))
        else:
            hit = _hit_building(scene, k - n_trees, origin, rays[pixels])
            building_hits.append((pixels, np.full(len(pixels), rank), *hit))
    candidates = list(building_hits)
    if tree_pixels:
        pixels = np.concatenate(tree_pixels)
        candidates.append(
            (
                pixels,
                np.concatenate(tree_ranks),
                *_hit_trees(scene.objects, np.concatenate(tree_ids), origin, rays[pixels]),
            )
        )
    if candidates:
        surfaces.keep_nearest(*(np.concatenate(parts) for parts in zip(*candidates)))


def render(scene: Scene, position: np.ndarray, attitude: np.ndarray, resolution: int) -> tuple[np.ndarray, np.ndarray]:
    """Render one frame.

    Args:
        position: (3,) camera centre, metres, NED.
        attitude: (4,) body->world quaternion (w, x, y, z).
        resolution: image side W in pixels.

    Returns:
        rgb: (W, W, 3) uint8 (RGB order).
        depth: (W, W) float32 z-depth in metres; sky (and anything beyond MAX_DEPTH_M) = SKY_DEPTH_M.
    """
    origin = np.asarray(position, dtype=np.float64)
    cam_to_world = camera_to_world(attitude)
    rays = camera_rays(resolution) @ cam_to_world.T
    focal = resolution / 2.0

    surfaces = _Surfaces(march_terrain(scene, origin, rays))
    _intersect_objects(scene, origin, rays, cam_to_world, focal, resolution, surfaces)

    rgb = _shade(scene, origin, rays, surfaces, focal)
    depth = np.where(np.isfinite(surfaces.depth), surfaces.depth, SKY_DEPTH_M).astype(np.float32)
    image = np.clip(rgb * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return image.reshape(resolution, resolution, 3), depth.reshape(resolution, resolution)


def _smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    s = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return s * s * (3 - 2 * s)


def _sky_colour(scene: Scene, directions: np.ndarray) -> np.ndarray:
    """(n, 3) sky: a vertical gradient plus clouds painted at infinity (a function of the direction)."""
    climate = scene.climate
    up = -directions[:, 2]
    gradient = _smoothstep(-0.05, 0.6, up)[:, None]
    colour = (1 - gradient) * np.asarray(climate.sky_horizon) + gradient * np.asarray(climate.sky_zenith)
    if climate.cloud_cover > 0:
        scale = 12.0 / np.maximum(up + 0.08, 0.03)
        clouds = sample_periodic(scene.clouds, directions[:, 1] * scale, directions[:, 0] * scale)
        clouds = clouds + 0.25 * sample_periodic(
            scene.patches, directions[:, 1] * scale * 0.7, directions[:, 0] * scale * 0.7
        )
        threshold = 1.2 - 2.4 * climate.cloud_cover
        cover = _smoothstep(threshold, threshold + 1.0, clouds) * _smoothstep(-0.02, 0.15, up)
        colour = colour * (1 - cover[:, None]) + cover[:, None] * np.asarray(climate.cloud) * (0.85 + 0.15 * gradient)
    return colour


def _texture_detail(scene: Scene, north, east, altitude, footprint) -> np.ndarray:
    """High-frequency detail, each octave faded out before it aliases (full weight for texels of at
    least two pixel footprints, zero at one footprint)."""
    tex_u = north + 0.61 * altitude
    tex_v = east - 0.37 * altitude
    detail = np.zeros(len(north))
    for k, texel in enumerate(_DETAIL_TEXEL_M):
        weight = np.clip(texel / footprint - 1.0, 0.0, 1.0)
        if not weight.any():
            continue
        detail += weight * sample_periodic(scene.detail, tex_u / texel + 37.0 * k, tex_v / texel + 11.0 * k)
    return detail * 0.6


def _terrain_colour(scene: Scene, north, east, altitude, up_component, detail) -> np.ndarray:
    """Grass (dry patches), rock on slopes, snow above the climate's snow line."""
    climate, terrain = scene.climate, scene.terrain
    slope = 1.0 - up_component
    relative_altitude = (altitude - terrain.h_min) / max(terrain.h_max - terrain.h_min, 1e-3)
    patch = sample_periodic(scene.patches, east / 6.0, north / 6.0)
    dry = _smoothstep(0.2, 1.3, patch)[:, None]
    colour = (1 - dry) * np.asarray(climate.grass) + dry * np.asarray(climate.grass_dry)
    rock = _smoothstep(0.18, 0.35, slope + 0.05 * detail)[:, None]
    colour = (1 - rock) * colour + rock * np.asarray(climate.rock)
    snow = (
        _smoothstep(climate.snow_line, climate.snow_line + 0.1, relative_altitude + 0.05 * patch)
        * (1 - _smoothstep(0.35, 0.5, slope))
    )[:, None]
    return (1 - snow) * colour + snow * np.asarray(climate.snow)


def _shade(scene: Scene, origin, rays, surfaces: _Surfaces, focal) -> np.ndarray:
    """(n, 3) colours in [0, 1] of every ray (terrain / objects shaded, fogged; sky elsewhere)."""
    climate = scene.climate
    depth_all = surfaces.depth
    ray_length = np.linalg.norm(rays, axis=1)
    directions = rays / ray_length[:, None]
    rgb = np.zeros((len(rays), 3))

    sky = ~np.isfinite(depth_all)
    if sky.any():
        rgb[sky] = _sky_colour(scene, directions[sky])
    hit = ~sky
    if not hit.any():
        return rgb

    depth = depth_all[hit]
    point = origin + depth[:, None] * rays[hit]
    north, east, altitude = point[:, 0], point[:, 1], -point[:, 2]
    material = surfaces.material[hit]
    normal = surfaces.normal[hit]
    terrain = material == MAT_TERRAIN
    if terrain.any():
        normal[terrain] = scene.terrain.normal(north[terrain], east[terrain]) * np.array([1.0, 1.0, -1.0])  # NEU -> NED
    distance = depth * ray_length[hit]
    footprint = distance / focal / np.maximum(np.abs((normal * directions[hit]).sum(1)), 0.3)
    detail = _texture_detail(scene, north, east, altitude, footprint)

    base = surfaces.tint[hit].copy()
    if terrain.any():
        base[terrain] = _terrain_colour(
            scene, north[terrain], east[terrain], altitude[terrain], -normal[terrain, 2], detail[terrain]
        )
    wall = material == MAT_WALL
    if wall.any():
        wall_u, wall_altitude = surfaces.wall_u[hit][wall], altitude[wall]
        window = (np.abs((wall_u / 2.5) % 1.0 - 0.5) < 0.18) & (np.abs((wall_altitude / 3.0) % 1.0 - 0.55) < 0.2)
        base[wall] = np.where(window[:, None], np.array([0.15, 0.18, 0.25]), base[wall])
    foliage = material == MAT_FOLIAGE
    if foliage.any():
        detail[foliage] *= 1.6

    sun = np.asarray(climate.sun_dir_neu, dtype=np.float64)
    sun = sun / np.linalg.norm(sun)
    sun_ned = np.array([sun[0], sun[1], -sun[2]])
    lambert = np.clip(normal @ sun_ned, 0.0, 1.0)
    light = climate.ambient + climate.sun * lambert
    colour = base * light[:, None] * np.clip(1.0 + 0.9 * detail, 0.25, 2.2)[:, None]

    fog = np.exp(-distance / climate.fog_m)[:, None]
    rgb[hit] = fog * colour + (1 - fog) * np.asarray(climate.sky_horizon)
    return np.clip(rgb, 0.0, 1.0)
