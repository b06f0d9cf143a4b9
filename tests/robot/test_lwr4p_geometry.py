"""Tests of the project's own LWR4+ link meshes, including a comparison with the real meshes."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from coexist.robot import lwr4p_geometry as G
from coexist.robot import mesh as M
from coexist.robot.lwr4p_geometry import link_meshes

REAL_DIR = Path(__file__).resolve().parents[3] / "shared" / "real" / "lwr4plus_meshes"

# Tolerances reached against the real meshes (worst link in brackets when measured): symmetric
# mean surface distance [m] (base, 3.3 mm), bounding-box corner difference [m] (0.6 mm), and
# volume ratio ours / real (link 5, 1.07).
MEAN_DISTANCE_M = 0.004
BBOX_M = 0.002
VOLUME_RATIO = (0.93, 1.08)
N_SAMPLES = 600


@pytest.fixture(scope="module")
def meshes() -> dict[int, M.TriMesh]:
    return link_meshes()


def test_every_link_is_a_closed_positive_solid(meshes: dict[int, M.TriMesh]) -> None:
    assert sorted(meshes) == list(range(8))
    for i, m in meshes.items():
        assert m.vertices.dtype == np.float64 and m.faces.dtype == np.int32, i
        M.check_closed(m)
        assert M.mass_properties(m).volume > 0, i
        assert 300 <= len(m.faces) <= 3000, (i, len(m.faces))


def test_links_meet_at_the_joints(meshes: dict[int, M.TriMesh]) -> None:
    # Arm links: pivot housings are round (radius 6 cm) about the next/previous joint origin.
    hi1, lo2 = meshes[1].bounds[1], meshes[2].bounds[0]
    assert hi1[2] == pytest.approx(0.20 + 0.06, abs=1e-3)  # link 1 top: J2 housing
    assert lo2[2] == pytest.approx(-0.06, abs=1e-3)  # link 2 bottom: the same housing
    assert hi1[1] > 0.09 and lo2[1] < -0.09  # the two halves sit on either side of y = 0
    assert meshes[0].bounds[1, 2] < 0.11 and meshes[7].bounds[1, 2] <= 1e-9


def test_meshes_are_fresh_copies() -> None:
    link_meshes()[1].vertices[:] = 0.0
    assert np.ptp(link_meshes()[1].vertices) > 0.1


def test_shipped_meshes_are_the_generated_ones() -> None:
    # the package ships the meshes to save the 3 s of generating them per process; a change to
    # their code must come with the file regenerated, or they are generated afresh
    shipped = G._load(G.SHIPPED)
    assert shipped is not None, (
        f"{G.SHIPPED} is missing or stale: run `python -m coexist.robot.lwr4p_geometry`"
    )
    fresh = G._generate()
    assert len(shipped) == len(fresh) == 8
    for i, (a, b) in enumerate(zip(shipped, fresh, strict=True)):
        assert a.vertices.dtype == b.vertices.dtype and a.faces.dtype == b.faces.dtype, i
        assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces), i


def test_missing_or_stale_mesh_files_are_not_used(tmp_path: Path) -> None:
    assert G._load(tmp_path / "none.npz") is None
    path = G.write(tmp_path / "meshes.npz")
    assert G._load(path) is not None
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["source_digest"] = np.array("0" * 64)  # as if written by other code
    np.savez(path, **arrays)
    assert G._load(path) is None


def _real_placements() -> dict[int, tuple[Path, np.ndarray]]:
    """Link index -> (STL file, visual origin in the link frame) read from the xacro."""
    root = ET.parse(REAL_DIR / "kuka_lwr.urdf.xacro").getroot()

    def floats(text: str) -> list[float]:
        return [float(t.replace("${M_PI}", repr(math.pi))) for t in text.split()]

    out = {}
    for visual in root.iter("visual"):
        mesh = visual.find("geometry/mesh")
        if mesh is None:
            continue
        name = Path(mesh.get("filename", "")).name
        index = 0 if name.lower() == "base.stl" else int(Path(name).stem.split("_")[1])
        origin = visual.find("origin")
        xyz = floats(origin.get("xyz", "0 0 0"))
        roll, pitch, yaw = floats(origin.get("rpy", "0 0 0"))
        cr, sr, cp, sp, cy, sy = (f(a) for a in (roll, pitch, yaw) for f in (math.cos, math.sin))
        T = np.eye(4)
        T[:3, :3] = (
            np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
            @ np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
            @ np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        )
        T[:3, 3] = xyz
        out[index] = (REAL_DIR / name, T)
    return out


@pytest.fixture(scope="module")
def real_meshes() -> dict[int, M.TriMesh]:
    if not REAL_DIR.is_dir():
        pytest.skip(f"real LWR4+ meshes not available: {REAL_DIR} does not exist")
    placements = _real_placements()
    assert sorted(placements) == list(range(8))
    # The xacro puts J2 0.5 mm higher (0.2005 m above J1) than our 0.20 m; each mesh is placed
    # relative to its own joint, so only link 1's top differs by that, far below the tolerance.
    return {i: M.read_stl(path).transformed(T) for i, (path, T) in placements.items()}


def test_reader_agrees_with_trimesh_on_real_files() -> None:
    trimesh = pytest.importorskip("trimesh")
    if not REAL_DIR.is_dir():
        pytest.skip(f"real LWR4+ meshes not available: {REAL_DIR} does not exist")
    path = REAL_DIR / "link_3.STL"
    ours, ref = M.read_stl(path), trimesh.load(path, force="mesh")
    assert len(ours.faces) == len(ref.faces)
    assert M.mass_properties(ours).volume == pytest.approx(ref.volume, rel=1e-6)


@pytest.mark.parametrize("link", range(8))
def test_shape_is_close_to_the_real_link(
    link: int, meshes: dict[int, M.TriMesh], real_meshes: dict[int, M.TriMesh]
) -> None:
    ours, real = meshes[link], real_meshes[link]
    to_real = M.point_mesh_distance(M.sample_surface(ours, N_SAMPLES, rng=link), real)
    to_ours = M.point_mesh_distance(M.sample_surface(real, N_SAMPLES, rng=10 + link), ours)
    mean = 0.5 * (to_real.mean() + to_ours.mean())
    assert mean <= MEAN_DISTANCE_M, f"link {link}: mean surface distance {mean * 1e3:.2f} mm"
    bbox = np.abs(ours.bounds - real.bounds).max()
    assert bbox <= BBOX_M, f"link {link}: bounding boxes differ by {bbox * 1e3:.2f} mm"
    ratio = M.mass_properties(ours).volume / M.mass_properties(real).volume
    assert VOLUME_RATIO[0] <= ratio <= VOLUME_RATIO[1], f"link {link}: volume ratio {ratio:.3f}"
