"""The compiled shortcuts of the multi-rate step agree with the NumPy reference: distances
clipped to the obstacles' box (same values, same nearest pixels, the box of the distances
found), the distance-image summary, the nearest surface point, one-thread updates, the pruned
window search, the contact patch kernel."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scenes import pose

from coexist.depth import _numpy_kernels as K
from coexist.depth.camera import Camera, Intrinsics, look_at
from coexist.depth.distances import DistanceImage
from coexist.depth.filter import FilteredFrame
from coexist.depth.localizer import _summary
from coexist.depth.virtual import VirtualImage, render_meshes
from coexist.robot.mesh import box, sphere

numba_kernels = pytest.importorskip("coexist.depth._numba_kernels")

CAM = Camera(Intrinsics(64, 48, 48.0, 48.0, 31.5, 23.5, 0.3, 5.0))


def _scene(rng: np.random.Generator):  # type: ignore[no-untyped-def]
    meshes = [box([0.3, 0.2, 0.2]), sphere(0.1, 10, 5)]
    poses = [pose([0.0, 0.0, 1.0]), pose([0.15, 0.05, 0.8])]
    dv, ids = render_meshes(meshes, poses, CAM, "numpy")
    df = np.full(dv.shape, 4.5, np.float32)
    for _ in range(3):  # obstacle blobs, some in front of the robot, some behind
        y, x = rng.integers(0, 44), rng.integers(0, 60)
        df[y : y + 4, x : x + 4] = rng.uniform(0.7, 1.3)
    return dv, ids, df


def _dimg(
    d: np.ndarray,
    a: np.ndarray,
    box: tuple[int, int, int, int] | None = None,
    origin: tuple[int, int] = (0, 0),
) -> DistanceImage:
    """A DistanceImage of CAM's size around the kernel's (maybe windowed) output."""
    h, w = CAM.intrinsics.height, CAM.intrinsics.width
    empty = np.full((h, w), np.inf, np.float32)
    v = VirtualImage(empty, np.full((h, w), -1, np.int16), None, None, CAM, np.zeros(2), ("a", "b"))
    f = FilteredFrame(0.0, empty, np.zeros((h, w), np.uint8), CAM, np.zeros(2), 4.5)
    return DistanceImage(d, a, v, f, 0.15, 0.0, box, origin)


def _scalar_reference(dv, ids, cand, df, md, fx, fy, cx, cy, rho):  # type: ignore[no-untyped-def]
    """The numba kernel's float64 expressions, unclipped and unpruned, in plain Python."""
    h, w = dv.shape
    dist = np.full((h, w), np.inf, np.float32)
    arg = np.full((h, w), -1, np.int32)
    for y in range(h):
        for x in range(w):
            k = int(ids[y, x])
            d = float(dv[y, x])
            if k < 0 or not cand[k] or not np.isfinite(d):
                continue
            hx = K.window_half_size(d, fx, rho, w)
            hy = K.window_half_size(d, fy, rho, h)
            px, py = (x - cx) * d, (y - cy) * d
            best, bi = np.inf, -1
            for yy in range(max(y - hy, 0), min(y + hy, h - 1) + 1):
                for xx in range(max(x - hx, 0), min(x + hx, w - 1) + 1):
                    o = float(df[yy, xx])
                    if not o < md:
                        continue
                    dfc = max(o, d)
                    vx = ((xx - cx) * dfc - px) * (1.0 / fx)
                    vy = ((yy - cy) * dfc - py) * (1.0 / fy)
                    vz = dfc - d
                    dd = vx * vx + vy * vy + vz * vz  # squared, rooted once (as the kernel)
                    if dd < best:
                        best, bi = dd, yy * w + xx
            if bi >= 0:
                dist[y, x], arg[y, x] = math.sqrt(best), bi
    return dist, arg


