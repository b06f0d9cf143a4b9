"""The numba CPU kernels: the NumPy reference's arithmetic, parallel over image bands and rows.

Every kernel computes what its twin in :mod:`coexist.depth._numpy_kernels` computes, with the
same float64 expressions in the same order, so results match (tested). Writes never race: the
rasteriser splits the image into horizontal bands (one thread owns a band and draws every face
that reaches it, in face order), the other kernels parallelise over rows.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from coexist.depth._numpy_kernels import (
    BACKGROUND,
    NO_DATA,
    OBSTACLE,
    OUT_OF_RANGE,
    ROBOT,
    SHADOW,
    SPECKLE,
)

#: A prime above any image height or band count: ``i -> (i * _SCATTER) % n`` is a permutation.
_SCATTER = 7919


def _jit(parallel: bool = False):  # type: ignore[no-untyped-def]
    return nb.njit(cache=True, nogil=True, error_model="numpy", parallel=parallel)


@_jit(parallel=True)
def _project(verts, vtf, tfs, fx, fy, cx, cy, out):  # type: ignore[no-untyped-def]
    for i in nb.prange(verts.shape[0]):
        k = vtf[i]
        x, y, z = verts[i, 0], verts[i, 1], verts[i, 2]
        pz = tfs[k, 2, 0] * x + tfs[k, 2, 1] * y + tfs[k, 2, 2] * z + tfs[k, 2, 3]
        px = tfs[k, 0, 0] * x + tfs[k, 0, 1] * y + tfs[k, 0, 2] * z + tfs[k, 0, 3]
        py = tfs[k, 1, 0] * x + tfs[k, 1, 1] * y + tfs[k, 1, 2] * z + tfs[k, 1, 3]
        out[i, 0] = fx * px / pz + cx
        out[i, 1] = fy * py / pz + cy
        out[i, 2] = pz


@_jit()
def _draw_rows(proj, faces, f, label, x0, x1, ya, yb, depth, ids):  # type: ignore[no-untyped-def]
    a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
    u0, v0, z0 = proj[a, 0], proj[a, 1], proj[a, 2]
    u1, v1, z1 = proj[b, 0], proj[b, 1], proj[b, 2]
    u2, v2, z2 = proj[c, 0], proj[c, 1], proj[c, 2]
    area = (u1 - u0) * (v2 - v0) - (u2 - u0) * (v1 - v0)
    inv = 1.0 / area
    for yi in range(ya, yb + 1):
        y = float(yi)
        for xi in range(x0, x1 + 1):
            x = float(xi)
            w0 = ((u1 - x) * (v2 - y) - (u2 - x) * (v1 - y)) * inv
            if w0 < 0:
                continue
            w1 = ((u2 - x) * (v0 - y) - (u0 - x) * (v2 - y)) * inv
            if w1 < 0:
                continue
            w2 = ((u0 - x) * (v1 - y) - (u1 - x) * (v0 - y)) * inv
            if w2 < 0:
                continue
            z = 1.0 / (w0 / z0 + w1 / z1 + w2 / z2)
            if z < depth[yi, xi]:
                depth[yi, xi] = z
                ids[yi, xi] = label


@_jit(parallel=True)
def _setup(proj, faces, height, width, znear, cull, box):  # type: ignore[no-untyped-def]
    # box[f] = (x0, x1, y0, y1) of the pixel centres a face may cover; x0 > x1 when none
    for f in nb.prange(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        box[f, 0], box[f, 1] = 1, 0
        u0, v0, z0 = proj[a, 0], proj[a, 1], proj[a, 2]
        u1, v1, z1 = proj[b, 0], proj[b, 1], proj[b, 2]
        u2, v2, z2 = proj[c, 0], proj[c, 1], proj[c, 2]
        if z0 < znear or z1 < znear or z2 < znear:
            continue
        area = (u1 - u0) * (v2 - v0) - (u2 - u0) * (v1 - v0)
        if (area > -1e-12) if cull else (abs(area) < 1e-12):
            continue
        x0 = max(math.ceil(min(u0, u1, u2)), 0)
        x1 = min(math.floor(max(u0, u1, u2)), width - 1)
        y0 = max(math.ceil(min(v0, v1, v2)), 0)
        y1 = min(math.floor(max(v0, v1, v2)), height - 1)
        if x0 > x1 or y0 > y1:
            continue
        box[f, 0], box[f, 1], box[f, 2], box[f, 3] = x0, x1, y0, y1


@_jit()
def _compact(box):  # type: ignore[no-untyped-def]
    out = np.empty(box.shape[0], np.int64)
    n = 0
    for f in range(box.shape[0]):
        if box[f, 0] <= box[f, 1]:
            out[n] = f
            n += 1
    return out[:n]


@_jit(parallel=True)
def _rasterize(proj, faces, fid, height, width, znear, cull, nbands, depth, ids):  # type: ignore[no-untyped-def]
    box = np.empty((faces.shape[0], 4), np.int64)
    _setup(proj, faces, height, width, znear, cull, box)
    live = _compact(box)
    for i in nb.prange(height * width):
        depth.flat[i] = np.inf
        ids.flat[i] = -1
    for i in nb.prange(nbands):
        band = (i * _SCATTER) % nbands  # spread neighbouring bands over the threads
        r0 = band * height // nbands
        r1 = (band + 1) * height // nbands - 1
        for j in range(live.shape[0]):
            f = live[j]
            ya = max(box[f, 2], r0)
            yb = min(box[f, 3], r1)
            if ya <= yb:
                _draw_rows(proj, faces, f, fid[f], box[f, 0], box[f, 1], ya, yb, depth, ids)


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
    proj = np.empty((verts.shape[0], 3))
    _project(verts, vtf, tfs, fx, fy, cx, cy, proj)
    depth = np.empty((height, width), np.float32)
    ids = np.empty((height, width), np.int16)
    nbands = max(1, min(height, 4 * nb.get_num_threads()))
    _rasterize(proj, faces, fid, height, width, znear, cull, nbands, depth, ids)
    return depth, ids


@_jit(parallel=True)
def _label(dr, dv, ds, bg, near, far, max_depth, surface_tol, rim_tol, bg_margin, df, labels):  # type: ignore[no-untyped-def]
    h, w = dr.shape
    md = np.float32(max_depth)
    for y in nb.prange(h):
        for x in range(w):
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
            df[y, x] = d if lab == OBSTACLE else md


@_jit(parallel=True)
def _erode(src, r, max_depth, out):  # type: ignore[no-untyped-def]
    # grey erosion of the obstacles (max filter): only obstacle pixels can stay below max_depth
    h, w = src.shape
    md = np.float32(max_depth)
    for y in nb.prange(h):
        for x in range(w):
            m = src[y, x]
            if m >= md:
                out[y, x] = md
                continue
            for dy in range(-r, r + 1):
                yy = min(max(y + dy, 0), h - 1)
                for dx in range(-r, r + 1):
                    xx = min(max(x + dx, 0), w - 1)
                    m = max(m, src[yy, xx])
            out[y, x] = m


@_jit()
def _dilate_scatter(src, r, max_depth, out):  # type: ignore[no-untyped-def]
    # grey dilation (min filter) by scattering the few pixels below max_depth; out holds
    # max_depth on entry. Serial: neighbours overlap; the pixels are few.
    h, w = src.shape
    md = np.float32(max_depth)
    for y in range(h):
        for x in range(w):
            m = src[y, x]
            if m >= md:
                continue
            for yy in range(max(y - r, 0), min(y + r, h - 1) + 1):
                for xx in range(max(x - r, 0), min(x + r, w - 1) + 1):
                    if m < out[yy, xx]:
                        out[yy, xx] = m


@_jit(parallel=True)
def _relabel(df, max_depth, labels):  # type: ignore[no-untyped-def]
    h, w = df.shape
    md = np.float32(max_depth)
    for y in nb.prange(h):
        for x in range(w):
            if labels[y, x] == OBSTACLE and df[y, x] >= md:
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
    df = np.empty(dr.shape, np.float32)
    labels = np.empty(dr.shape, np.uint8)
    _label(dr, dv, ds, bg, near, far, max_depth, surface_tol, rim_tol, bg_margin, df, labels)
    if open_radius > 0:
        tmp = np.empty_like(df)
        _erode(df, open_radius, max_depth, tmp)
        df = np.full(dr.shape, np.float32(max_depth), np.float32)
        _dilate_scatter(tmp, open_radius, max_depth, df)
        _relabel(df, max_depth, labels)
    return df, labels


@_jit(parallel=True)
def _integral(df, max_depth, S):  # type: ignore[no-untyped-def]
    h, w = df.shape
    for y in nb.prange(h):
        acc = 0
        S[y + 1, 0] = 0
        for x in range(w):
            if df[y, x] < max_depth:
                acc += 1
            S[y + 1, x + 1] = acc
    for x in range(w + 1):
        S[0, x] = 0
    for y in range(1, h + 1):  # row by row: contiguous, vectorised
        for x in range(w + 1):
            S[y, x] += S[y - 1, x]


@_jit()
def _half(d, f, rho, limit):  # type: ignore[no-untyped-def]
    den = d - rho
    if den <= 1e-6:
        return limit
    return min(int(math.ceil(rho * f / den)), limit)


@_jit(parallel=True)
def _distances(dv, ids, candidate, df, max_depth, fx, fy, cx, cy, rho, S, dist, arg):  # type: ignore[no-untyped-def]
    h, w = dv.shape
    nl = candidate.shape[0]
    for i in nb.prange(h):
        y = (i * _SCATTER) % h  # the robot's rows are contiguous: spread them over the threads
        for x in range(w):
            dist[y, x] = np.inf
            arg[y, x] = -1
            k = ids[y, x]
            if k < 0 or k >= nl or not candidate[k]:
                continue
            d = float(dv[y, x])
            if not math.isfinite(d):
                continue
            hx = _half(d, fx, rho, w)
            hy = _half(d, fy, rho, h)
            xa, xb = max(x - hx, 0), min(x + hx, w - 1)
            ya, yb = max(y - hy, 0), min(y + hy, h - 1)
            if S[yb + 1, xb + 1] - S[ya, xb + 1] - S[yb + 1, xa] + S[ya, xa] == 0:
                continue
            px = (x - cx) * d
            py = (y - cy) * d
            best = np.inf
            bi = -1
            for yy in range(ya, yb + 1):
                if S[yy + 1, xb + 1] - S[yy, xb + 1] - S[yy + 1, xa] + S[yy, xa] == 0:
                    continue  # no obstacle in this row of the window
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
    h, w = dv.shape
    S = np.empty((h + 1, w + 1), np.int32)
    _integral(df, max_depth, S)
    dist = np.empty((h, w), np.float32)
    arg = np.empty((h, w), np.int32)
    _distances(dv, ids, candidate, df, max_depth, fx, fy, cx, cy, rho, S, dist, arg)
    return dist, arg
