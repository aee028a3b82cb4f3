"""Vectorised ray caster: exact z-depth and shaded colour of a scene seen from a Mid-Air camera.

Camera model (as Mid-Air): square image of side W, 90 deg field of view, fx = fy = cx = cy = W / 2,
pixel (v, u) centred at (u + 0.5, v + 0.5). Camera axes x right, y down, z forward are the body
axes (x forward, y right, z down) permuted: camera (x, y, z) = body (y, z, x).
The ray of a pixel is ``P(t) = C + t * R_wc @ (x_n, y_n, 1)``, so ``t`` is the z-depth.
"""

from __future__ import annotations

import numpy as np

from .noise import sample_periodic
from .objects import MAT_FOLIAGE, MAT_ROOF, MAT_TERRAIN, MAT_TRUNK, MAT_WALL, hit_box, hit_vertical_cone, \
    hit_vertical_cylinder
from .quaternion import quat_to_matrix
from .scene import Scene

SKY_DEPTH_M = 1000.0   # depth written for the sky and for anything farther than MAX_DEPTH_M
MAX_DEPTH_M = 600.0    # terrain farther than this (ray parameter) is not searched
# camera (x right, y down, z forward) -> body (x forward, y right, z down)
CAM_TO_BODY = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
_MAX_SLOPE = 1.5       # assumed terrain slope bound for the safe marching step
_RELAX = 1.6           # over-relaxation of that step (thin-ridge misses: < 0.1 % of pixels)
_MINREL = 0.008        # minimum step, fraction of the distance
_NEAR = 0.05          # near plane (metres) used to clip object bounding boxes
# corner pairs of the 12 edges of the boxes made by _object_boxes
_EDGES = np.array([[0, 1], [2, 3], [4, 5], [6, 7], [0, 2], [1, 3], [4, 6], [5, 7],
                   [0, 4], [1, 5], [2, 6], [3, 7]])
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


def march_terrain(scene: Scene, o: np.ndarray, d: np.ndarray, max_iter: int = 400,
                  bisections: int = 14) -> np.ndarray:
    """Z-depth (n,) of the first terrain intersection of rays ``o + t d`` (``inf`` if none < MAX_DEPTH_M).

    Sphere-tracing-like: the step is the vertical clearance divided by the fastest the clearance can
    shrink for slopes <= _MAX_SLOPE (times _RELAX), but at least _MINREL * t; the first sign change
    is refined by bisection, so the returned depth lies on the terrain to float32 precision.
    """
    ter = scene.terrain
    n = len(d)
    # float32 is plenty here (positions < ~2 km -> < 0.2 mm rounding) and twice as fast.
    o = o.astype(np.float32)
    d = d.astype(np.float32)
    a0 = -o[2]
    da = -d[:, 2]
    hmax = np.float32(ter.h_max + 0.01)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_enter = np.where(a0 > hmax, np.where(da < 0, (a0 - hmax) / -da, np.inf), 0.0)
        t_leave = np.where(da > 0, (hmax - a0) / da, np.inf)
    t_leave = np.minimum(t_leave, MAX_DEPTH_M)
    rate = np.abs(da) + _MAX_SLOPE * np.hypot(d[:, 0], d[:, 1])
    out = np.full(n, np.inf)
    idx = np.nonzero(t_enter < t_leave)[0]
    t = t_enter[idx]
    t_prev = t.copy()
    lo_list, hi_list, id_list = [], [], []
    for _ in range(max_iter):
        if len(idx) == 0:
            break
        dd = d[idx]
        f = (a0 + t * da[idx]) - ter.height(o[0] + t * dd[:, 0], o[1] + t * dd[:, 1])
        hit = f <= 0
        if hit.any():
            lo_list.append(t_prev[hit])
            hi_list.append(t[hit])
            id_list.append(idx[hit])
        step = np.maximum(np.float32(_RELAX) * f / rate[idx], np.maximum(np.float32(_MINREL) * t, np.float32(0.01)))
        t_prev = t
        t = t + step
        alive = (~hit) & (t_prev < t_leave[idx])
        idx, t, t_prev = idx[alive], t[alive], t_prev[alive]
    if not id_list:
        return out
    lo = np.concatenate(lo_list)
    hi = np.concatenate(hi_list)
    ids = np.concatenate(id_list)
    dd = d[ids]
    for _ in range(bisections):
        mid = np.float32(0.5) * (lo + hi)
        f = (a0 + mid * da[ids]) - ter.height(o[0] + mid * dd[:, 0], o[1] + mid * dd[:, 1])
        below = f <= 0
        hi = np.where(below, mid, hi)
        lo = np.where(below, lo, mid)
    out[ids] = hi
    return out.astype(np.float64)


