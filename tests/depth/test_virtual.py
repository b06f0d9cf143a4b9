"""VirtualRenderer and the rasteriser: closed-form depths, fast kernels = NumPy reference,
any URDF's meshes (the real LWR4+ CAD, the Panda), padding, the real surface point."""

from __future__ import annotations

import numpy as np
import pytest
from real_lwr import real_lwr_geometry

from coexist.depth.camera import Camera, Intrinsics, look_at
from coexist.depth.virtual import (
    VirtualRenderer,
    closest_points_on_triangles,
    render_meshes,
    simplify,
)
from coexist.robot import load_description
from coexist.robot.mesh import box, point_mesh_distance, sphere
from coexist.robot.model import RobotModel
from coexist.sim.world import WorldConfig

SMALL = Intrinsics(64, 48, 60.0, 60.0, 31.7, 23.4, 0.3, 5.0)


def _pose(p: np.ndarray | list[float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = p
    return T


def _sphere_depth(cam: Camera, c: np.ndarray, r: float) -> np.ndarray:
    """Closed-form depth of a sphere (camera frame centre ``c``) at every pixel centre."""
    k = cam.intrinsics
    u, v = np.meshgrid(np.arange(k.width), np.arange(k.height))
    ray = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u, float)], -1)
    # |t ray - c|^2 = r^2, depth = t (ray z = 1)
    a = (ray * ray).sum(-1)
    b = -2 * (ray * c).sum(-1)
    cc = c @ c - r * r
    disc = b * b - 4 * a * cc
    with np.errstate(invalid="ignore"):
        t = (-b - np.sqrt(disc)) / (2 * a)
    return np.where(disc > 0, t, np.inf)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_box_and_sphere_depths_are_closed_form(backend: str) -> None:
    cam = Camera(Intrinsics(160, 120, 150.0, 150.0, 79.5, 59.5, 0.3, 5.0))
    # a box whose front face z = 1.0 covers |x| <= 0.2, |y| <= 0.15
    depth, ids = render_meshes([box([0.4, 0.3, 0.2])], [_pose([0, 0, 1.1])], cam, backend)
    k = cam.intrinsics
    u, v = np.meshgrid(np.arange(k.width), np.arange(k.height))
    x, y = (u - k.cx) / k.fx, (v - k.cy) / k.fy
    inside = (np.abs(x) < 0.2 - 0.01) & (np.abs(y) < 0.15 - 0.01)
    outside = (np.abs(x) > 0.2 + 0.01) | (np.abs(y) > 0.15 + 0.01)
    np.testing.assert_allclose(depth[inside], 1.0, atol=1e-6)
    assert (
        np.all(ids[inside] == 0) and np.all(np.isinf(depth[outside])) and np.all(ids[outside] < 0)
    )
    # a sphere: the polygon's chord error is below 0.5 mm for 64 x 32 segments of 10 cm
    c = np.array([0.05, -0.03, 0.8])
    depth, _ = render_meshes([sphere(0.1, 64, 32)], [_pose(c)], cam, backend)
    exact = _sphere_depth(cam, c, 0.1)
    core = np.isfinite(exact) & (exact < c[2] - 0.07)  # facing the camera within 45 deg
    assert core.sum() > 500
    assert np.abs(depth[core] - exact[core]).max() < 5e-4


def _random_scene(rng: np.random.Generator) -> tuple[list, list]:
    meshes, poses = [], []
    for _ in range(6):
        meshes.append(box(rng.uniform(0.05, 0.3, 3)) if rng.random() < 0.5 else sphere(0.08, 12, 6))
        R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        R *= np.sign(np.linalg.det(R))
        T = _pose(rng.uniform([-0.3, -0.2, 0.8], [0.3, 0.2, 1.6]))
        T[:3, :3] = R
        meshes[-1], poses = meshes[-1], [*poses, T]
    return meshes, poses


@pytest.mark.parametrize("cull", [True, False])
def test_numba_rasteriser_equals_the_reference(cull: bool) -> None:
    rng = np.random.default_rng(3)
    cam = Camera(SMALL)
    for _ in range(5):
        meshes, poses = _random_scene(rng)
        a = render_meshes(meshes, poses, cam, "numpy", cull=cull)
        b = render_meshes(meshes, poses, cam, "numba", cull=cull)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])


