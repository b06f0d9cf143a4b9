"""The NumPy reference kernels: slow, written to be obviously right; the fast ones match them.

Conventions shared by every backend (see :mod:`coexist.depth.backends`):

- pixel centres at integer coordinates ``(u, v) = (column, row)``;
- a virtual depth image holds ``+inf`` where no robot is rendered, its id image ``-1``;
- a filtered depth image holds ``max_depth`` where there is no obstacle;
- a distance image holds ``+inf`` where no obstacle lies in the pixel's surveillance window,
  its argument image ``-1`` (else the flat index ``row * W + col`` of the nearest obstacle pixel).
"""

from __future__ import annotations

import math

import numpy as np

# Labels of the robot filter (values of coexist.depth.filter.Label).
NO_DATA, OUT_OF_RANGE, OBSTACLE, ROBOT, SHADOW, BACKGROUND, SPECKLE = 0, 1, 2, 3, 4, 5, 6


def project(
    verts: np.ndarray, vtf: np.ndarray, tfs: np.ndarray, fx: float, fy: float, cx: float, cy: float
) -> np.ndarray:
    """(V, 3) pixel coordinates and depth ``(u, v, z)`` of mesh vertices.

    Args:
        verts: (V, 3) vertices in their mesh frame [m].
        vtf: (V,) index into ``tfs`` of each vertex's transform.
        tfs: (L, 3, 4) camera-from-mesh transforms [m].
    """
    out = np.empty((len(verts), 3))
    for k in range(len(tfs)):
        sel = vtf == k
        p = verts[sel] @ tfs[k, :, :3].T + tfs[k, :, 3]
        out[sel, 2] = p[:, 2]
        out[sel, 0] = fx * p[:, 0] / p[:, 2] + cx
        out[sel, 1] = fy * p[:, 1] / p[:, 2] + cy
    return out