@pytest.mark.parametrize("seed", range(6))
def test_clipped_distances_equal_the_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    dv, ids, df = _scene(rng)
    k = CAM.intrinsics
    cand = np.array([True, seed % 2 == 0])
    args = (dv, ids, cand, df, 4.5, k.fx, k.fy, k.cx, k.cy, 0.15)
    # the kernel searching whole windows (the box: the whole image) is its scalar twin's
    # arithmetic up to rounding (1 float32 ulp), nearest pixels included
    d0, a0 = numba_kernels.distances(*args, box=(0, 47, 0, 63))
    ds, as_ = _scalar_reference(*args)
    np.testing.assert_allclose(d0, ds, rtol=3e-7, atol=0)
    assert np.mean(a0 == as_) > 0.99
    dn, _ = K.distances(*args)  # the NumPy reference (vectorised)
    np.testing.assert_allclose(dn, d0, rtol=1e-5, atol=2e-6)
    found: list[tuple[int, int, int, int]] = []
    d1, a1 = numba_kernels.distances(*args, found=found)
    d2, a2 = numba_kernels.distances(*args, box=numba_kernels.obstacle_box(df, 4.5))
    assert np.isfinite(d0).any()
    np.testing.assert_array_equal(d1, d0)
    np.testing.assert_array_equal(a1, a0)  # clipping to the obstacles' box changes nothing
    np.testing.assert_array_equal(d2, d0)
    np.testing.assert_array_equal(a2, a0)
    # only the rows and columns of the robot's pixels, as the rasteriser bounds them
    ry, rx = np.nonzero(ids >= 0)
    rb = (ry.min(), ry.max(), rx.min(), rx.max())
    for robot_box in (rb, (rb[0] - 2, rb[1] + 3, rb[2] - 1, rb[3] + 5)):
        d3, a3 = numba_kernels.distances(*args, robot_box=robot_box)
        np.testing.assert_array_equal(d3, d0)
        np.testing.assert_array_equal(a3, a0)
        # the window of those rows and columns only: the same image, every pixel read back
        origin: list[tuple[int, int]] = []
        d4, a4 = numba_kernels.distances(*args, robot_box=robot_box, origin=origin)
        y0, x0 = max(robot_box[0], 0), max(robot_box[2], 0)
        assert origin == [(y0, x0)] and d4.shape == (
            min(robot_box[1], 47) - y0 + 1,
            min(robot_box[3], 63) - x0 + 1,
        )
        win = _dimg(d4, a4, None, origin[0])
        np.testing.assert_array_equal(win.distance, d0)
        np.testing.assert_array_equal(win.nearest, a0)
        assert win.min_distance == float(d0.min())
        np.testing.assert_array_equal(win.distance_at(ry, rx), d0[ry, rx])
        np.testing.assert_array_equal(win.nearest_at(ry, rx), a0[ry, rx])
        cut_d, cut_a, cy0, cx0 = win.window(0, 47, 0, 63)  # cut to the window
        assert (cy0, cx0) == (y0, x0)
        np.testing.assert_array_equal(cut_d, d0[y0 : y0 + d4.shape[0], x0 : x0 + d4.shape[1]])
        np.testing.assert_array_equal(cut_a, a0[y0 : y0 + d4.shape[0], x0 : x0 + d4.shape[1]])
    ys, xs = np.nonzero(np.isfinite(d0))
    assert found == [(ys.min(), ys.max(), xs.min(), xs.max())]
    oy, ox = np.nonzero(df < 4.5)
    assert numba_kernels.obstacle_box(df, 4.5) == (oy.min(), oy.max(), ox.min(), ox.max())
    # the summary, from the whole image or from the box of the distances, is the reference's
    for d_th in (0.0, 0.05, 1.0):
        want_flat = int(np.argmin(d0))
        cy, cx = np.nonzero(d0 < np.float32(d_th))
        want_box = (cy.min(), cy.max(), cx.min(), cx.max()) if len(cy) else (48, -1, 64, -1)
        want = (want_flat, float(d0.flat[want_flat]), want_box)
        for b in (None, found[0]):
            assert _summary(_dimg(d0, a0, b), d_th) == want
            assert _summary(_dimg(d4, a4, b, origin[0]), d_th) == want  # from the window


