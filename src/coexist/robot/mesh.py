"""Triangle meshes: STL input/output, exact mass properties, normals, primitives and lofts.

Everything here depends on numpy only. A :class:`TriMesh` is an indexed mesh in metres with faces
wound counter-clockwise seen from outside, so that face normals ``(b - a) x (c - a)`` point out
and the signed volume of a closed mesh is positive.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from coexist.errors import MeshError

__all__ = [
    "MassProperties",
    "TriMesh",
    "box",
    "capsule",
    "check_closed",
    "cylinder",
    "face_normals",
    "inertia_for_mass",
    "loft",
    "loft_implicit",
    "mass_properties",
    "offset_along_normals",
    "point_mesh_distance",
    "read_stl",
    "sample_surface",
    "section_rings",
    "sphere",
    "vertex_normals",
    "weld",
    "write_stl",
]


class TriMesh(NamedTuple):
    """An indexed triangle mesh.

    Attributes
    ----------
    vertices : np.ndarray
        (V, 3) float64 vertex positions [m].
    faces : np.ndarray
        (F, 3) int32 vertex indices, counter-clockwise seen from outside.
    """

    vertices: np.ndarray
    faces: np.ndarray

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) array: row 0 the minimum, row 1 the maximum corner of the bounding box [m]."""
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    @property
    def triangles(self) -> np.ndarray:
        """(F, 3, 3) corner positions of every face [m]."""
        return self.vertices[self.faces]

    @property
    def area(self) -> float:
        """Total surface area [m^2]."""
        return float(0.5 * np.linalg.norm(_face_cross(self), axis=1).sum())

    def transformed(self, T: np.ndarray) -> TriMesh:
        """Copy with vertices mapped by the homogeneous transform ``T`` (4, 4) [m].

        A transform with negative determinant (a mirror) also reverses the winding, so the result
        stays outward oriented.
        """
        T = np.asarray(T, dtype=float)
        if T.shape != (4, 4):
            raise ValueError(f"T must have shape (4, 4), got {T.shape}")
        v = self.vertices @ T[:3, :3].T + T[:3, 3]
        f = self.faces if np.linalg.det(T[:3, :3]) > 0 else self.faces[:, ::-1]
        return TriMesh(v, np.ascontiguousarray(f, dtype=np.int32))


class MassProperties(NamedTuple):
    """Mass properties of a closed mesh for unit density.

    Attributes
    ----------
    volume : float
        Enclosed volume [m^3].
    centroid : np.ndarray
        (3,) centre of volume [m].
    inertia : np.ndarray
        (3, 3) inertia tensor about the centroid for density 1 [m^5] (multiply by a density in
        [kg/m^3] to get [kg m^2]).
    """

    volume: float
    centroid: np.ndarray
    inertia: np.ndarray


def _mesh(vertices: np.ndarray, faces: np.ndarray) -> TriMesh:
    return TriMesh(
        np.ascontiguousarray(vertices, dtype=np.float64),
        np.ascontiguousarray(faces, dtype=np.int32),
    )


def _face_cross(mesh: TriMesh) -> np.ndarray:
    t = mesh.vertices[mesh.faces]
    return np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])


# ----------------------------------------------------------------------------------------- STL


