"""Depth-space distances (SPEC section 3): closed-form scenes, the occlusion rule, the window,
and the numba kernel against the NumPy reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scenes import FINE, box_between, column_x, pose, real_frame, robot_edge_x, virtual_of

from coexist.depth import _numpy_kernels as K
from coexist.depth.camera import Camera, Intrinsics
from coexist.depth.distances import depth_distances
from coexist.depth.filter import RobotFilter
from coexist.robot.mesh import sphere

EXACT = RobotFilter(open_radius=0)  # the paper's filter, nothing added


def _measure(robot, robot_T, obstacles, rho=0.1, backend="numba"):
    v = virtual_of(robot, robot_T, FINE)
    meshes = [robot] + [m for m, _ in obstacles]
    poses = [robot_T] + [T for _, T in obstacles]
    f = EXACT.apply(real_frame(meshes, poses, FINE), v)
    return depth_distances(v, f, np.array([True]), rho, backend)


def test_box_beside_and_behind_is_closed_form() -> None:
    zr, zo = 1.0, 1.04
    a = robot_edge_x(150, zr)
    x2 = column_x(170, zo)
    robot, T = box_between([-0.05, -0.05, zr], [a, 0.05, zr + 0.1])
    obst = box_between([x2, -0.04, zo], [x2 + 0.1, 0.04, zo + 0.1])
    di = _measure(robot, T, [obst])
    want = math.hypot(x2 - a, zo - zr)
    assert di.min_distance == pytest.approx(want, abs=1e-3)
    assert abs(di.min_distance - want) < 1e-4  # in fact far better than 1 mm


def test_obstacle_in_front_reaches_back_to_the_robot() -> None:
    # the occlusion rule: an obstacle nearer the camera counts at the robot's depth
    zr, zo = 1.0, 0.9
    a = robot_edge_x(150, zr)
    x2 = column_x(165, zr)  # its side face crosses the robot's depth at column 165
    robot, T = box_between([-0.05, -0.05, zr], [a, 0.05, zr + 0.1])
    obst = box_between([x2, -0.04, zo], [x2 + 0.1, 0.04, zo + 0.3])
    di = _measure(robot, T, [obst])
    assert di.min_distance == pytest.approx(x2 - a, abs=1e-4)
    # without the rule the nearest obstacle pixel would be 10 cm nearer the camera
    y, x = np.unravel_index(np.argmin(di.distance), di.distance.shape)
    o = di.nearest[y, x]
    assert di.obstacle_depth(o, di.virtual.depth[y, x]) >= di.virtual.depth[y, x]


def test_sphere_is_closed_form() -> None:
    zr = 1.0
    a = robot_edge_x(150, zr)
    robot, T = box_between([-0.05, -0.05, zr], [a, 0.05, zr + 0.1])
    c, r = np.array([0.15, 0.0, 1.12]), 0.08
    di = _measure(robot, T, [(sphere(r, 128, 64), pose(c))], rho=0.3)
    want = np.linalg.norm(c - [a, 0.0, zr]) - r
    assert di.min_distance == pytest.approx(want, abs=1e-3)


def test_window_covers_the_cube_and_no_more() -> None:
    # an obstacle straight beside the robot at the robot's depth is seen up to rho away
    zr = 1.0
    a = robot_edge_x(60, zr)
    robot, T = box_between([a - 0.04, -0.05, zr], [a, 0.05, zr + 0.1])
    for gap, seen in [(0.095, True), (0.12, False)]:
        x2 = a + gap
        obst = box_between([x2, -0.04, zr], [x2 + 0.1, 0.04, zr + 0.1])
        di = _measure(robot, T, [obst], rho=0.1)
        assert np.isfinite(di.min_distance) == seen
        if seen:
            assert di.min_distance == pytest.approx(gap, abs=1.5e-3)
    assert K.window_half_size(1.0, 1200.0, 0.1, 10**6) == math.ceil(0.1 * 1200 / 0.9)
    assert K.window_half_size(0.05, 1200.0, 0.1, 77) == 77  # camera inside the cube


def _random_small(rng: np.random.Generator):
    cam = Camera(Intrinsics(40, 30, 30.0, 30.0, 19.3, 14.6, 0.3, 5.0))
    h, w = 30, 40
    dv = np.full((h, w), np.inf, np.float32)
    ids = np.full((h, w), -1, np.int16)
    dv[5:20, 8:25] = rng.uniform(0.8, 1.5, (15, 17)).astype(np.float32)
    ids[5:20, 8:25] = rng.integers(0, 3, (15, 17))
    df = np.full((h, w), 4.5, np.float32)
    mask = rng.random((h, w)) < 0.15
    df[mask] = rng.uniform(0.6, 2.0, mask.sum()).astype(np.float32)
    return cam, dv, ids, df


@pytest.mark.parametrize("seed", range(4))
def test_numba_distances_equal_the_reference(seed: int) -> None:
    from coexist.depth import _numba_kernels as N

    rng = np.random.default_rng(seed)
    cam, dv, ids, df = _random_small(rng)
    cand = np.array([True, False, True])
    k = cam.intrinsics
    args = (dv, ids, cand, df, 4.5, k.fx, k.fy, k.cx, k.cy, 0.1)
    d0, a0 = K.distances(*args)
    d1, a1 = N.distances(*args)
    # same arithmetic; LLVM may round the last float32 bit differently
    np.testing.assert_allclose(d0, d1, rtol=1e-6)
    assert np.mean(a0 != a1) < 0.01
    assert np.isfinite(d0).any() and np.all(np.isinf(d0[ids == 1]))
