# mypy: ignore-errors
# (numba.cuda kernels: cuda.grid() and the kernel[grid, block] launches are typed by numba)
"""The numba.cuda kernels: the NumPy reference's arithmetic, one GPU thread per face or pixel.

The z-buffer packs (depth quantised to 1 um, face index) into one uint64 and keeps the
minimum with ``cuda.atomic.min``: the nearest face wins, ties go to the lower face index (the
CPU kernels' "first drawn wins"). Depths therefore match the CPU to 1 um, ids exactly except at
sub-micrometre ties. Tested on numba's CUDA simulator (``NUMBA_ENABLE_CUDASIM=1``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import cuda

from coexist.depth._numpy_kernels import (
    BACKGROUND,
    NO_DATA,
    OBSTACLE,
    OUT_OF_RANGE,
    ROBOT,
    SHADOW,
    SPECKLE,
)

_EMPTY = np.uint64(0xFFFFFFFFFFFFFFFF)
_TPB = 128
_TPB2 = (16, 8)


def _grid2(h: int, w: int) -> tuple[tuple[int, int], tuple[int, int]]:
    return ((w + _TPB2[0] - 1) // _TPB2[0], (h + _TPB2[1] - 1) // _TPB2[1]), _TPB2


@cuda.jit
def _project(verts, vtf, tfs, fx, fy, cx, cy, out):  # type: ignore[no-untyped-def]
    i = cuda.grid(1)
    if i >= verts.shape[0]:
        return
    k = vtf[i]
    x, y, z = verts[i, 0], verts[i, 1], verts[i, 2]
    pz = tfs[k, 2, 0] * x + tfs[k, 2, 1] * y + tfs[k, 2, 2] * z + tfs[k, 2, 3]
    px = tfs[k, 0, 0] * x + tfs[k, 0, 1] * y + tfs[k, 0, 2] * z + tfs[k, 0, 3]
    py = tfs[k, 1, 0] * x + tfs[k, 1, 1] * y + tfs[k, 1, 2] * z + tfs[k, 1, 3]
    out[i, 0] = fx * px / pz + cx
    out[i, 1] = fy * py / pz + cy
    out[i, 2] = pz


@cuda.jit
def _raster(proj, faces, height, width, znear, cull, zbuf):  # type: ignore[no-untyped-def]
    f = cuda.grid(1)
    if f >= faces.shape[0]:
        return
    a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
    u0, v0, z0 = proj[a, 0], proj[a, 1], proj[a, 2]
    u1, v1, z1 = proj[b, 0], proj[b, 1], proj[b, 2]
    u2, v2, z2 = proj[c, 0], proj[c, 1], proj[c, 2]
    if z0 < znear or z1 < znear or z2 < znear:
        return
    area = (u1 - u0) * (v2 - v0) - (u2 - u0) * (v1 - v0)
    if cull:
        if area > -1e-12:
            return
    elif abs(area) < 1e-12:
        return
    x0 = max(int(math.ceil(min(u0, u1, u2))), 0)
    x1 = min(int(math.floor(max(u0, u1, u2))), width - 1)
    y0 = max(int(math.ceil(min(v0, v1, v2))), 0)
    y1 = min(int(math.floor(max(v0, v1, v2))), height - 1)
    inv = 1.0 / area
    for yi in range(y0, y1 + 1):
        y = float(yi)
        for xi in range(x0, x1 + 1):
            x = float(xi)
            w0 = ((u1 - x) * (v2 - y) - (u2 - x) * (v1 - y)) * inv
            w1 = ((u2 - x) * (v0 - y) - (u0 - x) * (v2 - y)) * inv
            w2 = ((u0 - x) * (v1 - y) - (u1 - x) * (v0 - y)) * inv
            if w0 >= 0 and w1 >= 0 and w2 >= 0:
                z = 1.0 / (w0 / z0 + w1 / z1 + w2 / z2)
                key = (np.uint64(z * 1e6) << np.uint64(32)) | np.uint64(f)
                cuda.atomic.min(zbuf, yi * width + xi, key)


@cuda.jit
def _resolve(zbuf, fid, width, depth, ids):  # type: ignore[no-untyped-def]
    x, y = cuda.grid(2)
    if y >= depth.shape[0] or x >= width:
        return
    key = zbuf[y * width + x]
    if key == _EMPTY:
        depth[y, x] = np.inf
        ids[y, x] = -1
    else:
        depth[y, x] = float(key >> np.uint64(32)) * 1e-6
        ids[y, x] = fid[key & np.uint64(0xFFFFFFFF)]


def render(
    verts: np.ndarray,
    vtf: np.ndarray,
    tfs: np.ndarray,
    faces: np.ndarray,
    fid: np.ndarray,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    height: int,
    width: int,
    znear: float,
    cull: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    proj = cuda.device_array((verts.shape[0], 3), np.float64)
    nv = verts.shape[0]
    _project[(nv + _TPB - 1) // _TPB, _TPB](
        cuda.to_device(verts), cuda.to_device(vtf), cuda.to_device(tfs), fx, fy, cx, cy, proj
    )
    zbuf = cuda.to_device(np.full(height * width, _EMPTY, np.uint64))
    nf = faces.shape[0]
    _raster[(nf + _TPB - 1) // _TPB, _TPB](
        proj, cuda.to_device(faces), height, width, znear, cull, zbuf
    )
    depth = cuda.device_array((height, width), np.float32)
    ids = cuda.device_array((height, width), np.int16)
    _resolve[_grid2(height, width)](zbuf, cuda.to_device(fid), width, depth, ids)
    return depth.copy_to_host(), ids.copy_to_host()


@cuda.jit
def _label(dr, dv, ds, bg, near, far, max_depth, surface_tol, rim_tol, bg_margin, df, labels):  # type: ignore[no-untyped-def]
    x, y = cuda.grid(2)
    if y >= dr.shape[0] or x >= dr.shape[1]:
        return
    d = dr[y, x]
    lab = OBSTACLE
    if not d > 0:
        lab = NO_DATA
    elif d < near or d > far:
        lab = OUT_OF_RANGE
    elif d >= dv[y, x]:
        s = ds[y, x]
        lim = s + surface_tol if math.isfinite(s) else dv[y, x] + rim_tol
        lab = ROBOT if d <= lim else SHADOW
    elif bg[y, x] > 0 and d >= bg[y, x] - bg_margin:
        lab = BACKGROUND
    labels[y, x] = lab
    df[y, x] = d if lab == OBSTACLE else max_depth


@cuda.jit
def _max3(src, r, out):  # type: ignore[no-untyped-def]
    x, y = cuda.grid(2)
    h, w = src.shape
    if y >= h or x >= w:
        return
    m = src[y, x]
    for dy in range(-r, r + 1):
        yy = min(max(y + dy, 0), h - 1)
        for dx in range(-r, r + 1):
            m = max(m, src[yy, min(max(x + dx, 0), w - 1)])
    out[y, x] = m


@cuda.jit
def _min3(src, r, max_depth, out, labels):  # type: ignore[no-untyped-def]
    x, y = cuda.grid(2)
    h, w = src.shape
    if y >= h or x >= w:
        return
    m = src[y, x]
    for dy in range(-r, r + 1):
        yy = min(max(y + dy, 0), h - 1)
        for dx in range(-r, r + 1):
            m = min(m, src[yy, min(max(x + dx, 0), w - 1)])
    out[y, x] = m
    if labels[y, x] == OBSTACLE and m >= max_depth:
        labels[y, x] = SPECKLE


def robot_filter(
    dr: np.ndarray,
    dv: np.ndarray,
    ds: np.ndarray,
    bg: np.ndarray,
    near: float,
    far: float,
    max_depth: float,
    surface_tol: float,
    rim_tol: float,
    bg_margin: float,
    open_radius: int,
) -> tuple[np.ndarray, np.ndarray]:
    h, w = dr.shape
    grid = _grid2(h, w)
    md = np.float32(max_depth)
    df = cuda.device_array((h, w), np.float32)
    labels = cuda.device_array((h, w), np.uint8)
    _label[grid](
        cuda.to_device(dr),
        cuda.to_device(dv),
        cuda.to_device(np.ascontiguousarray(ds)),
        cuda.to_device(np.ascontiguousarray(bg)),
        np.float32(near),
        np.float32(far),
        md,
        np.float32(surface_tol),
        np.float32(rim_tol),
        np.float32(bg_margin),
        df,
        labels,
    )
    if open_radius > 0:
        tmp = cuda.device_array((h, w), np.float32)
        _max3[grid](df, open_radius, tmp)
        _min3[grid](tmp, open_radius, md, df, labels)
    return df.copy_to_host(), labels.copy_to_host()


@cuda.jit
def _distances(dv, ids, candidate, df, max_depth, fx, fy, cx, cy, rho, S, dist, arg):  # type: ignore[no-untyped-def]
    x, y = cuda.grid(2)
    h, w = dv.shape
    if y >= h or x >= w:
        return
    dist[y, x] = np.inf
    arg[y, x] = -1
    k = ids[y, x]
    if k < 0 or k >= candidate.shape[0] or not candidate[k]:
        return
    d = float(dv[y, x])
    if not math.isfinite(d):
        return
    den = d - rho
    hx = w if den <= 1e-6 else min(int(math.ceil(rho * fx / den)), w)
    hy = h if den <= 1e-6 else min(int(math.ceil(rho * fy / den)), h)
    xa, xb = max(x - hx, 0), min(x + hx, w - 1)
    ya, yb = max(y - hy, 0), min(y + hy, h - 1)
    if S[yb + 1, xb + 1] - S[ya, xb + 1] - S[yb + 1, xa] + S[ya, xa] == 0:
        return
    px = (x - cx) * d
    py = (y - cy) * d
    best = np.inf
    bi = -1
    for yy in range(ya, yb + 1):
        for xx in range(xa, xb + 1):
            o = df[yy, xx]
            if not o < max_depth:
                continue
            dfc = max(float(o), d)
            vx = ((xx - cx) * dfc - px) / fx
            vy = ((yy - cy) * dfc - py) / fy
            vz = dfc - d
            dd = math.sqrt(vx * vx + vy * vy + vz * vz)
            if dd < best:
                best = dd
                bi = yy * w + xx
    dist[y, x] = best
    arg[y, x] = bi


def distances(
    dv: np.ndarray,
    ids: np.ndarray,
    candidate: np.ndarray,
    df: np.ndarray,
    max_depth: float,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    rho: float,
) -> tuple[np.ndarray, np.ndarray]:
    from coexist.depth._numpy_kernels import integral

    h, w = dv.shape
    S = integral(df < max_depth)  # small; a device scan is not worth it at 512 x 424
    dist = cuda.device_array((h, w), np.float32)
    arg = cuda.device_array((h, w), np.int32)
    _distances[_grid2(h, w)](
        cuda.to_device(dv),
        cuda.to_device(ids),
        cuda.to_device(candidate),
        cuda.to_device(df),
        np.float32(max_depth),
        fx,
        fy,
        cx,
        cy,
        rho,
        cuda.to_device(S),
        dist,
        arg,
    )
    return dist.copy_to_host(), arg.copy_to_host()