def test_no_obstacle() -> None:
    dv, ids, _ = _scene(np.random.default_rng(0))
    df = np.full(dv.shape, 4.5, np.float32)
    k = CAM.intrinsics
    found: list[tuple[int, int, int, int]] = []
    d, a = numba_kernels.distances(
        dv, ids, np.array([True, True]), df, 4.5, k.fx, k.fy, k.cx, k.cy, 0.1, found=found
    )
    assert np.all(np.isinf(d)) and np.all(a == -1)
    assert found == [(48, -1, 64, -1)]
    assert numba_kernels.obstacle_box(df, 4.5) == (48, -1, 64, -1)
    assert _summary(_dimg(d, a, found[0]), 0.02) == (0, float("inf"), (48, -1, 64, -1))


def test_surface_point_kernel_matches_numpy() -> None:
    from coexist.depth.virtual import VirtualRenderer
    from coexist.robot import load_description

    vr = VirtualRenderer(load_description("lwr4p"), padding=0.03, cell=0.01)
    rng = np.random.default_rng(3)
    q = np.array([0.3, 0.6, 0.0, -1.0, 0.2, 0.5, 0.0])
    for link in vr.link_names:
        T = vr.robot.link_pose(q, link)
        for _ in range(5):
            p = T[:3, 3] + rng.normal(0.0, 0.1, 3)
            local = T[:3, :3].T @ (p - T[:3, 3])
            got = numba_kernels.closest_on_mesh(
                local, vr._surface_tris[link], vr._tri_centre[link], vr._tri_radius[link]
            )
            np.testing.assert_allclose(got, vr._closest_local(link, local), atol=1e-12)
            want = T[:3, :3] @ vr._closest_local(link, local) + T[:3, 3]
            np.testing.assert_allclose(vr.surface_point(q, link, p), want, atol=1e-12)


def test_rasteriser_reports_the_robot_box() -> None:
    from coexist.depth.virtual import _MeshSet

    meshes = [box([0.3, 0.2, 0.2]), sphere(0.1, 10, 5)]
    poses = [pose([0.0, 0.0, 1.0]), pose([0.15, 0.05, 0.8])]
    ms = _MeshSet(list(enumerate(meshes)))
    tfs = np.ascontiguousarray(np.stack([np.asarray(T, float)[:3] for T in poses]))
    k = CAM.intrinsics
    args = (ms.verts, ms.vtf, tfs, ms.faces, ms.fid, k.fx, k.fy, k.cx, k.cy, 48, 64, 0.05, True)
    found: list[tuple[int, int, int, int]] = []
    d, ids = numba_kernels.render(*args, found=found)
    d0, ids0 = numba_kernels.render(*args)
    np.testing.assert_array_equal(d, d0)
    ys, xs = np.nonzero(ids >= 0)
    y0, y1, x0, x1 = found[0]
    assert y0 <= ys.min() and ys.max() <= y1 and x0 <= xs.min() and xs.max() <= x1
    assert y1 - y0 <= ys.max() - ys.min() + 2 and x1 - x0 <= xs.max() - xs.min() + 2
    tfs[:, 2, 3] = -1.0  # behind the camera: nothing drawn
    found.clear()
    numba_kernels.render(*args, found=found)
    assert found[0][0] > found[0][1]