def rasterize(
    proj: np.ndarray,
    faces: np.ndarray,
    fid: np.ndarray,
    height: int,
    width: int,
    znear: float,
    cull: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Z-buffer of triangles: nearest depth (H, W) float32 [m] and its face id (H, W) int16.

    A pixel is covered when its centre is inside or on the edge of a projected triangle; the
    depth is interpolated perspective-correctly (1/z is linear in the image). Faces with a
    vertex nearer than ``znear`` [m] are skipped (no clipping: the robot is never that close to
    the camera). Faces are drawn in order and a later one wins only if strictly nearer.
    With ``cull`` faces seen from behind are skipped: with outward (counter-clockwise) winding a
    face the camera sees from outside has a negative signed area in the image (u right, v down).
    """
    depth = np.full((height, width), np.inf, dtype=np.float32)
    ids = np.full((height, width), -1, dtype=np.int16)
    for f in range(len(faces)):
        a, b, c = faces[f]
        u0, v0, z0 = proj[a]
        u1, v1, z1 = proj[b]
        u2, v2, z2 = proj[c]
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
        inv = 1.0 / area
        x = np.arange(x0, x1 + 1, dtype=np.float64)[None, :]
        y = np.arange(y0, y1 + 1, dtype=np.float64)[:, None]
        w0 = ((u1 - x) * (v2 - y) - (u2 - x) * (v1 - y)) * inv
        w1 = ((u2 - x) * (v0 - y) - (u0 - x) * (v2 - y)) * inv
        w2 = ((u0 - x) * (v1 - y) - (u1 - x) * (v0 - y)) * inv
        inside = (w0 >= 0) & (w1 >= 0) & (w2 >= 0)
        z = 1.0 / (w0 / z0 + w1 / z1 + w2 / z2)
        block = depth[y0 : y1 + 1, x0 : x1 + 1]
        closer = inside & (z < block)
        block[closer] = z[closer]
        ids[y0 : y1 + 1, x0 : x1 + 1][closer] = fid[f]
    return depth, ids


def _extremum_filter(img: np.ndarray, r: int, op: np.ufunc) -> np.ndarray:
    """Grey dilation (``np.maximum``) or erosion (``np.minimum``) over a (2r+1)^2 square."""
    p = np.pad(img, r, mode="edge")
    h, w = img.shape
    out = img.copy()
    for dy in range(2 * r + 1):
        for dx in range(2 * r + 1):
            op(out, p[dy : dy + h, dx : dx + w], out=out)
    return out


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
    """The paper's robot filter ``d_f = d_r if d_r < d_v else max_depth`` with labels.

    Args:
        dr: (H, W) real depth [m], 0 = no data.
        dv: (H, W) padded virtual depth [m], inf = no robot.
        ds: (H, W) unpadded virtual depth [m], inf = none (the padding's rim).
        bg: (H, W) static background depth [m], 0 = none.
        near, far: sensor range [m].
        max_depth: value of ``d_f`` where there is no obstacle [m].
        surface_tol: a pixel behind ``d_v`` is robot while ``d_r <= ds + surface_tol`` [m].
        rim_tol: on the rim (``ds`` inf) robot while ``d_r <= dv + rim_tol`` [m].
        bg_margin: background where ``d_r >= bg - bg_margin`` [m].
        open_radius: radius of the grey opening that removes obstacle speckle [px], 0 = off.

    Returns:
        ``(d_f, labels)``: (H, W) float32 [m] and (H, W) uint8 labels.
    """
    labels = np.full(dr.shape, OBSTACLE, dtype=np.uint8)
    nodata = ~(dr > 0)
    oor = ~nodata & ((dr < near) | (dr > far))
    valid = ~nodata & ~oor
    behind = valid & (dr >= dv)
    lim = np.where(np.isfinite(ds), ds + surface_tol, dv + rim_tol)
    robot = behind & (dr <= lim)
    shadow = behind & ~robot
    background = valid & ~behind & (bg > 0) & (dr >= bg - bg_margin)
    labels[nodata] = NO_DATA
    labels[oor] = OUT_OF_RANGE
    labels[robot] = ROBOT
    labels[shadow] = SHADOW
    labels[background] = BACKGROUND
    df = np.where(labels == OBSTACLE, dr, np.float32(max_depth)).astype(np.float32)
    if open_radius > 0:
        df = _extremum_filter(
            _extremum_filter(df, open_radius, np.maximum), open_radius, np.minimum
        )
        labels[(labels == OBSTACLE) & (df >= np.float32(max_depth))] = SPECKLE
    return df, labels


def integral(mask: np.ndarray) -> np.ndarray:
    """(H + 1, W + 1) int32 summed-area table of a boolean image."""
    s = np.zeros((mask.shape[0] + 1, mask.shape[1] + 1), dtype=np.int32)
    s[1:, 1:] = np.cumsum(np.cumsum(mask, axis=0, dtype=np.int32), axis=1, dtype=np.int32)
    return s


def window_half_size(d: float, f: float, rho: float, limit: int) -> int:
    """Half-size [px] of the image of a cube of side 2 rho centred at depth ``d`` [m]."""
    den = d - rho
    if den <= 1e-6:
        return limit
    return min(int(math.ceil(rho * f / den)), limit)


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
    """Depth-space distance from every candidate robot pixel to the obstacles (SPEC section 3).

    For robot pixel P = (u_v, v_v, d_v) and obstacle pixel O = (u_f, v_f, d_f) inside the
    window of half-size ``ceil(rho f / (d_v - rho))`` around P, with ``d_f := d_v`` when
    ``d_f < d_v`` (the occlusion rule)::

        v_x = ((u_f - c_x) d_f - (u_v - c_x) d_v) / f_x
        v_y = ((v_f - c_y) d_f - (v_v - c_y) d_v) / f_y
        v_z = d_f - d_v,      d = |v|

    Args:
        dv: (H, W) padded virtual depth [m], inf = no robot.
        ids: (H, W) int16 link index of each robot pixel (-1 none).
        candidate: (L,) bool: which link indices may be reported.
        df: (H, W) filtered depth [m]; obstacle where ``df < max_depth``.

    Returns:
        ``(dist, arg)``: (H, W) float32 minimum distance [m] (inf: none) and (H, W) int32 flat
        index of the nearest obstacle pixel (-1: none).
    """
    h, w = dv.shape
    dist = np.full((h, w), np.inf, dtype=np.float32)
    arg = np.full((h, w), -1, dtype=np.int32)
    obst = df < max_depth
    S = integral(obst)
    ok_id = (ids >= 0) & candidate[np.clip(ids, 0, len(candidate) - 1)]
    for y, x in zip(*np.nonzero(ok_id & np.isfinite(dv)), strict=True):
        d = float(dv[y, x])
        hx = window_half_size(d, fx, rho, w)
        hy = window_half_size(d, fy, rho, h)
        xa, xb = max(x - hx, 0), min(x + hx, w - 1)
        ya, yb = max(y - hy, 0), min(y + hy, h - 1)
        if S[yb + 1, xb + 1] - S[ya, xb + 1] - S[yb + 1, xa] + S[ya, xa] == 0:
            continue
        win = df[ya : yb + 1, xa : xb + 1].astype(np.float64)
        m = win < max_depth
        dfc = np.maximum(win, d)  # occlusion rule
        uu = np.arange(xa, xb + 1, dtype=np.float64)[None, :]
        vv = np.arange(ya, yb + 1, dtype=np.float64)[:, None]
        vx = ((uu - cx) * dfc - (x - cx) * d) / fx
        vy = ((vv - cy) * dfc - (y - cy) * d) / fy
        vz = dfc - d
        dd = np.where(m, np.sqrt(vx * vx + vy * vy + vz * vz), np.inf)
        k = int(np.argmin(dd))
        dist[y, x] = dd.flat[k]
        ky, kx = divmod(k, xb - xa + 1)
        arg[y, x] = (ya + ky) * w + xa + kx
    return dist, arg


def patch(mask: np.ndarray, y: int, x: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixels ``(rows, cols)`` of the 8-connected region of the (H, W) bool ``mask`` holding
    the pixel ``(y, x)`` (which must be in it), in raster order."""
    from scipy import ndimage

    lab, _ = ndimage.label(mask, structure=np.ones((3, 3), bool))
    ys, xs = np.nonzero(lab == lab[y, x])
    return ys, xs


def region_minima(mask: np.ndarray, ids: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Flat indices (into the (H, W) window) of the first minimum of ``dist`` in each
    8-connected region of the ``mask`` pixels of one id: ids in increasing order, the regions
    of an id in the raster order of their first pixel (SciPy's labels)."""
    from scipy import ndimage

    out = []
    for k in np.unique(ids[mask]):
        lab, n = ndimage.label(mask & (ids == k), structure=np.ones((3, 3), bool))
        for r in range(1, n + 1):
            out.append(int(np.argmin(np.where(lab == r, dist, np.inf))))
    return np.array(out, dtype=np.int64)


def patch_point(
    dist: np.ndarray,
    nearest: np.ndarray,
    origin: tuple[int, int],
    ids: np.ndarray,
    dv: np.ndarray,
    df: np.ndarray,
    y: int,
    x: int,
    radius: int,
    tie_tol: float,
    direct_tol: float,
    k: np.ndarray,
    pose: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, float]:
    """The contact point of the patch of robot pixels around the seed pixel ``(y, x)``.

    The patch: the pixels of the seed's link, within ``radius`` [px] of it, 8-connected to it,
    whose distance is within ``tie_tol`` [m] of the seed's (Remark 2). Each patch pixel ``P``
    and its nearest obstacle pixel ``O`` are back-projected (eq. 9): ``P`` at its padded depth,
    ``O`` at its measured depth (the *direct* distance ``|O - P|``, no occlusion rule) and at
    the depth the occlusion rule gives it, ``max(d_f, d_v)``. The pixels whose direct distance
    is within ``direct_tol`` [m] of the patch's smallest make the point.

    Args:
        dist, nearest: (h, w) window of a distance image and of its nearest obstacle pixels
            (flat indices into the (H, W) image), its first pixel at ``origin`` (row, col).
        ids: (H, W) int16 link ids of the padded robot; dv: (H, W) its depth [m].
        df: (H, W) filtered (obstacle) depth [m].
        k: (4,) ``fx, fy, cx, cy`` [px]; pose: (4, 4) camera-to-world transform [m].

    Returns:
        ``(p_robot, p_obst, direct)``: the mean (3,) world positions of the chosen robot and
        obstacle (occlusion-rule depth) points [m], and the smallest direct distance [m].
    """
    oy, ox = origin
    h, w = dist.shape
    a, b = max(y - radius - oy, 0), max(min(y + radius - oy + 1, h), 0)
    c, d = max(x - radius - ox, 0), max(min(x + radius - ox + 1, w), 0)
    sub = dist[a:b, c:d]
    mask = sub <= dist[y - oy, x - ox] + np.float32(tie_tol)
    mask &= ids[oy + a : oy + b, ox + c : ox + d] == ids[y, x]
    ry, rx = patch(mask, y - oy - a, x - ox - c)
    ys, xs = ry + oy + a, rx + ox + c
    o = nearest[ys - oy, xs - ox]
    fy_, fx_ = np.divmod(o, df.shape[1])
    fx, fy, cx, cy = (float(v) for v in k)

    def cam_points(u: np.ndarray, v: np.ndarray, z: np.ndarray) -> np.ndarray:
        return np.column_stack([(u - cx) * z / fx, (v - cy) * z / fy, z])

    zv = dv[ys, xs].astype(float)
    zf = df[fy_, fx_].astype(float)
    p_rob = cam_points(xs, ys, zv)
    direct = np.linalg.norm(cam_points(fx_, fy_, zf) - p_rob, axis=1)
    near = direct <= direct.min() + direct_tol
    p_obs = cam_points(fx_[near], fy_[near], np.maximum(zf, zv)[near])
    R, t = pose[:3, :3], pose[:3, 3]
    return R @ p_rob[near].mean(axis=0) + t, R @ p_obs.mean(axis=0) + t, float(direct.min())