def _object_boxes(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Per object (trees then buildings): (K, 8, 3) NED bounding-box corners and (K,) kind (0 tree, 1 bld)."""
    ob = scene.objects
    def corners(ne, r, a_lo, a_hi):
        sx = np.array([-1, 1, -1, 1, -1, 1, -1, 1])[None, :]
        sy = np.array([-1, -1, 1, 1, -1, -1, 1, 1])[None, :]
        sz = np.array([0, 0, 0, 0, 1, 1, 1, 1])[None, :]
        n_ = ne[:, :1] + sx * r[:, None]
        e_ = ne[:, 1:] + sy * r[:, None]
        dn = -(a_lo[:, None] + sz * (a_hi - a_lo)[:, None])
        return np.stack([n_, e_, dn], -1)
    ct = corners(ob.tree_ne, ob.crown_r, ob.ground - 1.0, ob.top)
    cb = corners(ob.bld_ne, np.linalg.norm(ob.half, axis=1), ob.bottom, ob.roof)
    return np.concatenate([ct, cb]), np.r_[np.zeros(len(ct), int), np.ones(len(cb), int)]


def render(scene: Scene, position: np.ndarray, attitude: np.ndarray,
           resolution: int) -> tuple[np.ndarray, np.ndarray]:
    """Render one frame.

    Args:
        position: (3,) camera centre, metres, NED.
        attitude: (4,) body->world quaternion (w, x, y, z).
        resolution: image side W in pixels.

    Returns:
        rgb: (W, W, 3) uint8 (RGB order).
        depth: (W, W) float32 z-depth in metres; sky (and anything beyond MAX_DEPTH_M) = SKY_DEPTH_M.
    """
    o = np.asarray(position, dtype=np.float64)
    r_wc = camera_to_world(attitude)
    cam = camera_rays(resolution)
    d = cam @ r_wc.T
    n_pix = len(d)
    f = resolution / 2.0

    t = march_terrain(scene, o, d)
    mat = np.zeros(n_pix, dtype=np.int8)
    normal = np.zeros((n_pix, 3))
    tint = np.zeros((n_pix, 3))
    wall_u = np.zeros(n_pix)

    # Objects: intersect only the pixels inside each object's projected bounding box.
    ob = scene.objects
    boxes, kind = _object_boxes(scene)
    if len(boxes):
        xc = (boxes - o) @ r_wc  # (K, 8, 3) camera coordinates
        z = xc[..., 2]
        near = (z > _NEAR).any(axis=1) & ((np.linalg.norm(boxes - o, axis=-1).min(axis=1)) < MAX_DEPTH_M)
        # Clip the boxes by the near plane: corners in front + crossings of the 12 edges.
        a, b = xc[:, _EDGES[:, 0]], xc[:, _EDGES[:, 1]]
        za, zb = a[..., 2], b[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            s_ = (_NEAR - za) / (zb - za)
        cross = a + s_[..., None] * (b - a)
        cross[~((za - _NEAR) * (zb - _NEAR) < 0)] = np.nan
        pts = np.concatenate([np.where((z > _NEAR)[..., None], xc, np.nan), cross], axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            u = f * pts[..., 0] / pts[..., 2] + f
            v = f * pts[..., 1] / pts[..., 2] + f
        zmin = np.where((z <= _NEAR).any(axis=1), 0.0, z.min(axis=1))
        # Front to back, so that pixels already covered by something nearer are skipped.
        for k in np.nonzero(near)[0][np.argsort(zmin[near], kind="stable")]:
            u0 = max(int(np.floor(np.nanmin(u[k]))), 0)
            u1 = min(int(np.ceil(np.nanmax(u[k]))) + 1, resolution)
            v0 = max(int(np.floor(np.nanmin(v[k]))), 0)
            v1 = min(int(np.ceil(np.nanmax(v[k]))) + 1, resolution)
            if u0 >= u1 or v0 >= v1:
                continue
            pix = (np.arange(v0, v1)[:, None] * resolution + np.arange(u0, u1)[None, :]).ravel()
            pix = pix[t[pix] > zmin[k]]
            if len(pix) == 0:
                continue
            dp = d[pix]
            if kind[k] == 0:
                i = k
                c = ob.tree_ne[i]
                tt, nt = hit_vertical_cylinder(o, dp, c, ob.trunk_r[i], ob.ground[i] - 1.0, ob.crown_base[i])
                tc, nc = hit_vertical_cone(o, dp, c, ob.crown_r[i], ob.crown_base[i], ob.top[i])
                crown = tc < tt
                th = np.where(crown, tc, tt)
                nh = np.where(crown[:, None], nc, nt)
                mh = np.where(crown, MAT_FOLIAGE, MAT_TRUNK)
                col = np.where(crown[:, None], ob.tree_tint[i], np.array([0.30, 0.20, 0.12]))
                uh = np.zeros(len(pix))
            else:
                i = k - len(ob.tree_ne)
                th, nh, uh = hit_box(o, dp, ob.bld_ne[i], ob.half[i], ob.yaw[i], ob.bottom[i], ob.roof[i])
                roof = nh[:, 2] < -0.5
                mh = np.where(roof, MAT_ROOF, MAT_WALL)
                col = np.where(roof[:, None], np.asarray(scene.climate.roof), ob.bld_tint[i])
            closer = th < t[pix]
            if not closer.any():
                continue
            p = pix[closer]
            t[p] = th[closer]
            normal[p] = nh[closer]
            mat[p] = mh[closer]
            tint[p] = col[closer]
            wall_u[p] = uh[closer]

    rgb = _shade(scene, o, d, t, mat, normal, tint, wall_u, f)
    depth = np.where(np.isfinite(t), t, SKY_DEPTH_M).astype(np.float32)
    img = np.clip(rgb * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return img.reshape(resolution, resolution, 3), depth.reshape(resolution, resolution)


def _smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    s = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return s * s * (3 - 2 * s)


def _shade(scene: Scene, o, d, t, mat, normal, tint, wall_u, focal) -> np.ndarray:
    """(n, 3) colours in [0, 1] of every ray (terrain / objects shaded, fogged; sky elsewhere)."""
    cl = scene.climate
    ter = scene.terrain
    n_pix = len(d)
    ray_len = np.linalg.norm(d, axis=1)
    dirn = d / ray_len[:, None]
    rgb = np.zeros((n_pix, 3))

    # Sky: vertical gradient + clouds painted at infinity (function of the direction only).
    sky = ~np.isfinite(t)
    if sky.any():
        ds = dirn[sky]
        up = -ds[:, 2]
        g = _smoothstep(-0.05, 0.6, up)[:, None]
        col = (1 - g) * np.asarray(cl.sky_horizon) + g * np.asarray(cl.sky_zenith)
        if cl.cloud_cover > 0:
            s = 12.0 / np.maximum(up + 0.08, 0.03)
            cn = sample_periodic(scene.clouds, ds[:, 1] * s, ds[:, 0] * s)
            cn = cn + 0.25 * sample_periodic(scene.patches, ds[:, 1] * s * 0.7, ds[:, 0] * s * 0.7)
            thr = 1.2 - 2.4 * cl.cloud_cover
            cover = _smoothstep(thr, thr + 1.0, cn) * _smoothstep(-0.02, 0.15, up)
            col = col * (1 - cover[:, None]) + cover[:, None] * np.asarray(cl.cloud) * (0.85 + 0.15 * g)
        rgb[sky] = col

    hit = ~sky
    if not hit.any():
        return rgb
    th = t[hit]
    p = o + th[:, None] * d[hit]
    north, east, alt = p[:, 0], p[:, 1], -p[:, 2]
    m = mat[hit]
    nrm = normal[hit]
    is_ter = m == MAT_TERRAIN
    if is_ter.any():
        nt = ter.normal(north[is_ter], east[is_ter])
        nrm[is_ter] = nt * np.array([1.0, 1.0, -1.0])  # (north, east, up) -> NED
    dist = th * ray_len[hit]

    # High-frequency detail, each octave faded out before it aliases (full weight for texels of at
    # least two pixel footprints, zero at one footprint).
    footprint = dist / focal / np.maximum(np.abs((nrm * dirn[hit]).sum(1)), 0.3)
    tu = north + 0.61 * alt
    tv = east - 0.37 * alt
    detail = np.zeros(len(th))
    for k, texel in enumerate(_DETAIL_TEXEL_M):
        w = np.clip(texel / footprint - 1.0, 0.0, 1.0)
        if not w.any():
            continue
        detail += w * sample_periodic(scene.detail, tu / texel + 37.0 * k, tv / texel + 11.0 * k)
    detail *= 0.6

    base = tint[hit].copy()
    if is_ter.any():
        nt = -nrm[is_ter, 2]  # up component
        slope = 1.0 - nt
        rel = (alt[is_ter] - ter.h_min) / max(ter.h_max - ter.h_min, 1e-3)
        patch = sample_periodic(scene.patches, east[is_ter] / 6.0, north[is_ter] / 6.0)
        dry = _smoothstep(0.2, 1.3, patch)[:, None]
        col = (1 - dry) * np.asarray(cl.grass) + dry * np.asarray(cl.grass_dry)
        w_rock = _smoothstep(0.18, 0.35, slope + 0.05 * detail[is_ter])[:, None]
        col = (1 - w_rock) * col + w_rock * np.asarray(cl.rock)
        w_snow = (_smoothstep(cl.snow_line, cl.snow_line + 0.1, rel + 0.05 * patch)
                  * (1 - _smoothstep(0.35, 0.5, slope)))[:, None]
        col = (1 - w_snow) * col + w_snow * np.asarray(cl.snow)
        base[is_ter] = col
    is_wall = m == MAT_WALL
    if is_wall.any():
        wu = wall_u[hit][is_wall]
        wa = alt[is_wall]
        win = (np.abs((wu / 2.5) % 1.0 - 0.5) < 0.18) & (np.abs((wa / 3.0) % 1.0 - 0.55) < 0.2)
        base[is_wall] = np.where(win[:, None], np.array([0.15, 0.18, 0.25]), base[is_wall])
    is_fol = m == MAT_FOLIAGE
    if is_fol.any():
        detail[is_fol] *= 1.6

    sun = np.asarray(cl.sun_dir_neu, dtype=np.float64)
    sun = sun / np.linalg.norm(sun)
    sun_ned = np.array([sun[0], sun[1], -sun[2]])
    lambert = np.clip(nrm @ sun_ned, 0.0, 1.0)
    light = cl.ambient + cl.sun * lambert
    col = base * light[:, None] * np.clip(1.0 + 0.9 * detail, 0.25, 2.2)[:, None]

    fog = np.exp(-dist / cl.fog_m)[:, None]
    col = fog * col + (1 - fog) * np.asarray(cl.sky_horizon)
    rgb[hit] = col
    return np.clip(rgb, 0.0, 1.0)