def test_render_many_equals_one_render_after_the_other() -> None:
    from coexist.depth.virtual import _MeshSet

    meshes = [box([0.3, 0.2, 0.2]), sphere(0.1, 10, 5)]
    ms = _MeshSet(list(enumerate(meshes)))
    k = CAM.intrinsics
    sets = []
    for dz in (0.0, 0.07, -0.05):  # the second and third: moved, overlapping differently
        poses = [pose([0.0, 0.0, 1.0 + dz]), pose([0.15 - dz, 0.05, 0.8])]
        sets.append(np.stack([np.asarray(T, float)[:3] for T in poses]))
    tfs = np.ascontiguousarray(np.stack(sets))
    rest = (k.fx, k.fy, k.cx, k.cy, 48, 64, 0.05, True)
    found: list[tuple[int, int, int, int]] = []
    depth, ids = numba_kernels.render_many(ms.verts, ms.vtf, tfs, ms.faces, ms.fid, *rest, found)
    assert depth.shape == (3, 48, 64) and len(found) == 3
    for i in range(3):
        one: list[tuple[int, int, int, int]] = []
        d, j = numba_kernels.render(ms.verts, ms.vtf, tfs[i], ms.faces, ms.fid, *rest, one)
        np.testing.assert_array_equal(depth[i], d)
        np.testing.assert_array_equal(ids[i], j)
        assert found[i] == one[0]


def test_localize_with_one_paired_render_equals_the_two_step_path() -> None:
    from coexist.depth.camera import KINECT_V2, look_at
    from coexist.depth.frame import DepthFrame
    from coexist.depth.localizer import ContactLocalizer
    from coexist.robot import load_robot

    robot = load_robot("lwr4p")
    cam = Camera(KINECT_V2, look_at([2.2, 0.0, 1.6], [-0.3, 0.0, 0.45]))
    q = np.array([0.3, 0.6, 0.0, -1.0, 0.2, 0.5, 0.0])
    paired = ContactLocalizer(robot, backend="numba")
    two_step = ContactLocalizer(robot, backend="numba")
    # a "real" frame: the robot at q and a flat obstacle in front of link 4's side
    d = paired.renderer.render(q, cam, surface=True).surface.copy()
    d[~np.isfinite(d)] = 3.0
    ys, xs = np.nonzero(np.isfinite(paired.renderer.render(q, cam).depth))
    y, x = int(np.median(ys)), int(xs.max()) + 3
    d[y - 4 : y + 5, x : x + 8] = 2.0
    frame = DepthFrame(0.0, d.astype(np.float32), cam)
    q_now = q + 0.003
    a = paired.localize(q_now, frame, q_frames=q)  # one render_many call
    f, _ = two_step.filter(frame, q)
    b = two_step.update(q_now)
    assert a.points, a.status
    np.testing.assert_array_equal(a.distances[0].distance, b.distances[0].distance)
    assert [p.link for p in a.points] == [p.link for p in b.points]
    for p, r in zip(a.points, b.points, strict=True):
        np.testing.assert_array_equal(p.position, r.position)


def test_update_drawing_only_near_the_obstacles_gives_the_same_distances() -> None:
    from coexist.depth.camera import KINECT_V2, look_at
    from coexist.depth.distances import depth_distances
    from coexist.depth.frame import DepthFrame
    from coexist.depth.localizer import ContactLocalizer
    from coexist.robot import load_robot

    robot = load_robot("lwr4p")
    cam = Camera(KINECT_V2, look_at([2.2, 0.0, 1.6], [-0.3, 0.0, 0.45]))
    q = np.array([0.3, 0.6, 0.0, -1.0, 0.2, 0.5, 0.0])
    loc = ContactLocalizer(robot, backend="numba")
    full = loc.renderer.render(q, cam)
    d = full.surface.copy()
    d[~np.isfinite(d)] = 0.0  # no data: the obstacle below is the only one
    ys, xs = np.nonzero(np.isfinite(full.depth))
    y, x = int(np.median(ys)), int(xs.max()) + 3
    d[y - 4 : y + 5, x : x + 8] = 2.0  # an obstacle beside the arm
    loc.filter(DepthFrame(0.0, d.astype(np.float32), cam), q)
    q_now = q + 0.01
    res = loc.update(q_now)  # draws only near the obstacle
    v = res.distances[0].virtual
    assert v.clipped and np.isfinite(v.depth).sum() < 0.5 * np.isfinite(full.depth).sum()
    whole = loc.renderer.render(q_now, cam, surface=False)
    ref = depth_distances(whole, loc.filtered_frames[cam.name], loc.candidate, loc.rho, "numba")
    assert np.isfinite(ref.distance).any()
    np.testing.assert_array_equal(res.distances[0].distance, ref.distance)
    np.testing.assert_array_equal(res.distances[0].nearest, ref.nearest)
    # where it draws, it draws what the whole render has
    drawn = np.isfinite(v.depth)
    np.testing.assert_array_equal(v.depth[drawn], whole.depth[drawn])
    np.testing.assert_array_equal(v.link_id[drawn], whole.link_id[drawn])