def weld(vertices: np.ndarray, faces: np.ndarray, tol: float = 1e-8) -> TriMesh:
    """Merge vertices closer than about ``tol`` [m] and drop faces that collapse.

    Parameters
    ----------
    vertices : np.ndarray
        (V, 3) positions [m].
    faces : np.ndarray
        (F, 3) indices into ``vertices``.
    tol : float
        Grid size used to identify equal vertices [m].

    Returns
    -------
    TriMesh
        The indexed mesh without duplicate vertices or degenerate (repeated-index) faces.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    # Two grids offset by half a cell, so that near-equal points split by a cell boundary of
    # the first grid are still merged by the second.
    for shift in (0.0, 0.5):
        key = np.floor(v / tol + shift).astype(np.int64)
        _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
        v, f = v[first], inverse.reshape(-1)[f]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])
    return _mesh(v, f[keep])


def read_stl(path: str | Path, tol: float = 1e-8) -> TriMesh:
    """Read a binary or ASCII STL file into an indexed, welded mesh.

    Parameters
    ----------
    path : str or Path
        The file; coordinates are taken as metres.
    tol : float
        Vertices closer than about this are merged [m]; the default is the float32 resolution
        of coordinates around 0.1 m.

    Raises
    ------
    MeshError
        If the file is missing, truncated or not an STL file.
    """
    path = Path(path)
    if not path.is_file():
        raise MeshError(f"STL file not found: {path}")
    data = path.read_bytes()
    # A binary STL may also start with "solid", so trust the size implied by its count first.
    if len(data) >= 84:
        (n,) = struct.unpack_from("<I", data, 80)
        if len(data) == 84 + 50 * n:
            rec = np.frombuffer(data, dtype=np.uint8, offset=84).reshape(n, 50)
            tri = rec[:, 12:48].copy().view("<f4").reshape(n, 3, 3).astype(np.float64)
            return _weld_triangles(tri, tol, path)
    head = data[:512].lstrip().lower()
    if not head.startswith(b"solid"):
        raise MeshError(f"{path} is neither a binary STL (size mismatch) nor an ASCII STL")
    tokens = data.decode("ascii", errors="replace").split()
    coords = [tokens[i + 1 : i + 4] for i, t in enumerate(tokens) if t.lower() == "vertex"]
    try:
        tri = np.array(coords, dtype=np.float64)
    except ValueError as exc:
        raise MeshError(f"{path}: malformed ASCII STL vertex line ({exc})") from exc
    if tri.size == 0 or len(tri) % 3:
        raise MeshError(f"{path}: ASCII STL has {len(tri)} vertices, not a multiple of 3 (> 0)")
    return _weld_triangles(tri.reshape(-1, 3, 3), tol, path)


def _weld_triangles(tri: np.ndarray, tol: float, path: Path) -> TriMesh:
    if len(tri) == 0:
        raise MeshError(f"{path} contains no triangles")
    if not np.all(np.isfinite(tri)):
        raise MeshError(f"{path} contains non-finite coordinates")
    n = len(tri)
    return weld(tri.reshape(-1, 3), np.arange(3 * n).reshape(n, 3), tol)


def write_stl(path: str | Path, mesh: TriMesh) -> None:
    """Write ``mesh`` as a binary STL file (coordinates in metres, float32).

    Parameters
    ----------
    path : str or Path
        Destination file, overwritten.
    mesh : TriMesh
        The mesh to write.
    """
    t = mesh.vertices[mesh.faces]
    n = face_normals(mesh)
    rec = np.zeros(len(t), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["n"], rec["v"] = n, t
    header = b"coexist binary STL".ljust(80, b" ")
    Path(path).write_bytes(header + struct.pack("<I", len(t)) + rec.tobytes())


# ------------------------------------------------------------------------ topology and volume


def check_closed(mesh: TriMesh) -> None:
    """Raise :class:`MeshError` unless every edge joins exactly two consistently wound faces.

    Parameters
    ----------
    mesh : TriMesh
        The mesh to check.
    """
    f = np.asarray(mesh.faces, dtype=np.int64)
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise MeshError(f"mesh faces must be a non-empty (F, 3) array, got shape {f.shape}")
    nv = int(f.max()) + 1
    d = f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    key = d[:, 0] * nv + d[:, 1]
    uniq, counts = np.unique(key, return_counts=True)
    if np.any(counts > 1):
        raise MeshError(
            f"mesh has {int(np.sum(counts > 1))} directed edges used twice: faces are "
            "inconsistently oriented or the surface is non-manifold"
        )
    rev = d[:, 1] * nv + d[:, 0]
    boundary = int(np.sum(~np.isin(rev, uniq)))
    if boundary:
        raise MeshError(f"mesh is not closed: {boundary} boundary edges (holes in the surface)")


def mass_properties(mesh: TriMesh) -> MassProperties:
    """Exact volume, centroid and central inertia of a closed mesh for unit density.

    Sums signed tetrahedra spanned by each face and a reference point (divergence theorem).

    Parameters
    ----------
    mesh : TriMesh
        A closed, outward-oriented mesh [m].

    Returns
    -------
    MassProperties
        volume [m^3], centroid [m], inertia about the centroid [m^5].

    Raises
    ------
    MeshError
        If the mesh is open, inconsistently wound or encloses non-positive volume.
    """
    check_closed(mesh)
    ref = mesh.vertices.mean(axis=0)  # expand about a nearby point to limit cancellation
    t = mesh.vertices[mesh.faces] - ref
    a, b, c = t[:, 0], t[:, 1], t[:, 2]
    vol6 = np.einsum("ij,ij->i", a, np.cross(b, c))
    volume = vol6.sum() / 6.0
    scale = float(np.abs(t).max()) ** 3 if t.size else 0.0
    if not volume > 1e-12 * scale:
        raise MeshError(
            f"mesh encloses non-positive volume {volume:.3e} m^3: faces are wound clockwise "
            "(inside out) or the mesh is degenerate"
        )
    s = a + b + c
    centroid = (vol6[:, None] * s).sum(axis=0) / (24.0 * volume)
    # Second moment of a tetrahedron (0, a, b, c): V/20 (a a^T + b b^T + c c^T + s s^T).
    outer = (
        np.einsum("ni,nj->nij", a, a)
        + np.einsum("ni,nj->nij", b, b)
        + np.einsum("ni,nj->nij", c, c)
        + np.einsum("ni,nj->nij", s, s)
    )
    second = np.einsum("n,nij->ij", vol6 / 120.0, outer)
    second -= volume * np.outer(centroid, centroid)
    inertia = np.trace(second) * np.eye(3) - second
    return MassProperties(float(volume), centroid + ref, 0.5 * (inertia + inertia.T))


def inertia_for_mass(mesh: TriMesh, mass: float) -> np.ndarray:
    """Central inertia tensor of the mesh as a uniform solid of the given mass.

    Parameters
    ----------
    mesh : TriMesh
        A closed, outward-oriented mesh [m].
    mass : float
        Total mass [kg].

    Returns
    -------
    np.ndarray
        (3, 3) inertia about the centroid, axes of the mesh frame [kg m^2].
    """
    props = mass_properties(mesh)
    return props.inertia * (float(mass) / props.volume)


# ---------------------------------------------------------------------------------- normals


def face_normals(mesh: TriMesh) -> np.ndarray:
    """(F, 3) outward unit face normals (zero for degenerate faces)."""
    return triangle_normals(mesh.vertices[mesh.faces])


def triangle_normals(triangles: np.ndarray) -> np.ndarray:
    """(F, 3) unit normals of (F, 3, 3) triangles, counter-clockwise seen from outside (zero
    for degenerate ones)."""
    t = triangles
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)


def vertex_normals(mesh: TriMesh) -> np.ndarray:
    """(V, 3) area-weighted unit vertex normals: the normalised sum of adjacent face normals
    weighted by face area."""
    n = _face_cross(mesh)  # |cross| = 2 * area, so this is already area-weighted
    acc = np.zeros_like(mesh.vertices)
    for k in range(3):
        np.add.at(acc, mesh.faces[:, k], n)
    length = np.linalg.norm(acc, axis=1, keepdims=True)
    return np.divide(acc, length, out=np.zeros_like(acc), where=length > 0)


def offset_along_normals(mesh: TriMesh, distance: float) -> TriMesh:
    """Copy of ``mesh`` with every vertex moved along its area-weighted vertex normal.

    Parameters
    ----------
    mesh : TriMesh
        Outward-oriented mesh [m].
    distance : float
        Offset [m]; positive grows the solid, negative shrinks it. For a smooth convex surface
        the result is close to the true offset surface; sharp edges are bevelled less than
        ``distance`` because their vertex normals average the adjacent faces.

    Returns
    -------
    TriMesh
        Same faces, moved vertices.
    """
    return _mesh(mesh.vertices + float(distance) * vertex_normals(mesh), mesh.faces.copy())


# --------------------------------------------------------------------- sampling and distance


def sample_surface(mesh: TriMesh, n: int, rng: np.random.Generator | int | None = 0) -> np.ndarray:
    """Draw ``n`` points uniformly (by area) on the surface [m], shape (n, 3)."""
    return sample_surface_faces(mesh, n, rng)[0]


def sample_surface_faces(
    mesh: TriMesh, n: int, rng: np.random.Generator | int | None = 0
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points uniformly (by area) on the surface [m], (n, 3), and the index of the face
    each lies on, (n,) (e.g. for its normal, :func:`face_normals`)."""
    rng = np.random.default_rng(rng)
    area = np.linalg.norm(_face_cross(mesh), axis=1)
    idx = rng.choice(len(area), size=n, p=area / area.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    t = mesh.vertices[mesh.faces[idx]]
    return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0]), idx


