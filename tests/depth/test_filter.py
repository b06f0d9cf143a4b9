"""The robot filter: the paper's rule, the label image on an analytic scene (float and uint16
input), the static background, speckle removal, numba = NumPy reference."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import FINE, box_between, pose, real_frame, virtual_of
from scipy import ndimage

from coexist.depth import _numba_kernels as N
from coexist.depth import _numpy_kernels as K
from coexist.depth.filter import BackgroundModel, Label, RobotFilter
from coexist.depth.frame import DepthFrame, to_millimetres
from coexist.errors import InputError
from coexist.robot.mesh import sphere


def _scene():
    robot, T = box_between([-0.1, -0.08, 1.0], [0.05, 0.08, 1.2])
    ball = (sphere(0.05, 48, 24), pose([0.05, 0.0, 0.85]))  # in front of the robot's corner
    wall = box_between([-2.0, -2.0, 2.0], [2.0, 2.0, 2.1])
    v = virtual_of(robot, T, FINE, padding=0.03)
    frame = real_frame([robot, ball[0], wall[0]], [T, ball[1], wall[1]], FINE)
    d = frame.depth.copy()
    d[:10, :10] = np.nan  # no data
    d[:10, -10:] = 6.0  # beyond the 5 m range
    frame = DepthFrame(0.0, d, FINE)
    # ground truth regions, from the separate renders
    real_robot = np.isfinite(v.surface)
    from coexist.depth.virtual import render_meshes

    ball_d, _ = render_meshes([ball[0]], [ball[1]], FINE)
    on_ball = np.isfinite(ball_d) & (ball_d <= np.where(real_robot, v.surface, np.inf))
    wall_bg = np.full(FINE.intrinsics.shape, 2.0, np.float32)
    return v, frame, real_robot, on_ball, wall_bg


def _core(mask: np.ndarray, r: int = 2) -> np.ndarray:
    return ndimage.binary_erosion(mask, iterations=r)


@pytest.mark.parametrize("as_uint16", [False, True])
@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_labels_are_right_away_from_edges(as_uint16: bool, backend: str) -> None:
    v, frame, real_robot, on_ball, wall_bg = _scene()
    if as_uint16:
        frame = DepthFrame(0.0, to_millimetres(frame.depth), FINE)
    f = RobotFilter(backend, open_radius=1).apply(frame, v)
    lab = f.labels
    nodata = np.zeros(lab.shape, bool)
    nodata[:10, :10] = True
    far = np.zeros(lab.shape, bool)
    far[:10, -10:] = True
    rim = v.mask & ~real_robot & ~on_ball & ~nodata & ~far
    wall = ~v.mask & ~on_ball & ~nodata & ~far
    assert np.all(lab[_core(real_robot & ~on_ball & ~nodata & ~far)] == Label.ROBOT)
    assert np.all(lab[_core(on_ball)] == Label.OBSTACLE)
    assert np.all(lab[_core(rim, 1)] == Label.SHADOW)
    assert np.all(lab[_core(wall)] == Label.OBSTACLE)  # no background model yet
    assert np.all(lab[nodata] == Label.NO_DATA) and np.all(lab[far] == Label.OUT_OF_RANGE)
    assert f.valid_count() == lab.size - nodata.sum() - far.sum()
    # d_f: the real depth on obstacles, max_depth elsewhere (the paper's rule)
    obst = lab == Label.OBSTACLE
    assert np.all(f.depth[~obst] == f.max_depth)
    assert f.max_depth == FINE.intrinsics.far
    core = _core(on_ball)
    # (the 1-pixel grey opening moves depths on slopes by under a pixel's depth change)
    np.testing.assert_allclose(f.depth[core], frame.depth[core], atol=1e-3)
    # with the background model the wall is no obstacle
    bgf = RobotFilter(backend, backgrounds=[BackgroundModel.from_depth(wall_bg, FINE)])
    lab = bgf.apply(frame, v).labels
    assert np.all(lab[_core(wall)] == Label.BACKGROUND)
    assert np.all(lab[_core(on_ball)] == Label.OBSTACLE)


def test_speckle_is_removed_and_the_paper_rule_kept_when_off() -> None:
    v, frame, real_robot, on_ball, _ = _scene()
    d = frame.depth.copy()
    ys, xs = np.nonzero(_core(real_robot & ~on_ball, 4) & (frame.depth > 0))
    pick = np.random.default_rng(0).choice(len(ys), 30, replace=False)
    d[ys[pick], xs[pick]] = v.depth[ys[pick], xs[pick]] - 0.01  # single pixels in front
    noisy = DepthFrame(0.0, d, FINE)
    f = RobotFilter(open_radius=1).apply(noisy, v)
    assert np.all(f.labels[ys[pick], xs[pick]] == Label.SPECKLE)
    assert np.all(f.depth[ys[pick], xs[pick]] == f.max_depth)
    paper = RobotFilter(open_radius=0).apply(noisy, v)
    assert np.all(paper.labels[ys[pick], xs[pick]] == Label.OBSTACLE)
    np.testing.assert_array_equal(paper.depth[ys[pick], xs[pick]], d[ys[pick], xs[pick]])


@pytest.mark.parametrize("seed", range(3))
def test_numba_filter_equals_the_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    h, w = 30, 40
    dr = rng.uniform(0.2, 6.0, (h, w)).astype(np.float32)
    dr[rng.random((h, w)) < 0.1] = 0.0
    dv = np.where(rng.random((h, w)) < 0.4, rng.uniform(0.5, 3, (h, w)), np.inf).astype(np.float32)
    ds = np.where(np.isfinite(dv) & (rng.random((h, w)) < 0.7), dv + 0.03, np.inf).astype(
        np.float32
    )
    bg = np.where(rng.random((h, w)) < 0.5, rng.uniform(1, 5, (h, w)), 0).astype(np.float32)
    for r in (0, 1, 2):
        args = (dr, dv, ds, bg, 0.5, 4.5, 4.5, 0.03, 0.09, 0.04, r)
        found: list = []
        valid: list = []
        a, b = K.robot_filter(*args), N.robot_filter(*args, found=found, valid=valid)
        assert valid == [np.count_nonzero((a[1] != Label.NO_DATA) & (a[1] != Label.OUT_OF_RANGE))]
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
        # the box the filter reports is the obstacles' bounding box
        ys, xs = np.nonzero(a[0] < 4.5)
        box = (ys.min(), ys.max(), xs.min(), xs.max()) if len(ys) else (h, -1, w, -1)
        assert found == [box]
        # told the rows and columns of the robot's pixels, it reads dv and ds only there: a
        # robot confined to a box gives the reference's images whether or not it is told
        ry, rx = slice(5, 21), slice(8, 31)
        inner = np.full_like(dv, np.inf)
        inner[ry, rx] = dv[ry, rx]
        iargs = (dr, inner, ds, bg, *args[4:])
        ref = K.robot_filter(*iargs)
        for rb in (None, (5, 20, 8, 30), (3, 25, 0, 35)):
            got = N.robot_filter(*iargs, robot_box=rb)
            np.testing.assert_array_equal(got[0], ref[0])
            np.testing.assert_array_equal(got[1], ref[1])
    assert set(np.unique(a[1])) <= {int(x) for x in Label}


def test_background_from_frames_leaves_the_robot_out() -> None:
    v, frame, real_robot, *_ = _scene()
    bg = BackgroundModel.from_frames([frame, frame], virtual=[v, v])
    assert np.all(bg.depth[v.mask] == 0)  # never seen without the robot: unknown
    outside = ~v.mask & (frame.depth > 0) & (frame.depth < 5)
    np.testing.assert_array_equal(bg.depth[outside], frame.depth[outside])
    with pytest.raises(InputError):
        BackgroundModel.from_frames([])


def test_mismatched_virtual_image_is_refused() -> None:
    v, frame, *_ = _scene()
    from coexist.depth.camera import Camera

    other = Camera(FINE.intrinsics, name="other")
    with pytest.raises(InputError, match="does not match"):
        RobotFilter().apply(DepthFrame(0.0, frame.depth, other), v)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_a_cropped_filter_gives_the_crop_of_the_whole_filtering(backend: str) -> None:
    # what ContactLocalizer's tie-break relies on: a window of the frame, filtered with the
    # window's camera (its principal point moved) and the background's crop
    v, frame, _, _, wall_bg = _scene()
    robot, T = box_between([-0.1, -0.08, 1.0], [0.05, 0.08, 1.2])
    full = RobotFilter(backend, backgrounds=[BackgroundModel.from_depth(wall_bg, FINE)])
    whole = full.apply(frame, v)
    window = (40, 139, 60, 199)  # rows, columns (inclusive)
    y0, y1, x0, x1 = window
    filt, cam = full.cropped(FINE, window)
    assert cam.intrinsics.shape == (100, 140) and cam.name == FINE.name
    assert (cam.intrinsics.cx, cam.intrinsics.cy) == (119.5 - 60, 90.0 - 40)
    crop = DepthFrame(0.0, frame.depth[y0 : y1 + 1, x0 : x1 + 1], cam)
    part = filt.apply(crop, virtual_of(robot, T, cam, padding=0.03))
    inner = np.s_[2:-2, 2:-2]  # the grey opening's border pixels aside
    sub = np.s_[y0 : y1 + 1, x0 : x1 + 1]
    np.testing.assert_array_equal(part.labels[inner], whole.labels[sub][inner])
    np.testing.assert_allclose(part.depth[inner], whole.depth[sub][inner], atol=1e-6)
    assert part.source is crop and whole.source is frame  # the raw frame is kept
    with pytest.raises(InputError, match="not inside the 240x180 image"):
        full.cropped(FINE, (0, 180, 0, 10))