def test_serial_and_parallel_builds_of_the_distances_agree() -> None:
    """The distances kernel is built twice (a team of one runs the serial build): both give the
    same distances and nearest pixels."""
    rng = np.random.default_rng(3)
    dv, ids, df = _scene(rng)
    k = CAM.intrinsics
    h, w = dv.shape
    box = np.array(numba_kernels.obstacle_box(df, 4.5), np.int64)
    S = np.empty((box[1] - box[0] + 2, box[3] - box[2] + 2), np.int32)
    numba_kernels._integral(df, 4.5, box[0], box[2], S)
    out = []
    for build in (numba_kernels._distances.serial, numba_kernels._distances.parallel):
        dist = np.full((h, w), np.inf, np.float32)
        arg = np.full((h, w), -1, np.int32)
        rx = np.empty((h, 2), np.int64)
        rx[:, 0], rx[:, 1] = w, -1
        rb = np.array([0, h - 1, 0, w - 1], np.int64)
        cand = np.array([True, True])
        build(dv, ids, cand, df, 4.5, k.fx, k.fy, k.cx, k.cy, 0.15, box, S, dist, arg, rx, rb)
        out.append((dist, arg))
    assert np.isfinite(out[0][0]).any()
    np.testing.assert_array_equal(out[0][0], out[1][0])
    np.testing.assert_array_equal(out[0][1], out[1][1])


def test_region_kernels_match_scipy() -> None:
    rng = np.random.default_rng(5)
    for _ in range(40):
        h, w = rng.integers(1, 30, 2)
        mask = rng.random((h, w)) < rng.uniform(0.2, 0.8)
        ids = rng.integers(0, 3, (h, w)).astype(np.int16)
        # ties on purpose: the first minimum in raster order must win in both
        dist = np.round(rng.random((h, w)), 1).astype(np.float32)
        big = np.zeros((h + 4, w + 6), np.float32)  # a window of a larger image (strided)
        big[2 : 2 + h, 3 : 3 + w] = dist
        view = big[2 : 2 + h, 3 : 3 + w]
        want = K.region_minima(mask, ids, view)
        np.testing.assert_array_equal(numba_kernels.region_minima(mask, ids, view), want)
        assert len(want) >= (1 if mask.any() else 0)
        for y, x in zip(*np.nonzero(mask), strict=True):
            if (y * w + x) % 7:  # a sample of seeds
                continue
            ry, rx = K.patch(mask, int(y), int(x))
            gy, gx = numba_kernels.patch(mask, int(y), int(x))
            np.testing.assert_array_equal(gy, ry)
            np.testing.assert_array_equal(gx, rx)
            assert (int(y), int(x)) in set(zip(ry.tolist(), rx.tolist(), strict=True))
    # an 8-connected diagonal is one region; two blobs are two, in raster order
    m = np.eye(5, dtype=bool)
    m[0, 4] = True
    d = np.arange(25, dtype=np.float32).reshape(5, 5)[::-1].copy()
    np.testing.assert_array_equal(
        numba_kernels.region_minima(m, np.zeros((5, 5), np.int16), d), [24, 4]
    )