@pytest.mark.parametrize("name", ["lwr4p", "panda"])
def test_robot_render_numba_equals_numpy_and_padding_grows(name: str) -> None:
    robot = RobotModel(load_description(name))
    cam = Camera(
        WorldConfig().default_camera().intrinsics.scaled(128, 106),
        WorldConfig().default_camera().pose,
    )
    fast = VirtualRenderer(robot, backend="numba", cell=0.01)
    ref = VirtualRenderer(robot, backend="numpy", cell=0.01)
    rng = np.random.default_rng(0)
    for _ in range(3):
        q = robot.random_configuration(rng)
        a, b = fast.render(q, cam), ref.render(q, cam)
        np.testing.assert_array_equal(a.depth, b.depth)
        np.testing.assert_array_equal(a.link_id, b.link_id)
        np.testing.assert_array_equal(a.surface, b.surface)
        # the padded robot covers the real one and is nearer the camera
        real = np.isfinite(a.surface)
        assert real.sum() > 50 and np.all(np.isfinite(a.depth[real]))
        assert a.mask.sum() > 1.2 * real.sum()
        assert np.all(a.depth[real] <= a.surface[real] + 1e-6)
        assert set(np.unique(a.link_id[a.mask])) <= set(range(len(fast.link_names)))


def test_real_lwr4p_cad_meshes_render() -> None:
    real_lwr = real_lwr_geometry()
    robot = RobotModel(load_description("lwr4p"))
    cam = WorldConfig().default_camera()
    vr = VirtualRenderer(robot, geometry=real_lwr, padding=0.0, cell=0.0)
    ours = VirtualRenderer(robot, padding=0.0, cell=0.0)
    q = np.array([0.3, 0.6, 0.0, -1.0, 0.2, 0.5, 0.0])
    a, b = vr.render(q, cam), ours.render(q, cam)
    ra, rb = np.isfinite(a.depth), np.isfinite(b.depth)
    assert vr.n_faces[0] == sum(g.mesh.faces.shape[0] for g in real_lwr)
    # the project's own LWR4+ meshes and KUKA's CAD cover nearly the same pixels
    assert (ra & rb).sum() / (ra | rb).sum() > 0.85
    assert vr.link_names == ("base", *(f"link{i}" for i in range(1, 8)))


def test_simplify_keeps_the_surface_within_the_cell() -> None:
    m = sphere(0.1, 64, 32)
    s = simplify(m, 0.01)
    assert len(s.faces) < 0.7 * len(m.faces)
    assert point_mesh_distance(s.vertices, m).max() < 0.01


def test_surface_point_is_on_the_real_surface() -> None:
    robot = RobotModel(load_description("lwr4p"))
    vr = VirtualRenderer(robot)
    q = np.zeros(7)
    T = robot.link_pose(q, "link4")
    p = T[:3, 3] + T[:3, :3] @ [0.2, 0.0, 0.1]  # 20 cm off the link axis
    s = vr.surface_point(q, "link4", p)
    geom = [g for g in robot.description.geometry if g.link == "link4"][0]
    local = np.linalg.solve(T, np.append(s, 1))[:3]
    local_mesh = np.linalg.solve(geom.placement, np.append(local, 1))[:3]
    assert point_mesh_distance(local_mesh[None], geom.mesh)[0] < 1e-9
    # and it is the nearest one
    d = point_mesh_distance(
        np.linalg.solve(geom.placement, np.linalg.solve(T, np.append(p, 1)))[None, :3], geom.mesh
    )[0]
    assert np.linalg.norm(p - s) == pytest.approx(d, abs=1e-9)


def test_closest_point_regions() -> None:
    tri = np.array([[[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]])
    for p, want in [
        ([0.2, 0.2, 1.0], [0.2, 0.2, 0]),
        ([-1, -1, 0], [0, 0, 0]),
        ([2, -1, 0], [1, 0, 0]),
        ([-1, 2, 0], [0, 1, 0]),
        ([0.5, -1, 0], [0.5, 0, 0]),
        ([-1, 0.5, 0], [0, 0.5, 0]),
        ([1, 1, 0], [0.5, 0.5, 0]),
    ]:
        np.testing.assert_allclose(closest_points_on_triangles(np.array(p, float), tri)[0], want)


def test_bad_inputs() -> None:
    from coexist.errors import InputError, UnknownNameError

    robot = RobotModel(load_description("lwr4p"))
    with pytest.raises(UnknownNameError, match="link"):
        VirtualRenderer(robot, padding={"nolink": 0.02})
    vr = VirtualRenderer(robot)
    with pytest.raises(InputError, match="shape"):
        vr.render(np.zeros(6), Camera(SMALL))
    with pytest.raises(InputError, match="Camera"):
        vr.render(np.zeros(7), SMALL)  # type: ignore[arg-type]
    _ = look_at
