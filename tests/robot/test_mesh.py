"""Tests of coexist.robot.mesh: closed-form mass properties, STL I/O, normals, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from coexist.errors import MeshError
from coexist.robot import mesh as M


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    k = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


# --------------------------------------------------------------------------- mass properties


def test_box_mass_properties_exact() -> None:
    a, b, c = 0.1, 0.2, 0.3
    props = M.mass_properties(M.box([a, b, c]))
    V = a * b * c
    assert props.volume == pytest.approx(V, rel=1e-13)
    np.testing.assert_allclose(props.centroid, 0.0, atol=1e-15)
    expected = V / 12 * np.diag([b**2 + c**2, a**2 + c**2, a**2 + b**2])
    np.testing.assert_allclose(props.inertia, expected, rtol=1e-12, atol=1e-18)


def test_moved_box_inertia_rotates_with_it() -> None:
    size = np.array([0.05, 0.12, 0.4])
    R, p = _rot([1.0, 2.0, -0.5], 0.7), np.array([0.3, -1.2, 2.0])
    props = M.mass_properties(M.box(size).transformed(_pose(R, p)))
    a, b, c = size
    body = size.prod() / 12 * np.diag([b**2 + c**2, a**2 + c**2, a**2 + b**2])
    assert props.volume == pytest.approx(size.prod(), rel=1e-12)
    np.testing.assert_allclose(props.centroid, p, atol=1e-14)
    np.testing.assert_allclose(props.inertia, R @ body @ R.T, rtol=0, atol=1e-12 * body.max())


@pytest.mark.parametrize("n", [6, 32, 200])
def test_polygonal_cylinder_closed_form(n: int) -> None:
    # A regular n-gon prism of circumradius r: A = n r^2 sin(t) / 2 with t = 2 pi / n and polar
    # area moment J = A r^2 (2 + cos t) / 6 (sum of the centre triangles).
    r, h = 0.07, 0.25
    t = 2 * np.pi / n
    A = 0.5 * n * r**2 * np.sin(t)
    J = A * r**2 * (2 + np.cos(t)) / 6
    V = A * h
    props = M.mass_properties(M.cylinder(r, h, segments=n))
    assert props.volume == pytest.approx(V, rel=1e-12)
    np.testing.assert_allclose(props.centroid, 0.0, atol=1e-15)
    expected = np.diag([h * J / 2 + V * h**2 / 12, h * J / 2 + V * h**2 / 12, h * J])
    np.testing.assert_allclose(props.inertia, expected, rtol=1e-11, atol=1e-15 * V)


def test_fine_cylinder_approaches_the_round_one() -> None:
    r, h = 0.06, 0.2
    props = M.mass_properties(M.cylinder(r, h, segments=512))
    V = np.pi * r**2 * h
    assert props.volume == pytest.approx(V, rel=1e-4)
    expected = V * np.diag([(3 * r**2 + h**2) / 12, (3 * r**2 + h**2) / 12, r**2 / 2])
    np.testing.assert_allclose(props.inertia, expected, rtol=2e-4, atol=1e-12 * V * h**2)


def test_sphere_and_capsule_approach_closed_forms() -> None:
    r = 0.1
    props = M.mass_properties(M.sphere(r, segments=256, rings=128))
    V = 4 / 3 * np.pi * r**3
    assert props.volume == pytest.approx(V, rel=5e-4)
    np.testing.assert_allclose(props.centroid, 0.0, atol=1e-15)
    np.testing.assert_allclose(props.inertia, 0.4 * V * r**2 * np.eye(3), rtol=1e-3, atol=1e-12)

    r, L = 0.05, 0.2
    cap = M.mass_properties(M.capsule(r, L, segments=256, cap_rings=64))
    assert cap.volume == pytest.approx(np.pi * r**2 * L + 4 / 3 * np.pi * r**3, rel=5e-4)


def test_inertia_for_mass_scales_to_kg() -> None:
    a, b, c, m = 0.1, 0.2, 0.3, 2.5
    inertia = M.inertia_for_mass(M.box([a, b, c]), m)
    np.testing.assert_allclose(
        inertia, m / 12 * np.diag([b**2 + c**2, a**2 + c**2, a**2 + b**2]), rtol=1e-12, atol=1e-16
    )


def test_link_mesh_mass_properties_match_trimesh() -> None:
    trimesh = pytest.importorskip("trimesh")
    from coexist.robot.lwr4p_geometry import link_meshes

    for i, m in link_meshes().items():
        ref = trimesh.Trimesh(m.vertices, m.faces, process=False)
        assert ref.is_watertight and ref.is_winding_consistent, f"link {i}"
        props = M.mass_properties(m)
        assert props.volume == pytest.approx(ref.volume, rel=1e-10), f"link {i}"
        np.testing.assert_allclose(props.centroid, ref.center_mass, atol=1e-12)
        scale = np.abs(ref.moment_inertia).max()
        np.testing.assert_allclose(props.inertia, ref.moment_inertia, rtol=0, atol=1e-9 * scale)


def test_mirror_keeps_outward_orientation() -> None:
    m = M.capsule(0.03, 0.1).transformed(np.diag([-1.0, 1.0, 1.0, 1.0]))
    assert M.mass_properties(m).volume > 0


# --------------------------------------------------------------------------------- errors


def test_open_mesh_is_rejected_with_reason() -> None:
    b = M.box([1.0, 1.0, 1.0])
    with pytest.raises(MeshError, match="not closed: 3 boundary edges"):
        M.mass_properties(M.TriMesh(b.vertices, b.faces[1:]))


def test_inside_out_mesh_is_rejected_with_reason() -> None:
    b = M.box([1.0, 1.0, 1.0])
    with pytest.raises(MeshError, match="non-positive volume.*inside out"):
        M.mass_properties(M.TriMesh(b.vertices, b.faces[:, ::-1]))


def test_inconsistent_winding_is_rejected_with_reason() -> None:
    b = M.box([1.0, 1.0, 1.0])
    f = b.faces.copy()
    f[0] = f[0, ::-1]
    with pytest.raises(MeshError, match="inconsistently oriented"):
        M.check_closed(M.TriMesh(b.vertices, f))


def test_missing_and_bad_stl_files(tmp_path: Path) -> None:
    missing = tmp_path / "nope.stl"
    with pytest.raises(MeshError, match="STL file not found: .*nope.stl"):
        M.read_stl(missing)
    junk = tmp_path / "junk.stl"
    junk.write_bytes(b"\x00" * 200)
    with pytest.raises(MeshError, match="neither a binary STL"):
        M.read_stl(junk)
    with pytest.raises(MeshError):  # still a CoexistError subclass
        M.read_stl(str(missing))


# ------------------------------------------------------------------------------------ STL


def test_binary_stl_round_trip(tmp_path: Path) -> None:
    from coexist.robot.lwr4p_geometry import link_meshes

    m = link_meshes()[2]
    path = tmp_path / "link2.stl"
    M.write_stl(path, m)
    assert path.stat().st_size == 84 + 50 * len(m.faces)
    back = M.read_stl(path)
    assert back.vertices.dtype == np.float64 and back.faces.dtype == np.int32
    assert len(back.vertices) == len(m.vertices) and len(back.faces) == len(m.faces)
    M.check_closed(back)  # welding restored the shared vertices
    np.testing.assert_allclose(
        np.sort(back.vertices, axis=0), np.sort(m.vertices, axis=0), atol=1e-7
    )
    p0, p1 = M.mass_properties(m), M.mass_properties(back)
    assert p1.volume == pytest.approx(p0.volume, rel=1e-5)


def test_binary_stl_whose_header_says_solid(tmp_path: Path) -> None:
    path = tmp_path / "solid_header.stl"
    M.write_stl(path, M.box([1.0, 2.0, 3.0]))
    data = bytearray(path.read_bytes())
    data[:11] = b"solid cube "
    path.write_bytes(bytes(data))
    assert M.mass_properties(M.read_stl(path)).volume == pytest.approx(6.0)


def test_ascii_stl(tmp_path: Path) -> None:
    # Unit cube [0, 1]^3, two triangles per side, written out by hand as ASCII STL.
    quads = [
        ((0, 0, 0), (0, 1, 0), (1, 1, 0), (1, 0, 0)),  # z = 0, normal -z
        ((0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)),  # z = 1
        ((0, 0, 0), (1, 0, 0), (1, 0, 1), (0, 0, 1)),  # y = 0
        ((0, 1, 0), (0, 1, 1), (1, 1, 1), (1, 1, 0)),  # y = 1
        ((0, 0, 0), (0, 0, 1), (0, 1, 1), (0, 1, 0)),  # x = 0
        ((1, 0, 0), (1, 1, 0), (1, 1, 1), (1, 0, 1)),  # x = 1
    ]
    lines = ["solid cube"]
    for q in quads:
        for tri in ((q[0], q[1], q[2]), (q[0], q[2], q[3])):
            lines += ["  facet normal 0 0 0", "    outer loop"]
            lines += [f"      vertex {x:.6e} {y:.6e} {z:.6e}" for x, y, z in tri]
            lines += ["    endloop", "  endfacet"]
    lines.append("endsolid cube")
    path = tmp_path / "cube_ascii.stl"
    path.write_text("\n".join(lines) + "\n")
    cube = M.read_stl(path)
    assert cube.vertices.shape == (8, 3) and cube.faces.shape == (12, 3)
    props = M.mass_properties(cube)
    assert props.volume == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_allclose(props.centroid, 0.5, rtol=1e-12)
    np.testing.assert_allclose(props.inertia, np.eye(3) / 6, rtol=1e-12, atol=1e-15)


# ------------------------------------------------------------------ normals and distances


def test_offset_along_normals_grows_sphere_radius() -> None:
    r, d = 0.1, 0.03
    grown = M.offset_along_normals(M.sphere(r, 64, 32), d)
    radii = np.linalg.norm(grown.vertices, axis=1)
    np.testing.assert_allclose(radii, r + d, rtol=0.01)
    shrunk = M.offset_along_normals(M.sphere(r, 64, 32), -d)
    np.testing.assert_allclose(np.linalg.norm(shrunk.vertices, axis=1), r - d, rtol=0.01)


def test_vertex_normals_point_outward() -> None:
    s = M.sphere(0.2, 24, 12)
    n = M.vertex_normals(s)
    cos = np.einsum("ij,ij->i", n, s.vertices / np.linalg.norm(s.vertices, axis=1, keepdims=True))
    assert cos.min() > 0.99


def test_point_mesh_distance_on_a_unit_cube() -> None:
    cube = M.box([1.0, 1.0, 1.0])
    pts = np.array(
        [
            [0.0, 0.0, 1.5],  # above a face: 1.0
            [0.8, 0.0, 0.8],  # beside an edge: sqrt(2) * 0.3
            [1.5, 1.5, 1.5],  # off a corner: sqrt(3)
            [0.0, 0.0, 0.2],  # inside: 0.3 to the nearest faces
        ]
    )
    np.testing.assert_allclose(
        M.point_mesh_distance(pts, cube), [1.0, np.sqrt(2) * 0.3, np.sqrt(3), 0.3], atol=1e-12
    )


def test_sample_surface_lies_on_the_surface() -> None:
    s = M.cylinder(0.05, 0.1, 16)
    pts = M.sample_surface(s, 500, rng=3)
    assert M.point_mesh_distance(pts, s).max() < 1e-12


def test_loft_implicit_traces_a_ball() -> None:
    r = 0.05
    z = r * np.sin(np.deg2rad(np.linspace(-85, 85, 35)))
    ball = M.loft_implicit(lambda p: np.linalg.norm(p, axis=1) - r, z, n_angles=48, r_max=0.1)
    M.check_closed(ball)
    assert np.linalg.norm(ball.vertices[:-2], axis=1) == pytest.approx(r, abs=1e-8)
    assert M.mass_properties(ball).volume == pytest.approx(4 / 3 * np.pi * r**3, rel=0.02)