def _segment_dist2(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    denom = np.einsum("...i,...i->...", ab, ab)
    s = np.einsum("...i,...i->...", p - a, ab) / np.where(denom > 0, denom, 1.0)
    q = a + np.clip(s, 0.0, 1.0)[..., None] * ab
    return np.einsum("...i,...i->...", p - q, p - q)


def point_mesh_distance(points: np.ndarray, mesh: TriMesh, chunk: int = 64) -> np.ndarray:
    """Unsigned distance from each point to the nearest point of the mesh surface [m].

    Exact (closest point on each triangle), brute force over all faces: meant for meshes of a
    few thousand faces, as used in tests and calibration.

    Parameters
    ----------
    points : np.ndarray
        (P, 3) query points [m].
    mesh : TriMesh
        The surface.
    chunk : int
        Points handled per vectorised batch (memory ~ chunk * F * 100 bytes).

    Returns
    -------
    np.ndarray
        (P,) distances [m].
    """
    points = np.atleast_2d(np.asarray(points, dtype=np.float64))
    t = mesh.vertices[mesh.faces]
    a, b, c = t[:, 0], t[:, 1], t[:, 2]
    n = np.cross(b - a, c - a)
    nn = np.einsum("ij,ij->i", n, n)
    ok = nn > 0
    out = np.empty(len(points))
    for start in range(0, len(points), chunk):
        p = points[start : start + chunk, None, :]  # (P, 1, 3)
        # Closest point is the plane projection when that lies inside, else on an edge.
        w = p - a
        h = np.einsum("pfi,fi->pf", w, n) / np.where(ok, nn, 1.0)
        proj = p - h[..., None] * n
        inside = ok
        for u, v in ((a, b), (b, c), (c, a)):
            inside = inside & (np.einsum("pfi,fi->pf", np.cross(v - u, proj - u), n) >= 0)
        d_plane = h * h * nn
        d_edge = np.minimum(
            np.minimum(_segment_dist2(p, a, b), _segment_dist2(p, b, c)), _segment_dist2(p, c, a)
        )
        out[start : start + chunk] = np.sqrt(np.where(inside, d_plane, d_edge).min(axis=1))
    return out


# --------------------------------------------------------------------------------- builders


def loft(
    rings: np.ndarray,
    start_apex: np.ndarray | None = None,
    end_apex: np.ndarray | None = None,
) -> TriMesh:
    """Closed mesh through a sequence of rings with the same number of points.

    Ring ``k`` point ``j`` is joined to ring ``k + 1`` point ``j`` by quads. Each end is closed
    by a fan to ``start_apex`` / ``end_apex`` when given (e.g. the poles of a sphere), else to
    the ring's centroid (a flat cap for a planar, star-shaped ring). The winding is chosen so the
    result is outward oriented.

    Parameters
    ----------
    rings : np.ndarray
        (K, N, 3) ring points [m], K >= 2 (or K >= 1 with both apexes), N >= 3.
    start_apex, end_apex : np.ndarray, optional
        (3,) cap points for the first / last ring [m].

    Returns
    -------
    TriMesh
        A closed mesh with K * N + 2 vertices and 2 N K faces.
    """
    rings = np.asarray(rings, dtype=np.float64)
    k, n = rings.shape[:2]
    if (
        n < 3
        or rings.shape[2] != 3
        or k < 1
        or (k < 2 and (start_apex is None or end_apex is None))
    ):
        raise ValueError(f"loft needs (K >= 2, N >= 3, 3) rings, got shape {rings.shape}")
    a0 = rings[0].mean(axis=0) if start_apex is None else np.asarray(start_apex, dtype=float)
    a1 = rings[-1].mean(axis=0) if end_apex is None else np.asarray(end_apex, dtype=float)
    verts = np.vstack([rings.reshape(-1, 3), a0, a1])
    idx = np.arange(k * n).reshape(k, n)
    nxt = np.roll(idx, -1, axis=1)
    q00, q01, q10, q11 = idx[:-1], nxt[:-1], idx[1:], nxt[1:]
    sides = np.concatenate(
        [np.stack([q00, q01, q11], -1).reshape(-1, 3), np.stack([q00, q11, q10], -1).reshape(-1, 3)]
    )
    s0, s1 = k * n, k * n + 1
    cap0 = np.stack([np.full(n, s0), nxt[0], idx[0]], -1)
    cap1 = np.stack([np.full(n, s1), idx[-1], nxt[-1]], -1)
    faces = np.concatenate([sides, cap0, cap1])
    mesh = _mesh(verts, faces)
    t = mesh.vertices[mesh.faces] - verts.mean(axis=0)
    if np.einsum("ij,ij->", t[:, 0], np.cross(t[:, 1], t[:, 2])) < 0:
        mesh = _mesh(verts, faces[:, ::-1])
    return mesh


def _circle(radius: float, n: int) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return np.stack([radius * np.cos(a), radius * np.sin(a)], -1)


def cylinder(radius: float, length: float, segments: int = 32) -> TriMesh:
    """Closed cylinder along z, centred at the origin (URDF convention).

    Parameters
    ----------
    radius : float
        Radius of the circumscribed polygon [m].
    length : float
        Length along z [m].
    segments : int
        Number of sides.
    """
    c = _circle(radius, segments)
    rings = [np.column_stack([c, np.full(segments, z)]) for z in (-length / 2, length / 2)]
    return loft(np.array(rings))


def box(size: Sequence[float] | np.ndarray) -> TriMesh:
    """Closed axis-aligned box centred at the origin.

    Parameters
    ----------
    size : sequence of 3 floats
        Full side lengths along x, y, z [m] (URDF convention).
    """
    sx, sy, sz = (0.5 * float(s) for s in size)
    corners = np.array([[-sx, -sy], [sx, -sy], [sx, sy], [-sx, sy]])
    rings = [np.column_stack([corners, np.full(4, z)]) for z in (-sz, sz)]
    return loft(np.array(rings))


def sphere(radius: float, segments: int = 32, rings: int = 16) -> TriMesh:
    """Closed UV sphere centred at the origin.

    Parameters
    ----------
    radius : float
        Radius at the vertices [m] (the polyhedron lies slightly inside the true sphere).
    segments : int
        Points per latitude ring.
    rings : int
        Number of latitude bands between the poles (>= 2).
    """
    polar = np.linspace(0.0, np.pi, rings + 1)[1:-1]
    c = _circle(1.0, segments)
    pts = [
        np.column_stack([radius * np.sin(p) * c, np.full(segments, -radius * np.cos(p))])
        for p in polar
    ]
    return loft(np.array(pts), np.array([0, 0, -radius]), np.array([0, 0, radius]))


def capsule(radius: float, length: float, segments: int = 32, cap_rings: int = 8) -> TriMesh:
    """Closed capsule along z centred at the origin: a cylinder with hemispherical ends.

    Parameters
    ----------
    radius : float
        Radius of cylinder and hemispheres [m].
    length : float
        Distance between the hemisphere centres [m] (total length ``length + 2 radius``).
    segments : int
        Points per ring.
    cap_rings : int
        Latitude bands per hemisphere.
    """
    c = _circle(1.0, segments)
    polar = np.linspace(0.0, 0.5 * np.pi, cap_rings + 1)[1:]
    pts = []
    for sign, angles in ((-1.0, polar), (1.0, polar[::-1])):
        for p in angles:
            z = sign * (0.5 * length + radius * np.cos(p))
            pts.append(np.column_stack([radius * np.sin(p) * c, np.full(segments, z)]))
    half = 0.5 * length + radius
    return loft(np.array(pts), np.array([0, 0, -half]), np.array([0, 0, half]))


def section_rings(
    inside: Callable[[np.ndarray], np.ndarray],
    z_levels: Sequence[float] | np.ndarray,
    n_angles: int = 36,
    r_max: float = 0.2,
    step: float = 1e-3,
    center: Callable[[float], Sequence[float]] | None = None,
) -> np.ndarray:
    """Trace horizontal (constant z) sections of a solid given by an inside test.

    Each section is traced radially from a centre: along each of ``n_angles`` rays the outermost
    boundary crossing is found by marching with ``step`` and bisecting. A section that is not
    star-shaped about its centre is replaced by its radial envelope.

    Parameters
    ----------
    inside : callable
        ``inside(points)`` maps (M, 3) points [m] to (M,) values, negative inside the solid
        (e.g. a signed distance; only the sign is used).
    z_levels : sequence of float
        Section heights [m].
    n_angles : int
        Points per section; point ``j`` lies at angle ``2 pi j / n_angles`` about the centre.
    r_max : float
        Largest distance from a centre to the boundary, and half-width of the search grid [m].
    step : float
        Radial marching step [m]; features thinner than this can be missed.
    center : callable, optional
        ``center(z)`` gives the (x, y) ray origin [m], which must be inside the section; by
        default the centroid of the section (sampled on a 241 x 241 grid) is used.

    Returns
    -------
    np.ndarray
        (K, N, 3) section points [m], ready for :func:`loft`.

    Raises
    ------
    ValueError
        If a section is empty or its centre is not inside it.
    """
    z_levels = np.asarray(z_levels, dtype=np.float64)
    g = np.linspace(-r_max, r_max, 241)
    gx, gy = (a.ravel() for a in np.meshgrid(g, g))
    ang = np.linspace(0.0, 2.0 * np.pi, n_angles, endpoint=False)
    u = np.stack([np.cos(ang), np.sin(ang)], -1)  # (N, 2)
    t = np.arange(0.0, r_max + step, step)  # (S,)
    rings = []
    for z in z_levels:
        if center is None:
            m = inside(np.column_stack([gx, gy, np.full(gx.shape, z)])) < 0
            if not m.any():
                raise ValueError(f"empty section at z = {z:.6g} m (grid step {g[1] - g[0]:.3g} m)")
            c = np.array([gx[m].mean(), gy[m].mean()])
        else:
            c = np.asarray(center(float(z)), dtype=np.float64)
        xy = c + t[None, :, None] * u[:, None, :]  # (N, S, 2)
        q = np.concatenate([xy, np.full(xy.shape[:2] + (1,), z)], -1).reshape(-1, 3)
        ins = (inside(q) < 0).reshape(n_angles, len(t))
        if not ins[:, 0].all():
            raise ValueError(f"section at z = {z:.6g} m does not contain its centre {c}")
        last = len(t) - 1 - np.argmax(ins[:, ::-1], axis=1)  # outermost inside sample per ray
        lo, hi = t[last], np.minimum(t[last] + step, r_max)
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            ok = inside(np.column_stack([c + mid[:, None] * u, np.full(n_angles, z)])) < 0
            lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
        r = 0.5 * (lo + hi)
        rings.append(np.column_stack([c + r[:, None] * u, np.full(n_angles, z)]))
    return np.array(rings)


def loft_implicit(
    inside: Callable[[np.ndarray], np.ndarray],
    z_levels: Sequence[float] | np.ndarray,
    n_angles: int = 36,
    r_max: float = 0.2,
    step: float = 1e-3,
) -> TriMesh:
    """Mesh a solid given by an inside test as a loft of its horizontal sections.

    See :func:`section_rings` for how sections are traced (about their centroids). The first
    and last section get flat caps, so put the end levels just inside the solid's z extent, and
    put levels just either side of steps in the profile to keep them sharp. The solid must be
    connected along z.

    Parameters
    ----------
    inside : callable
        ``inside(points)``: (M, 3) points [m] -> (M,) values, negative inside.
    z_levels : sequence of float
        Strictly increasing section heights [m].
    n_angles : int
        Points per section.
    r_max : float
        Largest centre-to-boundary distance [m].
    step : float
        Radial marching step [m].

    Returns
    -------
    TriMesh
        Closed, outward-oriented mesh with ``len(z_levels) * n_angles + 2`` vertices.
    """
    z_levels = np.asarray(z_levels, dtype=np.float64)
    if z_levels.ndim != 1 or len(z_levels) < 2 or np.any(np.diff(z_levels) <= 0):
        raise ValueError("z_levels must be at least two strictly increasing heights")
    return loft(section_rings(inside, z_levels, n_angles, r_max, step))
