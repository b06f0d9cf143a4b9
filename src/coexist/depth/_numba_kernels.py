"""The numba CPU kernels: the NumPy reference's arithmetic, parallel over image bands and rows.

Each call runs on a team of :func:`team_size` threads (all of numba's by default; a caller
that runs kernels from two threads at once, as the runner's vision thread beside its control
loop, lowers its own threads' count with :func:`_team`, which nested calls keep).

Every kernel computes what its twin in :mod:`coexist.depth._numpy_kernels` computes, with the
same float64 expressions in the same order, so results match (tested); the one exception, the
depth-space distance search, multiplies by reciprocals and compares squared distances (a
rounding apart, tested within a float32 ulp). Writes never race: the
rasteriser splits the image into horizontal bands (one thread owns a band and draws every face
that reaches it, in face order), the other kernels parallelise over rows.
"""

from __future__ import annotations

import functools
import math
import os
import threading
import types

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


def team_size() -> int:
    """Threads one kernel call may use: ``COEXIST_NUMBA_THREADS`` when set (read once, when
    this module is imported), else all of numba's threads (at least 1). A program that calls
    kernels from two threads at once (the runner: vision, and localisation next to the
    control loop) gives each a smaller team with :func:`_team` (two teams on all cores would
    oversubscribe them, and OpenMP teams spin while they wait): a kernel never raises its
    thread's count."""
    if _ENV_THREADS:
        return max(1, int(_ENV_THREADS))
    return max(1, int(getattr(nb.config, "NUMBA_NUM_THREADS", 1)))


# read once: os.environ costs microseconds per lookup, and every kernel call asks
_ENV_THREADS = os.environ.get("COEXIST_NUMBA_THREADS", "").strip()