@pytest.mark.parametrize("seed", range(4))
def test_patch_point_kernel_matches_the_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    dv, ids, df = _scene(rng)
    k = CAM.intrinsics
    cand = np.array([True, True])
    ry, rx = np.nonzero(ids >= 0)
    origin: list[tuple[int, int]] = []
    dist, near = numba_kernels.distances(
        dv, ids, cand, df, 4.5, k.fx, k.fy, k.cx, k.cy, 0.15,
        robot_box=(ry.min(), ry.max(), rx.min(), rx.max()), origin=origin,
    )  # fmt: skip
    oy, ox = origin[0]
    # a camera that is not at the origin: the points come back in the world
    cam = Camera(k, look_at([0.3, -0.2, 1.1], [1.0, 0.4, 2.0]), "tilted")
    seeds = np.argwhere(np.isfinite(dist))
    assert len(seeds) > 20
    for sy, sx in seeds[rng.choice(len(seeds), 20, replace=False)]:
        y, x = int(sy) + oy, int(sx) + ox
        for radius, tie, direct_tol in ((40, 0.005, 0.1), (3, 0.05, 0.0), (100, 1.0, np.inf)):
            args = (dist, near, (oy, ox), ids, dv, df, y, x, radius, tie, direct_tol)
            want = K.patch_point(*args, k.pinhole, cam.pose)
            got = numba_kernels.patch_point(*args, k.pinhole, cam.pose)
            np.testing.assert_allclose(got[0], want[0], rtol=0, atol=1e-12)
            np.testing.assert_allclose(got[1], want[1], rtol=0, atol=1e-12)
            assert got[2] == pytest.approx(want[2], abs=1e-12)
            if direct_tol == np.inf:  # every patch pixel: the mean of eq. 9's points
                mask = (dist <= dist[y - oy, x - ox] + np.float32(tie)) & (
                    ids[oy : oy + dist.shape[0], ox : ox + dist.shape[1]] == ids[y, x]
                )
                py, px = K.patch(mask, y - oy, x - ox)
                p = cam.back_project(px + ox, py + oy, dv[py + oy, px + ox])
                np.testing.assert_allclose(want[0], p.mean(axis=0), rtol=0, atol=1e-12)


def test_pruned_search_finds_the_full_searchs_nearest_pixels() -> None:
    # the kernel skips window rows and columns whose plane bound exceeds a distance already
    # reached; the nearest pixels (ties included) must be the full scan's: obstacles in front
    # of the robot (distance 0 where they hide it), beside it, and noisy ones behind
    rng = np.random.default_rng(11)
    dv, ids, _ = _scene(rng)
    k = CAM.intrinsics
    robot = np.isfinite(dv)
    for trial in range(6):
        df = np.full(dv.shape, 4.5, np.float32)
        y, x = rng.integers(5, 40), rng.integers(5, 55)
        df[y : y + 8, x : x + 6] = rng.uniform(0.6, 0.85)  # in front of the robot
        y, x = rng.integers(0, 44), rng.integers(0, 60)
        df[y : y + 4, x : x + 4] = rng.uniform(0.9, 1.3)
        noise = rng.random(dv.shape) < 0.05
        df[noise] = rng.uniform(0.7, 2.0, noise.sum()).astype(np.float32)
        for rho in (0.05, 0.15, 0.5):
            args = (dv, ids, np.array([True, trial % 2 == 0]), df, 4.5, k.fx, k.fy, k.cx, k.cy, rho)
            d0, a0 = numba_kernels.distances(*args)
            ds, as_ = _scalar_reference(*args)
            np.testing.assert_array_equal(a0, as_)
            np.testing.assert_allclose(d0, ds, rtol=3e-7, atol=0)
            if rho == 0.15:
                assert np.any(d0[robot] == 0) and np.any(d0[robot] > 0.02)