def shared_team_size() -> int:
    """Threads for each of two threads that call kernels at once: half of :func:`team_size`."""
    return max(1, team_size() // 2)


class _Local(threading.local):
    size = 0  # the thread count an enclosing _team set on this thread (0: none)


_LOCAL = _Local()


class _team:  # noqa: N801 (used as a function: ``with _team(n):``)
    """Run the numba calls inside on at most ``size`` threads (None: :func:`team_size`).
    numba's thread count is per calling thread: it is lowered for this block only. A class,
    not a generator: it is entered around every kernel call, and nested blocks read the
    enclosing one's count instead of asking numba again (a few microseconds each)."""

    __slots__ = ("_n", "_old", "_outer", "_size")

    def __init__(self, size: int | None = None) -> None:
        self._size = size

    def __enter__(self) -> None:
        self._outer = _LOCAL.size
        old = _threads()
        n = max(1, min(old, team_size() if self._size is None else self._size))
        self._old, self._n = old, n
        if n != old:
            nb.set_num_threads(n)
        _LOCAL.size = n

    def __exit__(self, *exc: object) -> None:
        if self._n != self._old:
            nb.set_num_threads(self._old)
        _LOCAL.size = self._outer


def _threads() -> int:
    """numba's thread count on this thread (the enclosing :class:`_team`'s, known)."""
    return _LOCAL.size or nb.get_num_threads()


def _jit(parallel: bool = False, inline: bool = False):  # type: ignore[no-untyped-def]
    # inline: the helper is inlined into its callers at numba's IR level. numba compiles each
    # function apart and does not inline across them, and a call per vertex, face or pixel
    # cost most of the work (a face's setup 40 -> 11 ns measured, the same arithmetic)
    return nb.njit(
        cache=True,
        nogil=True,
        error_model="numpy",
        parallel=parallel,
        inline="always" if inline else "never",
    )


class _Parallel:
    """A ``prange`` kernel compiled twice: for a thread team, and serially (``prange`` as
    ``range``) for a team of one, which numba's parallel code generation makes slower (a
    quarter slower measured on the depth-space distances). Both run the same source, so they
    compute the same results; the call picks by the calling thread's team size. Only where it
    was measured to pay: the rasteriser's serial build is slower, the filter's the same."""

    def __init__(self, fn) -> None:  # type: ignore[no-untyped-def]
        self.parallel = _jit(parallel=True)(fn)
        # a copy under its own name: numba caches compiled code by a function's qualified name
        serial = types.FunctionType(fn.__code__, fn.__globals__, fn.__name__ + "_serial")
        serial.__qualname__ = fn.__qualname__ + "_serial"
        self.serial = _jit()(serial)
        functools.update_wrapper(self, fn)

    def __call__(self, *args):  # type: ignore[no-untyped-def]
        if _threads() == 1:
            return self.serial(*args)
        return self.parallel(*args)


@_jit(inline=True)
def _project_vertex(verts, vtf, tfs, fx, fy, cx, cy, out, i):  # type: ignore[no-untyped-def]
    k = vtf[i]
    x, y, z = verts[i, 0], verts[i, 1], verts[i, 2]
    pz = tfs[k, 2, 0] * x + tfs[k, 2, 1] * y + tfs[k, 2, 2] * z + tfs[k, 2, 3]
    px = tfs[k, 0, 0] * x + tfs[k, 0, 1] * y + tfs[k, 0, 2] * z + tfs[k, 0, 3]
    py = tfs[k, 1, 0] * x + tfs[k, 1, 1] * y + tfs[k, 1, 2] * z + tfs[k, 1, 3]
    out[i, 0] = fx * px / pz + cx
    out[i, 1] = fy * py / pz + cy
    out[i, 2] = pz


@_jit(parallel=True)
def _project(verts, vtf, tfs, fx, fy, cx, cy, out):  # type: ignore[no-untyped-def]
    for i in nb.prange(verts.shape[0]):
        _project_vertex(verts, vtf, tfs, fx, fy, cx, cy, out, i)


@_jit(inline=True)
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


@_jit(inline=True)
def _face_box(proj, faces, height, width, znear, cull, box, f):  # type: ignore[no-untyped-def]
    # box[f] = (x0, x1, y0, y1) of the pixel centres face f may cover; x0 > x1 when none
    a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
    box[f, 0], box[f, 1] = 1, 0
    u0, v0, z0 = proj[a, 0], proj[a, 1], proj[a, 2]
    u1, v1, z1 = proj[b, 0], proj[b, 1], proj[b, 2]
    u2, v2, z2 = proj[c, 0], proj[c, 1], proj[c, 2]
    if z0 < znear or z1 < znear or z2 < znear:
        return
    area = (u1 - u0) * (v2 - v0) - (u2 - u0) * (v1 - v0)
    if (area > -1e-12) if cull else (abs(area) < 1e-12):
        return
    x0 = max(math.ceil(min(u0, u1, u2)), 0)
    x1 = min(math.floor(max(u0, u1, u2)), width - 1)
    y0 = max(math.ceil(min(v0, v1, v2)), 0)
    y1 = min(math.floor(max(v0, v1, v2)), height - 1)
    if x0 > x1 or y0 > y1:
        return
    box[f, 0], box[f, 1], box[f, 2], box[f, 3] = x0, x1, y0, y1


@_jit(parallel=True)
def _setup(proj, faces, height, width, znear, cull, box):  # type: ignore[no-untyped-def]
    for f in nb.prange(faces.shape[0]):
        _face_box(proj, faces, height, width, znear, cull, box, f)


@_jit()
def _reaching(proj, vtf, ntf, znear, clip):  # type: ignore[no-untyped-def]
    # per transform (mesh piece): whether the bounding box of its vertices in front of znear
    # reaches clip (y0, y1, x0, x1). A face drawn has all three vertices there, so its box
    # lies in its piece's: a piece that misses clip has no face to draw inside it.
    lo = np.full((ntf, 2), np.inf)
    hi = np.full((ntf, 2), -np.inf)
    for i in range(proj.shape[0]):
        if proj[i, 2] >= znear:
            k = vtf[i]
            lo[k, 0] = min(lo[k, 0], proj[i, 0])
            lo[k, 1] = min(lo[k, 1], proj[i, 1])
            hi[k, 0] = max(hi[k, 0], proj[i, 0])
            hi[k, 1] = max(hi[k, 1], proj[i, 1])
    out = np.empty(ntf, np.bool_)
    for k in range(ntf):
        out[k] = not (
            hi[k, 0] < clip[2] or lo[k, 0] > clip[3] or hi[k, 1] < clip[0] or lo[k, 1] > clip[1]
        )
    return out


@_jit(parallel=True)
def _setup_reaching(proj, faces, vtf, reach, height, width, znear, cull, box):  # type: ignore[no-untyped-def]
    # _setup for the faces of the pieces that reach the clip; the others get an empty box
    for f in nb.prange(faces.shape[0]):
        if reach[vtf[faces[f, 0]]]:
            _face_box(proj, faces, height, width, znear, cull, box, f)
        else:
            box[f, 0], box[f, 1] = 1, 0


@_jit()
def _compact(box):  # type: ignore[no-untyped-def]
    out = np.empty(box.shape[0], np.int64)
    n = 0
    for f in range(box.shape[0]):
        if box[f, 0] <= box[f, 1]:
            out[n] = f
            n += 1
    return out[:n]


@_jit()
def _extent(box, live, height, width, extent):  # type: ignore[no-untyped-def]
    # extent: (y0, y1, x0, x1) bounding the boxes of the live faces (y0 > y1: none)
    extent[0], extent[1], extent[2], extent[3] = height, -1, width, -1
    for j in range(live.shape[0]):
        f = live[j]
        extent[0] = min(extent[0], box[f, 2])
        extent[1] = max(extent[1], box[f, 3])
        extent[2] = min(extent[2], box[f, 0])
        extent[3] = max(extent[3], box[f, 1])


@_jit()
def _render_serial(
    verts, vtf, tfs, faces, fid, fx, fy, cx, cy, height, width, znear, cull, depth, ids, extent
):  # type: ignore[no-untyped-def]
    # one image on one thread: the steps of _project and _rasterize, faces drawn in face order
    # (as each band of _rasterize does), so the images are the same
    proj = np.empty((verts.shape[0], 3))
    for i in range(verts.shape[0]):
        _project_vertex(verts, vtf, tfs, fx, fy, cx, cy, proj, i)
    box = np.empty((faces.shape[0], 4), np.int64)
    for f in range(faces.shape[0]):
        _face_box(proj, faces, height, width, znear, cull, box, f)
    live = _compact(box)
    _extent(box, live, height, width, extent)
    depth[:, :] = np.inf
    ids[:, :] = -1
    for j in range(live.shape[0]):
        f = live[j]
        _draw_rows(proj, faces, f, fid[f], box[f, 0], box[f, 1], box[f, 2], box[f, 3], depth, ids)


@_jit(parallel=True)
def _render_many(
    verts, vtf, tfs, faces, fid, fx, fy, cx, cy, height, width, znear, cull, depth, ids, extent
):  # type: ignore[no-untyped-def]
    # tfs (N, L, 3, 4): one image per transform set, one thread per image
    for i in nb.prange(tfs.shape[0]):
        _render_serial(
            verts,
            vtf,
            tfs[i],
            faces,
            fid,
            fx,
            fy,
            cx,
            cy,
            height,
            width,
            znear,
            cull,
            depth[i],
            ids[i],
            extent[i],
        )


@_jit()
def _clip_faces(box, live, clip):  # type: ignore[no-untyped-def]
    # the live faces' boxes cut to clip (y0, y1, x0, x1); faces outside it dropped. Drawing a
    # face only inside its cut box gives, inside clip, the pixels of the full drawing.
    out = np.empty(live.shape[0], np.int64)
    n = 0
    for j in range(live.shape[0]):
        f = live[j]
        x0, x1 = max(box[f, 0], clip[2]), min(box[f, 1], clip[3])
        y0, y1 = max(box[f, 2], clip[0]), min(box[f, 3], clip[1])
        if x0 <= x1 and y0 <= y1:
            box[f, 0], box[f, 1], box[f, 2], box[f, 3] = x0, x1, y0, y1
            out[n] = f
            n += 1
    return out[:n]


@_jit(parallel=True)
def _rasterize(
    proj, faces, fid, height, width, znear, cull, nbands, depth, ids, extent, clip, vtf, ntf
):  # type: ignore[no-untyped-def]
    # extent: (y0, y1, x0, x1) bounding every pixel drawn (y0 > y1: none); clip: only pixels
    # in rows clip[0]..clip[1], columns clip[2]..clip[3] are drawn; vtf (V,): each vertex's
    # transform index (ntf of them), to skip whole pieces outside a clip smaller than the image
    box = np.empty((faces.shape[0], 4), np.int64)
    if clip[0] > 0 or clip[1] < height - 1 or clip[2] > 0 or clip[3] < width - 1:
        reach = _reaching(proj, vtf, ntf, znear, clip)
        _setup_reaching(proj, faces, vtf, reach, height, width, znear, cull, box)
    else:
        _setup(proj, faces, height, width, znear, cull, box)
    live = _clip_faces(box, _compact(box), clip)
    _extent(box, live, height, width, extent)
    for y in nb.prange(height):
        for x in range(width):
            depth[y, x] = np.inf
            ids[y, x] = -1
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
    found: list[tuple[int, int, int, int]] | None = None,
    near: tuple[tuple[int, int, int, int], float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The backend's ``render``; ``found``: a list that gets the bounding box
    ``(y0, y1, x0, x1)`` of the faces drawn (every pixel drawn is in it; ``y0 > y1``: none).

    ``near``: ``(box, rho)`` to draw only the pixels whose surveillance window (half-side
    ``rho`` [m], see :func:`distances`) can reach an obstacle pixel of ``box`` (rows y0..y1,
    columns x0..x1); the rest stays empty. Depth-space distances are the same as with the whole
    image: a pixel's window is no wider than at the robot's nearest vertex."""
    extent = np.empty(4, np.int64)
    with _team():
        proj = np.empty((verts.shape[0], 3))
        _project(verts, vtf, tfs, fx, fy, cx, cy, proj)
        depth = np.empty((height, width), np.float32)
        ids = np.empty((height, width), np.int16)
        clip = _near_clip(proj, near, fx, fy, height, width, znear)
        nbands = max(1, min(height, 4 * _threads()))
        _rasterize(
            proj,
            faces,
            fid,
            height,
            width,
            znear,
            cull,
            nbands,
            depth,
            ids,
            extent,
            clip,
            vtf,
            tfs.shape[0],
        )
    if found is not None:
        found.append((int(extent[0]), int(extent[1]), int(extent[2]), int(extent[3])))
    return depth, ids


@_jit()
def _zmin(proj, znear):  # type: ignore[no-untyped-def]
    """The smallest vertex depth at or beyond ``znear`` [m] (inf: none)."""
    z = np.inf
    for i in range(proj.shape[0]):
        if proj[i, 2] >= znear:
            z = min(z, proj[i, 2])
    return z


def _near_clip(
    proj: np.ndarray,
    near: tuple[tuple[int, int, int, int], float] | None,
    fx: float,
    fy: float,
    height: int,
    width: int,
    znear: float,
) -> np.ndarray:
    """(y0, y1, x0, x1) of the pixels to draw for ``near`` (see :func:`render`)."""
    full = np.array([0, height - 1, 0, width - 1], np.int64)
    if near is None:
        return full
    (y0, y1, x0, x1), rho = near
    if y0 > y1 or x0 > x1:
        return np.array([height, -1, width, -1], np.int64)  # no obstacle: nothing to draw
    zmin = _zmin(proj, znear)
    # the widest window a robot pixel can have (the distance kernel's _half at zmin), + 1 px
    hx, hy = _half(zmin, fx, rho, width) + 1, _half(zmin, fy, rho, height) + 1
    return np.array(
        [max(y0 - hy, 0), min(y1 + hy, height - 1), max(x0 - hx, 0), min(x1 + hx, width - 1)],
        np.int64,
    )


def render_many(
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
    found: list[tuple[int, int, int, int]] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Several images of the same meshes at once: ``tfs`` (N, L, 3, 4), one transform set per
    image; returns (N, H, W) depth and ids, each image as :func:`render` draws it. The images
    are rendered on separate threads (up to numba's thread count: the coarse split keeps both
    cores busy where per-band parallelism of one small image costs more than it gains).
    ``found`` gets each image's bounding box."""
    n = tfs.shape[0]
    depth = np.empty((n, height, width), np.float32)
    ids = np.empty((n, height, width), np.int16)
    extent = np.empty((n, 4), np.int64)
    with _team(n):  # one thread per image
        _render_many(
            verts,
            vtf,
            np.ascontiguousarray(tfs),
            faces,
            fid,
            fx,
            fy,
            cx,
            cy,
            height,
            width,
            znear,
            cull,
            depth,
            ids,
            extent,
        )
    if found is not None:
        found.extend((e[0], e[1], e[2], e[3]) for e in extent.tolist())
    return depth, ids


@_jit(parallel=True)
def _label(dr, dv, ds, bg, tol, df, labels, rows, rb):  # type: ignore[no-untyped-def]
    # tol: (near, far, max_depth, surface_tol, rim_tol, bg_margin) [m]; rows[0, y], rows[1, y]:
    # first and last column of row y labelled OBSTACLE (first > last: none); rows[2, y],
    # rows[3, y]: pixels of row y with data in range, labelled OBSTACLE; rb: (y0, y1, x0, x1)
    # bounding the robot's pixels (dv is inf outside: not read there)
    near, far, max_depth = tol[0], tol[1], tol[2]
    surface_tol, rim_tol, bg_margin = tol[3], tol[4], tol[5]
    h, w = dr.shape
    md = np.float32(max_depth)
    for i in nb.prange(h):
        # rows spread over the threads: the robot's and the empty rows cost unlike, and a
        # static split of contiguous halves left one thread waiting (same labels, 18 % faster)
        y = (i * _SCATTER) % h
        lo, hi = w, -1
        in_rows = rb[0] <= y <= rb[1]
        n = no = 0
        for x in range(w):
            d = dr[y, x]
            lab = OBSTACLE
            if not d > 0:
                lab = NO_DATA
                n -= 1
            elif d < near or d > far:
                lab = OUT_OF_RANGE
                n -= 1
            elif in_rows and rb[2] <= x <= rb[3] and d >= dv[y, x]:
                s = ds[y, x]
                lim = s + surface_tol if math.isfinite(s) else dv[y, x] + rim_tol
                lab = ROBOT if d <= lim else SHADOW
            elif bg[y, x] > 0 and d >= bg[y, x] - bg_margin:
                lab = BACKGROUND
            labels[y, x] = lab
            if lab == OBSTACLE:
                df[y, x] = d
                lo = min(lo, x)
                hi = x
                no += 1
            else:
                df[y, x] = md
        rows[0, y], rows[1, y], rows[2, y], rows[3, y] = lo, hi, w + n, no


@_jit()
def _open_and_relabel(df, r, max_depth, labels, rows, box):  # type: ignore[no-untyped-def]
    # the grey opening of the obstacles in place (erosion: max filter, then dilation: min
    # filter; r = 0: none), then the obstacle pixels it removed relabelled speckle; box: (y0,
    # y1, x0, x1) of those kept. Only OBSTACLE pixels (rows[3, y] of them, in columns
    # rows[0, y]..rows[1, y] of row y) are below max_depth, and an opening never extends its
    # input's support: the work is on a list of those pixels, gathered once. Serial: few.
    h, w = df.shape
    rlo, rhi, nobs = rows[0], rows[1], rows[3]
    md = np.float32(max_depth)
    n = 0
    for y in range(h):
        n += nobs[y]
    py = np.empty(n, np.int64)
    px = np.empty(n, np.int64)
    k = 0
    for y in range(h):
        if nobs[y] == 0:
            continue
        for x in range(rlo[y], rhi[y] + 1):
            if labels[y, x] == OBSTACLE:
                py[k], px[k] = y, x
                k += 1
    if r > 0:
        tmp = np.empty(n, np.float32)
        for k in range(n):  # the erosion, the image's border replicated
            y, x = py[k], px[k]
            m = df[y, x]
            for dy in range(-r, r + 1):
                yy = min(max(y + dy, 0), h - 1)
                for dx in range(-r, r + 1):
                    m = max(m, df[yy, min(max(x + dx, 0), w - 1)])
            tmp[k] = m
        for k in range(n):  # every obstacle pixel at max_depth again ...
            df[py[k], px[k]] = md
        for k in range(n):  # ... then the dilation, by scattering the eroded pixels
            m = tmp[k]
            if m >= md:
                continue
            y, x = py[k], px[k]
            for yy in range(max(y - r, 0), min(y + r, h - 1) + 1):
                for xx in range(max(x - r, 0), min(x + r, w - 1) + 1):
                    if m < df[yy, xx]:
                        df[yy, xx] = m
    y0, y1, x0, x1 = h, -1, w, -1
    for k in range(n):
        y, x = py[k], px[k]
        if df[y, x] >= md:
            labels[y, x] = SPECKLE
        else:
            y0 = min(y0, y)
            y1 = max(y1, y)
            x0 = min(x0, x)
            x1 = max(x1, x)
    box[0], box[1], box[2], box[3] = y0, y1, x0, x1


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
    found: list[tuple[int, int, int, int]] | None = None,
    robot_box: tuple[int, int, int, int] | None = None,
    valid: list[int] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The backend's ``robot_filter``; ``found``: a list that gets the bounding box
    ``(y0, y1, x0, x1)`` of the obstacle pixels of ``df`` (``y0 > y1``: none); ``robot_box``:
    rows and columns bounding every pixel of ``dv`` that is not inf, when known (see
    :func:`render`): the virtual images are read only inside it; ``valid``: a list that gets
    the number of pixels with data in range (labelled neither NO_DATA nor OUT_OF_RANGE)."""
    h, w = dr.shape
    rb = np.array((0, h - 1, 0, w - 1) if robot_box is None else robot_box, np.int64)
    box = np.empty(4, np.int64)
    with _team():
        df = np.empty(dr.shape, np.float32)
        labels = np.empty(dr.shape, np.uint8)
        rows = np.empty((4, h), np.int64)
        tol = np.array([near, far, max_depth, surface_tol, rim_tol, bg_margin], np.float64)
        _label(dr, dv, ds, bg, tol, df, labels, rows, rb)
        _open_and_relabel(df, open_radius, max_depth, labels, rows, box)
    if found is not None:
        y0, y1, x0, x1 = box.tolist()
        found.append((y0, y1, x0, x1))
    if valid is not None:
        valid.append(int(rows[2].sum()))
    return df, labels


@_jit()
def obstacle_box(df, max_depth):  # type: ignore[no-untyped-def]
    """(y0, y1, x0, x1) bounding box of the obstacle pixels (df < max_depth); y0 > y1: none."""
    h, w = df.shape
    y0, y1, x0, x1 = h, -1, w, -1
    for y in range(h):
        hit = False
        for x in range(w):
            if df[y, x] < max_depth:
                hit = True
                x0 = min(x0, x)
                x1 = max(x1, x)
        if hit:
            y0 = min(y0, y)
            y1 = y
    return y0, y1, x0, x1


@_jit()
def _integral(df, max_depth, y0, x0, S):  # type: ignore[no-untyped-def]
    # S[i, j]: obstacle pixels in rows y0 .. y0 + i - 1, columns x0 .. x0 + j - 1
    bh, bw = S.shape[0] - 1, S.shape[1] - 1
    for x in range(bw + 1):
        S[0, x] = 0
    for i in range(bh):
        acc = 0
        S[i + 1, 0] = 0
        for j in range(bw):
            if df[y0 + i, x0 + j] < max_depth:
                acc += 1
            S[i + 1, j + 1] = S[i, j + 1] + acc


@_jit(inline=True)
def _half(d, f, rho, limit):  # type: ignore[no-untyped-def]
    den = d - rho
    if den <= 1e-6:
        return limit
    return min(int(math.ceil(rho * f / den)), limit)


#: relative margin of the pruning bounds of _distances over their rounding (a few ulps)
_PRUNE_EPS = 1e-9


@_jit(inline=True)
def _sq_dist(o, xx, yy, d, px, py, cx, cy, ifx, ify):  # type: ignore[no-untyped-def]
    """Squared depth-space distance from the robot point ``(px, py) = ((x - cx) d, (y - cy) d)``
    at depth ``d`` to obstacle pixel ``(xx, yy)`` of depth ``o`` (the occlusion rule applied)."""
    dfc = max(float(o), d)
    vx = ((xx - cx) * dfc - px) * ifx
    vy = ((yy - cy) * dfc - py) * ify
    vz = dfc - d
    # squared (the root is monotone: the same nearest pixel), rooted once
    return vx * vx + vy * vy + vz * vz


@_Parallel
def _distances(dv, ids, candidate, df, max_depth, fx, fy, cx, cy, rho, box, S, dist, arg, rx, rb):  # type: ignore[no-untyped-def]
    # the reference's search, with every window clipped to the obstacles' bounding box ``box``
    # (nothing outside it can be nearest; the scan order, hence the ties, is unchanged) and
    # ``S`` the obstacle count integral over that box; rx[y] = (first, last) column of row y
    # given a distance (last < first: none, as on entry); rb: (y0, y1, x0, x1) bounding the
    # robot's pixels (none outside); dist, arg cover those rows and columns only
    h, w = dv.shape
    nl = candidate.shape[0]
    oy0, oy1, ox0, ox1 = box[0], box[1], box[2], box[3]
    # dist, arg hold inf, -1 on entry
    ny = rb[1] - rb[0] + 1
    # products with the reciprocals instead of the reference's quotients: one rounding apart
    # (within the tolerance the kernels are tested to), and the search 10 % faster here
    ifx, ify = 1.0 / fx, 1.0 / fy
    # every obstacle point of image row yy lies in the plane through the camera centre and that
    # row's rays, at distance d |yy - y| / sqrt(fy^2 + (yy - cy)^2) from a robot point at depth
    # d in row y (columns alike): no nearer. A row or column whose bound exceeds a distance
    # already reached holds neither the nearest pixel nor a tie, and is skipped; the scan
    # order is kept, so the results are the full search's
    # (the windows lie in the obstacles' box: its rows and columns only, from its corner)
    row_w = np.empty(max(oy1 - oy0 + 1, 0))
    for j in range(row_w.shape[0]):
        yy = oy0 + j
        row_w[j] = (1.0 - _PRUNE_EPS) / (fy * fy + (yy - cy) * (yy - cy))
    col_w = np.empty(max(ox1 - ox0 + 1, 0))
    for j in range(col_w.shape[0]):
        xx = ox0 + j
        col_w[j] = (1.0 - _PRUNE_EPS) / (fx * fx + (xx - cx) * (xx - cx))
    for i in nb.prange(max(ny, 0)):
        y = rb[0] + (i * _SCATTER) % ny  # the robot's rows are contiguous: spread them
        prev = -1  # the nearest obstacle pixel of the last robot pixel of this row
        for x in range(rb[2], rb[3] + 1):
            k = ids[y, x]
            if k < 0 or k >= nl or not candidate[k]:
                continue
            d = float(dv[y, x])
            if not math.isfinite(d):
                continue
            hx = _half(d, fx, rho, w)
            hy = _half(d, fy, rho, h)
            xa, xb = max(x - hx, ox0), min(x + hx, ox1)
            ya, yb = max(y - hy, oy0), min(y + hy, oy1)
            if xa > xb or ya > yb:
                continue
            ja, jb = xa - ox0, xb - ox0 + 1
            ia, ib = ya - oy0, yb - oy0 + 1
            if S[ib, jb] - S[ia, jb] - S[ib, ja] + S[ia, ja] == 0:
                continue
            px = (x - cx) * d
            py = (y - cy) * d
            # a squared distance the nearest pixel is within: to this pixel's own obstacle
            # pixel, or to the last robot pixel's nearest one, where it lies in this window
            bound = np.inf
            if ya <= y <= yb and xa <= x <= xb and df[y, x] < max_depth:
                bound = _sq_dist(df[y, x], x, y, d, px, py, cx, cy, ifx, ify)
            if prev >= 0:
                qy, qx = prev // w, prev % w
                if ya <= qy <= yb and xa <= qx <= xb:
                    bound = min(bound, _sq_dist(df[qy, qx], qx, qy, d, px, py, cx, cy, ifx, ify))
            d2 = d * d
            ca, cb = xa, xb
            if bound < np.inf:
                while ca < x and d2 * (x - ca) * (x - ca) * col_w[ca - ox0] > bound:
                    ca += 1
                while cb > x and d2 * (cb - x) * (cb - x) * col_w[cb - ox0] > bound:
                    cb -= 1
            best = np.inf
            bi = -1
            for yy in range(ya, yb + 1):
                r = yy - oy0
                if S[r + 1, jb] - S[r, jb] - S[r + 1, ja] + S[r, ja] == 0:
                    continue  # no obstacle in this row of the window
                if d2 * (yy - y) * (yy - y) * row_w[r] > bound:
                    continue  # too far to hold the nearest pixel
                for xx in range(ca, cb + 1):
                    o = df[yy, xx]
                    if not o < max_depth:
                        continue
                    dd = _sq_dist(o, xx, yy, d, px, py, cx, cy, ifx, ify)
                    if dd < best:
                        best = dd
                        bi = yy * w + xx
            prev = bi
            dist[y - rb[0], x - rb[2]] = math.sqrt(best)
            arg[y - rb[0], x - rb[2]] = bi
            rx[y, 0] = min(rx[y, 0], x)
            rx[y, 1] = x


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
    box: tuple[int, int, int, int] | None = None,
    found: list[tuple[int, int, int, int]] | None = None,
    robot_box: tuple[int, int, int, int] | None = None,
    origin: list[tuple[int, int]] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The backend's ``distances``; ``box``: the obstacles' bounding box when known (see
    :func:`obstacle_box`); ``found``: a list that gets the bounding box ``(y0, y1, x0, x1)`` of
    the pixels given a distance (``y0 > y1``: none); ``robot_box``: rows and columns bounding
    every robot pixel when known (see :func:`render`).

    ``origin``: a list that gets ``(row, col)`` of the returned images' first pixel: they then
    cover only the rows and columns of ``robot_box`` (outside them every distance is inf and
    every index -1), which saves filling two whole images per call."""
    h, w = dv.shape
    if robot_box is None:
        rb = np.array([0, h - 1, 0, w - 1], np.int64)
    else:
        ry0, ry1, rx0, rx1 = robot_box
        rb = np.array([max(ry0, 0), min(ry1, h - 1), max(rx0, 0), min(rx1, w - 1)], np.int64)
    y0, y1, x0, x1 = obstacle_box(df, max_depth) if box is None else box
    shape = (max(int(rb[1] - rb[0]) + 1, 0), max(int(rb[3] - rb[2]) + 1, 0))
    dist = np.full(shape, np.inf, np.float32)
    arg = np.full(shape, -1, np.int32)
    S = np.empty((y1 - y0 + 2, x1 - x0 + 2) if y0 <= y1 else (1, 1), np.int32)
    rx = np.empty((h, 2), np.int64)
    rx[:, 0], rx[:, 1] = w, -1
    with _team():
        _integral(df, max_depth, y0, x0, S)
        b = np.array([y0, y1, x0, x1], np.int64)
        _distances(dv, ids, candidate, df, max_depth, fx, fy, cx, cy, rho, b, S, dist, arg, rx, rb)
    if found is not None:
        found.append(_spans_box(rx, w))
    if origin is not None:
        origin.append((int(rb[0]), int(rb[2])))
        return dist, arg
    full_d = np.full((h, w), np.inf, np.float32)
    full_a = np.full((h, w), -1, np.int32)
    full_d[rb[0] : rb[1] + 1, rb[2] : rb[3] + 1] = dist
    full_a[rb[0] : rb[1] + 1, rb[2] : rb[3] + 1] = arg
    return full_d, full_a


@_jit()
def _spans_box(rx, w):  # type: ignore[no-untyped-def]
    """``(y0, y1, x0, x1)`` bounding the column spans ``rx[y] = (first, last)`` of the rows
    that have one (last >= first); ``(h, -1, w, -1)`` when none."""
    h = rx.shape[0]
    y0, y1, x0, x1 = h, -1, w, -1
    for y in range(h):
        if rx[y, 1] >= rx[y, 0]:
            y0 = min(y0, y)
            y1 = y
            x0 = min(x0, rx[y, 0])
            x1 = max(x1, rx[y, 1])
    return y0, y1, x0, x1


@_jit()
def distance_summary(dist, d_th):  # type: ignore[no-untyped-def]
    """(flat index of the first minimum as ``np.argmin``, that minimum, and the bounding box
    ``y0, y1, x0, x1`` of the pixels under ``d_th``; y0 > y1 when none) of a distance image."""
    h, w = dist.shape
    best = np.inf
    flat = 0
    y0, y1, x0, x1 = h, -1, w, -1
    for y in range(h):
        hit = False
        for x in range(w):
            v = dist[y, x]
            if v < best:
                best = v
                flat = y * w + x
            if v < d_th:
                hit = True
                x0 = min(x0, x)
                x1 = max(x1, x)
        if hit:
            y0 = min(y0, y)
            y1 = y
    return flat, best, y0, y1, x0, x1


@_jit(inline=True)
def _nan_to_num(t):  # type: ignore[no-untyped-def]
    if math.isnan(t):
        return 0.0
    if math.isinf(t):
        return 1.7976931348623157e308 if t > 0 else -1.7976931348623157e308
    return t


@_jit()
def closest_on_mesh(p, tris, centre, radius):  # type: ignore[no-untyped-def]
    """(3,) point of the triangles ``tris`` (F, 3, 3) nearest to ``p`` (3,): the faces whose
    bounding sphere (``centre``, ``radius``) comes closer than the nearest face centre, each by
    :func:`coexist.depth.virtual.closest_points_on_triangles` (same arithmetic), first minimum."""
    nf = tris.shape[0]
    dmin = np.inf
    dc = np.empty(nf)
    for f in range(nf):
        ex = centre[f, 0] - p[0]
        ey = centre[f, 1] - p[1]
        ez = centre[f, 2] - p[2]
        dc[f] = math.sqrt(ex * ex + ey * ey + ez * ez)
        dmin = min(dmin, dc[f])
    out = np.zeros(3)
    q = np.empty(3)
    best = np.inf
    for f in range(nf):
        if not dc[f] - radius[f] <= dmin:
            continue
        a, b, c = tris[f, 0], tris[f, 1], tris[f, 2]
        ab0, ab1, ab2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
        ac0, ac1, ac2 = c[0] - a[0], c[1] - a[1], c[2] - a[2]
        ap0, ap1, ap2 = p[0] - a[0], p[1] - a[1], p[2] - a[2]
        bp0, bp1, bp2 = p[0] - b[0], p[1] - b[1], p[2] - b[2]
        cp0, cp1, cp2 = p[0] - c[0], p[1] - c[1], p[2] - c[2]
        d1 = ab0 * ap0 + ab1 * ap1 + ab2 * ap2
        d2 = ac0 * ap0 + ac1 * ap1 + ac2 * ap2
        d3 = ab0 * bp0 + ab1 * bp1 + ab2 * bp2
        d4 = ac0 * bp0 + ac1 * bp1 + ac2 * bp2
        d5 = ab0 * cp0 + ab1 * cp1 + ab2 * cp2
        d6 = ac0 * cp0 + ac1 * cp1 + ac2 * cp2
        va = d3 * d6 - d5 * d4
        vb = d5 * d2 - d1 * d6
        vc = d1 * d4 - d3 * d2
        # the reference's masks, the one applied last first
        if d1 <= 0 and d2 <= 0:
            q[0], q[1], q[2] = a[0], a[1], a[2]
        elif d3 >= 0 and d4 <= d3:
            q[0], q[1], q[2] = b[0], b[1], b[2]
        elif d6 >= 0 and d5 <= d6:
            q[0], q[1], q[2] = c[0], c[1], c[2]
        elif vc <= 0 and d1 >= 0 and d3 <= 0:
            t = _nan_to_num(d1 / (d1 - d3))
            q[0], q[1], q[2] = a[0] + ab0 * t, a[1] + ab1 * t, a[2] + ab2 * t
        elif vb <= 0 and d2 >= 0 and d6 <= 0:
            t = _nan_to_num(d2 / (d2 - d6))
            q[0], q[1], q[2] = a[0] + ac0 * t, a[1] + ac1 * t, a[2] + ac2 * t
        elif va <= 0 and d4 - d3 >= 0 and d5 - d6 >= 0:
            t = _nan_to_num((d4 - d3) / ((d4 - d3) + (d5 - d6)))
            q[0] = b[0] + (c[0] - b[0]) * t
            q[1] = b[1] + (c[1] - b[1]) * t
            q[2] = b[2] + (c[2] - b[2]) * t
        else:
            den = va + vb + vc
            v = vb / den if den != 0 else 0.0
            ww = vc / den if den != 0 else 0.0
            q[0] = a[0] + ab0 * v + ac0 * ww
            q[1] = a[1] + ab1 * v + ac1 * ww
            q[2] = a[2] + ab2 * v + ac2 * ww
        e0, e1, e2 = q[0] - p[0], q[1] - p[1], q[2] - p[2]
        dd = e0 * e0 + e1 * e1 + e2 * e2
        if dd < best:
            best = dd
            out[0], out[1], out[2] = q[0], q[1], q[2]
    return out


@_jit()
def _grow(mask, ids, lab, label, y, x, queue):  # type: ignore[no-untyped-def]
    """Give ``label`` to the 8-connected pixels of ``mask`` with the id of ``(y, x)`` that
    reach it (breadth first); returns how many, their flat indices in ``queue``."""
    h, w = mask.shape
    k = ids[y, x]
    lab[y, x] = label
    queue[0] = y * w + x
    head, n = 0, 1
    while head < n:
        cy, cx = divmod(queue[head], w)
        head += 1
        for ny in range(max(cy - 1, 0), min(cy + 2, h)):
            for nx in range(max(cx - 1, 0), min(cx + 2, w)):
                if mask[ny, nx] and lab[ny, nx] == 0 and ids[ny, nx] == k:
                    lab[ny, nx] = label
                    queue[n] = ny * w + nx
                    n += 1
    return n


@_jit()
def patch(mask, y, x):  # type: ignore[no-untyped-def]
    """:func:`coexist.depth._numpy_kernels.patch`: a flood fill from the seed, sorted."""
    h, w = mask.shape
    lab = np.zeros((h, w), np.int32)
    queue = np.empty(h * w, np.int64)
    n = _grow(mask, np.zeros((h, w), np.int8), lab, 1, y, x, queue)
    flat = np.sort(queue[:n])
    return flat // w, flat % w


@_jit()
def region_minima(mask, ids, dist):  # type: ignore[no-untyped-def]
    """:func:`coexist.depth._numpy_kernels.region_minima`: regions flood-filled in raster
    order (SciPy's label order), each one's first minimum, then ordered by id (stable)."""
    h, w = mask.shape
    lab = np.zeros((h, w), np.int32)
    queue = np.empty(h * w, np.int64)
    best_at = []
    region_id = []
    label = 0
    for y in range(h):
        for x in range(w):
            if not mask[y, x] or lab[y, x] != 0:
                continue
            label += 1
            n = _grow(mask, ids, lab, label, y, x, queue)
            flat = np.sort(queue[:n])
            j = flat[0]
            for i in range(1, n):  # the first minimum in raster order, as np.argmin
                f = flat[i]
                if dist[f // w, f % w] < dist[j // w, j % w]:
                    j = f
            best_at.append(j)
            region_id.append(ids[y, x])
    out = np.empty(len(best_at), np.int64)
    order = np.argsort(np.array(region_id, dtype=np.int64), kind="mergesort")
    for i in range(len(order)):
        out[i] = best_at[order[i]]
    return out


@_jit()
def patch_point(dist, nearest, origin, ids, dv, df, y, x, radius, tie_tol, direct_tol, k, pose):  # type: ignore[no-untyped-def]
    """:func:`coexist.depth._numpy_kernels.patch_point` in one pass: the patch by :func:`patch`
    (pixels in raster order), the same float64 expressions per pixel. One compiled call in
    place of about forty small NumPy ones, per contact point of every localisation."""
    oy, ox = origin[0], origin[1]
    h, w = dist.shape
    a, b = max(y - radius - oy, 0), max(min(y + radius - oy + 1, h), 0)
    c, d = max(x - radius - ox, 0), max(min(x + radius - ox + 1, w), 0)
    sh, sw = b - a, d - c
    thr = dist[y - oy, x - ox] + np.float32(tie_tol)  # float32, as NumPy's
    link = ids[y, x]
    mask = np.empty((sh, sw), np.bool_)
    for i in range(sh):
        for j in range(sw):
            mask[i, j] = dist[a + i, c + j] <= thr and ids[oy + a + i, ox + c + j] == link
    py, px = patch(mask, y - oy - a, x - ox - c)
    n = py.shape[0]
    fx, fy, cx, cy = k[0], k[1], k[2], k[3]
    W = df.shape[1]
    pr = np.empty((n, 3))
    po = np.empty((n, 3))
    direct = np.empty(n)
    best = np.inf
    for i in range(n):
        yy = py[i] + a + oy
        xx = px[i] + c + ox
        o = nearest[yy - oy, xx - ox]
        qy, qx = o // W, o % W
        zv = np.float64(dv[yy, xx])
        zf = np.float64(df[qy, qx])
        pr[i, 0] = (xx - cx) * zv / fx
        pr[i, 1] = (yy - cy) * zv / fy
        pr[i, 2] = zv
        e0 = (qx - cx) * zf / fx - pr[i, 0]
        e1 = (qy - cy) * zf / fy - pr[i, 1]
        e2 = zf - pr[i, 2]
        direct[i] = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        best = min(best, direct[i])
        zo = max(zf, zv)
        po[i, 0] = (qx - cx) * zo / fx
        po[i, 1] = (qy - cy) * zo / fy
        po[i, 2] = zo
    lim = best + direct_tol
    mr = np.zeros(3)
    mo = np.zeros(3)
    m = 0
    for i in range(n):
        if direct[i] <= lim:
            m += 1
            for j in range(3):
                mr[j] += pr[i, j]
                mo[j] += po[i, j]
    p_robot = np.empty(3)
    p_obst = np.empty(3)
    for j in range(3):
        mr[j] /= m
        mo[j] /= m
    for i in range(3):
        p_robot[i] = pose[i, 0] * mr[0] + pose[i, 1] * mr[1] + pose[i, 2] * mr[2] + pose[i, 3]
        p_obst[i] = pose[i, 0] * mo[0] + pose[i, 1] * mo[1] + pose[i, 2] * mo[2] + pose[i, 3]
    return p_robot, p_obst, best
