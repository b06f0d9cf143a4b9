"""VirtualRenderer: the robot's own depth image, seen by the camera at configuration q (eq. 8).

The link meshes of the robot's description (any URDF's, see
:attr:`coexist.robot.description.RobotDescription.geometry`) are enlarged along their vertex
normals by a per-link padding (the paper's ~3 cm) and z-buffered with coexist's own rasteriser
(:mod:`coexist.depth.backends`) into a padded depth image ``d_v`` and a link-id image; the
unpadded meshes give the robot's real surface depth, used to label pixels and to put a contact
point on the real surface (:meth:`VirtualRenderer.surface_point`).

Meshes may be simplified for speed by vertex clustering (``cell`` [m]); the padded shell is
built on the full mesh first, so its normals are those of the real surface.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from coexist._optional import optional_module
from coexist.depth.backends import Backend, get_backend
from coexist.depth.camera import Camera
from coexist.errors import InputError, UnknownNameError
from coexist.robot.description import LinkGeometry, RobotDescription
from coexist.robot.mesh import TriMesh, offset_along_normals
from coexist.robot.model import RobotModel

#: Default padding of every link [m] (the paper enlarges the CAD model by about 3 cm).
DEFAULT_PADDING = 0.03


@dataclass(frozen=True, eq=False)
class VirtualImage:
    """The virtual robot seen by one camera at one configuration.

    Attributes:
        depth: (H, W) float32 depth of the padded robot [m], +inf where there is no robot (so
            that the filter rule ``d_r < d_v`` holds off the robot).
        link_id: (H, W) int16 index into ``link_names`` of the padded link seen, -1 none.
        surface: (H, W) float32 depth of the unpadded (real) surface [m], +inf none; None when
            not rendered.
        surface_id: (H, W) int16 link index of the unpadded surface, -1 none; None likewise.
        camera: the camera.
        q: (n,) configuration rendered [rad].
        link_names: names of the link indices.
        seconds: time spent rendering [s].
        box: ``(y0, y1, x0, x1)`` rows and columns (inclusive) bounding every padded robot
            pixel (``y0 > y1``: none) when the backend reports it; None: unknown.
        clipped: True when only the pixels near given obstacles were drawn (see
            :meth:`VirtualRenderer.render`): the padded image is then not the whole robot.
        link_poses: (L, 4, 4) world poses of the links of ``link_names`` at ``q`` [m], as
            rendered; None: not kept.
    """

    depth: np.ndarray  # (H, W) float32 [m]
    link_id: np.ndarray  # (H, W) int16
    surface: np.ndarray | None  # (H, W) float32 [m]
    surface_id: np.ndarray | None  # (H, W) int16
    camera: Camera
    q: np.ndarray  # (n,)
    link_names: tuple[str, ...]
    seconds: float = 0.0
    box: tuple[int, int, int, int] | None = None
    clipped: bool = False
    link_poses: np.ndarray | None = None  # (L, 4, 4) [m]

    @property
    def mask(self) -> np.ndarray:
        """(H, W) bool: pixels covered by the padded robot."""
        return self.link_id >= 0

    def link_pose(self, link: str) -> np.ndarray | None:
        """(4, 4) world pose of ``link`` at ``q`` as rendered [m]; None when not kept."""
        if self.link_poses is None:
            return None
        try:
            return self.link_poses[self.link_names.index(link)]
        except ValueError:
            raise UnknownNameError("rendered link", link, self.link_names) from None


def simplify(mesh: TriMesh, cell: float) -> TriMesh:
    """Vertex-clustering simplification: vertices in one ``cell`` [m] grid cell merge.

    The result is a mesh whose vertices are the mean of each cell's vertices; faces that
    collapse are dropped. Surface error is at most about ``cell`` (half a cell typically).
    """
    if cell <= 0:
        return mesh
    v = mesh.vertices
    key = np.floor((v - v.min(axis=0)) / cell).astype(np.int64)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    nv = len(counts)
    centre = np.zeros((nv, 3))
    np.add.at(centre, inverse, v)
    centre /= counts[:, None]
    f = inverse[mesh.faces]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    f = f[keep]
    # drop duplicates (same corner set and orientation)
    rot = np.argmin(f, axis=1)
    canon = np.stack([np.roll(row, -r) for row, r in zip(f, rot, strict=True)]) if len(f) else f
    _, first = np.unique(canon, axis=0, return_index=True)
    f = f[np.sort(first)]
    used = np.unique(f)
    remap = np.full(nv, -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return TriMesh(centre[used], remap[f].astype(np.int32))


def closest_points_on_triangles(p: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """(F, 3) closest point to ``p`` (3,) [m] on each triangle of ``tris`` (F, 3, 3).

    Ericson, Real-Time Collision Detection, 5.1.5 (Voronoi regions of the triangle).
    """
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    ab, ac = b - a, c - a
    ap, bp, cp = p - a, p - b, p - c

    def dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.einsum("ij,ij->i", x, y)

    d1, d2 = dot(ab, ap), dot(ac, ap)
    d3, d4 = dot(ab, bp), dot(ac, bp)
    d5, d6 = dot(ab, cp), dot(ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        den = va + vb + vc
        v = np.where(den != 0, vb / den, 0.0)
        w = np.where(den != 0, vc / den, 0.0)
        out = a + ab * v[:, None] + ac * w[:, None]  # inside the face
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        m = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
        out = np.where(m[:, None], b + (c - b) * np.nan_to_num(t_bc)[:, None], out)
        t_ac = d2 / (d2 - d6)
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        out = np.where(m[:, None], a + ac * np.nan_to_num(t_ac)[:, None], out)
        t_ab = d1 / (d1 - d3)
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        out = np.where(m[:, None], a + ab * np.nan_to_num(t_ab)[:, None], out)
    out = np.where(((d6 >= 0) & (d5 <= d6))[:, None], c, out)
    out = np.where(((d3 >= 0) & (d4 <= d3))[:, None], b, out)
    out = np.where(((d1 <= 0) & (d2 <= 0))[:, None], a, out)
    return out


def _fast_kernels():  # type: ignore[no-untyped-def]
    """The numba kernel module when numba is installed (for the point queries), else None."""
    return optional_module("coexist.depth._numba_kernels")


class _MeshSet:
    """Meshes packed for the kernels: vertices per transform index, faces with ids."""

    def __init__(self, pieces: Sequence[tuple[int, TriMesh]]) -> None:
        verts, vtf, faces, fid = [], [], [], []
        base = 0
        for k, m in pieces:
            verts.append(m.vertices)
            vtf.append(np.full(len(m.vertices), k, dtype=np.int64))
            faces.append(m.faces.astype(np.int64) + base)
            fid.append(np.full(len(m.faces), k, dtype=np.int16))
            base += len(m.vertices)
        self.verts = np.ascontiguousarray(np.concatenate(verts), dtype=np.float64)
        self.vtf = np.concatenate(vtf)
        self.faces = np.ascontiguousarray(np.concatenate(faces))
        self.fid = np.concatenate(fid)

    @property
    def n_faces(self) -> int:
        return len(self.faces)


def _raster_args(camera: Camera, znear: float, cull: bool) -> tuple:
    """The backends' render arguments after the meshes: ``fx, fy, cx, cy, height, width,
    znear, cull``."""
    if not isinstance(camera, Camera):
        raise InputError(f"camera must be a coexist Camera, got {type(camera).__name__}")
    k = camera.intrinsics
    return (k.fx, k.fy, k.cx, k.cy, k.height, k.width, znear, cull)


def render_meshes(
    meshes: Sequence[TriMesh],
    poses: Sequence[np.ndarray] | np.ndarray,
    camera: Camera,
    backend: str | Backend | None = None,
    znear: float = 0.05,
    cull: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Z-buffer arbitrary meshes placed at world ``poses`` (4, 4) [m] (analytic scenes, tests).

    ``cull`` skips faces seen from behind (right for closed, outward-wound meshes; pass False
    for open ones, e.g. a single plane seen from either side).

    Returns:
        (H, W) float32 depth [m] (+inf: nothing) and (H, W) int16 index of the mesh seen (-1).
    """
    if len(meshes) != len(poses):
        raise InputError(f"{len(meshes)} meshes but {len(poses)} poses")
    be = get_backend(backend)
    ms = _MeshSet(list(enumerate(meshes)))
    Tcw = camera.world_to_camera
    tfs = np.ascontiguousarray(np.stack([(Tcw @ np.asarray(T, float))[:3] for T in poses]))
    return be.render(ms.verts, ms.vtf, tfs, ms.faces, ms.fid, *_raster_args(camera, znear, cull))


class VirtualRenderer:
    """Renders the robot, padded and unpadded, from a camera at a configuration.

    Args:
        robot: the robot model (its base pose places the robot in the world) or a description.
        padding: enlargement along the surface normals [m], one value or per link name
            (links not named get :data:`DEFAULT_PADDING`).
        backend: kernel backend name (``"numpy"``, ``"numba"``, ``"cuda"``; None: default).
        cell: vertex-clustering cell of the rendered meshes [m] (0: keep the full meshes);
            :meth:`surface_point` always uses the full unpadded meshes.
        geometry: link surfaces to use instead of the description's (e.g. other CAD meshes).
        znear: faces with a vertex nearer than this to the camera are skipped [m].
        cull: skip faces seen from behind (halves the work; right for closed meshes wound
            outward, as coexist's meshes are; pass False for open or inconsistently wound ones).
    """

    def __init__(
        self,
        robot: RobotModel | RobotDescription,
        padding: float | Mapping[str, float] = DEFAULT_PADDING,
        backend: str | Backend | None = None,
        cell: float = 0.0,
        geometry: Sequence[LinkGeometry] | None = None,
        znear: float = 0.05,
        cull: bool = True,
    ) -> None:
        self.robot = robot if isinstance(robot, RobotModel) else RobotModel(robot)
        self.backend = get_backend(backend)
        geometry = tuple(self.robot.description.geometry if geometry is None else geometry)
        model_links = self.robot.link_names
        names = [ln for ln in model_links if any(g.link == ln for g in geometry)]
        if not names:
            have = sorted({g.link for g in geometry})
            raise InputError(
                f"{self.robot.name}: none of the geometry's links ({have}) is a link of the "
                f"model ({', '.join(model_links)})"
            )
        self.link_names: tuple[str, ...] = tuple(names)
        self.link_index = {n: i for i, n in enumerate(self.link_names)}
        pad = dict(padding) if isinstance(padding, Mapping) else {}
        for ln in pad:
            if ln not in model_links:
                raise UnknownNameError("link", ln, model_links)
        default = DEFAULT_PADDING if isinstance(padding, Mapping) else float(padding)
        self.padding = {n: float(pad.get(n, default)) for n in self.link_names}
        bad = {n: p for n, p in self.padding.items() if not 0 <= p < float("inf")}
        if bad:  # a negative padding shrinks the link (its pixels read as obstacles), NaN
            # removes it from the image: both silently wrong contacts
            raise InputError(f"padding must be a finite length >= 0 [m], got {bad}")
        self.znear = float(znear)
        self.cull = bool(cull)
        self.cell = float(cell)
        self._geometry = geometry
        padded, surface = [], []
        self._surface_tris: dict[str, np.ndarray] = {}
        for g in geometry:
            if g.link not in self.link_index:
                continue  # e.g. a link the model reduced away (the Panda's hand)
            k = self.link_index[g.link]
            m = g.mesh.transformed(g.placement)  # in the link frame
            p = self.padding[g.link]
            padded.append((k, simplify(offset_along_normals(m, p) if p else m, cell)))
            surface.append((k, simplify(m, cell)))
            tris = m.vertices[m.faces]
            old = self._surface_tris.get(g.link)
            self._surface_tris[g.link] = tris if old is None else np.concatenate([old, tris])
        # bounding spheres of the faces, to visit few of them per surface_point query
        self._surface_tris = {n: np.ascontiguousarray(t) for n, t in self._surface_tris.items()}
        self._tri_centre = {n: t.mean(axis=1) for n, t in self._surface_tris.items()}
        self._tri_radius = {
            n: np.linalg.norm(t - self._tri_centre[n][:, None], axis=2).max(axis=1)
            for n, t in self._surface_tris.items()
        }
        self._padded = _MeshSet(padded)
        self._surface = _MeshSet(surface)

    def with_padding(self, padding: float | Mapping[str, float]) -> VirtualRenderer:
        """A renderer of the same robot, geometry, backend, cell and culling with another
        ``padding`` [m]."""
        return VirtualRenderer(
            self.robot, padding, self.backend, self.cell, self._geometry, self.znear, self.cull
        )

    @property
    def n_faces(self) -> tuple[int, int]:
        """Faces drawn per image: (padded, unpadded)."""
        return self._padded.n_faces, self._surface.n_faces

    def _transforms(self, q: np.ndarray, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
        poses = self.robot.link_poses(q, self.link_names)  # (L, 4, 4) world
        tfs = np.ascontiguousarray((camera.world_to_camera @ poses)[:, :3])
        return poses, tfs

    def render(
        self,
        q: np.ndarray,
        camera: Camera,
        surface: bool = True,
        near: tuple[tuple[int, int, int, int], float] | None = None,
    ) -> VirtualImage:
        """The virtual images at ``q`` [rad] seen by ``camera`` (``surface``: also unpadded).

        ``near``: ``(box, rho)``, an obstacle box ``(y0, y1, x0, x1)`` [px] and a surveillance
        half-side [m]: the padded image may then hold only the pixels whose surveillance window
        reaches the box (the numba backend draws no others; ``VirtualImage.clipped``), which is
        all the depth-space distances to those obstacles need."""
        t0 = time.perf_counter()
        q = self.robot.check_q(q)
        args = _raster_args(camera, self.znear, self.cull)
        poses, tfs = self._transforms(q, camera)
        p = self._padded
        found: list[tuple[int, int, int, int]] = []
        extra: dict = {}
        if self.backend.name == "numba":
            extra = {"found": found, "near": near}
        depth, ids = self.backend.render(p.verts, p.vtf, tfs, p.faces, p.fid, *args, **extra)
        sd = sid = None
        if surface:
            s = self._surface
            sd, sid = self.backend.render(s.verts, s.vtf, tfs, s.faces, s.fid, *args)
        return VirtualImage(
            depth,
            ids,
            sd,
            sid,
            camera,
            q.copy(),
            self.link_names,
            time.perf_counter() - t0,
            found[0] if found else None,
            near is not None and self.backend.name == "numba",
            poses,
        )

    def render_many(self, qs: Sequence[np.ndarray], camera: Camera) -> list[VirtualImage]:
        """The padded robot at each configuration of ``qs`` [rad] seen by ``camera`` (no
        unpadded surface), each image the one :meth:`render` gives; in one call where the
        backend renders several images at once (numba: one thread per image). Each image's
        ``seconds`` is its share of the time spent."""
        t0 = time.perf_counter()
        args = _raster_args(camera, self.znear, self.cull)
        many = self.backend.render_many
        if many is None or len(qs) < 2:
            return [self.render(q, camera, surface=False) for q in qs]
        checked = [self.robot.check_q(q) for q in qs]
        both = [self._transforms(q, camera) for q in checked]
        tfs = np.stack([tf for _, tf in both])
        p = self._padded
        found: list[tuple[int, int, int, int]] = []
        depth, ids = many(p.verts, p.vtf, tfs, p.faces, p.fid, *args, found=found)
        share = (time.perf_counter() - t0) / len(checked)
        return [
            VirtualImage(
                depth[i],
                ids[i],
                None,
                None,
                camera,
                q.copy(),
                self.link_names,
                share,
                found[i],
                link_poses=both[i][0],
            )
            for i, q in enumerate(checked)
        ]

    def surface_triangles(self, link: str) -> np.ndarray:
        """(F, 3, 3) the triangles of ``link``'s real (unpadded, full-resolution) surface, all
        its meshes, in the link frame [m] (read-only)."""
        if link not in self._surface_tris:
            raise UnknownNameError("link", link, self.link_names)  # (with geometry)
        view = self._surface_tris[link].view()
        view.flags.writeable = False
        return view

    def surface_point(
        self, q: np.ndarray, link: str, point: np.ndarray, pose: np.ndarray | None = None
    ) -> np.ndarray:
        """(3,) the point of ``link``'s real (unpadded, full-resolution) surface nearest to the
        world ``point`` [m] at configuration ``q`` [rad]; ``pose``: the link's (4, 4) world
        pose at ``q`` when the caller has it (:meth:`VirtualImage.link_pose`), else computed."""
        if link not in self._surface_tris:
            raise UnknownNameError("link", link, self.link_names)  # (with geometry)
        T = self.robot.link_pose(q, link) if pose is None else pose
        local = T[:3, :3].T @ (np.asarray(point, float) - T[:3, 3])
        fast = _fast_kernels()
        if fast is not None:  # the same search and arithmetic, compiled
            best = fast.closest_on_mesh(
                np.ascontiguousarray(local),
                self._surface_tris[link],
                self._tri_centre[link],
                self._tri_radius[link],
            )
        else:
            best = self._closest_local(link, local)
        return T[:3, :3] @ best + T[:3, 3]

    def _closest_local(self, link: str, local: np.ndarray) -> np.ndarray:
        """The NumPy reference of the nearest surface point, in the link frame."""
        tris = self._surface_tris[link]
        # a face can hold the nearest point only if its bounding sphere comes closer than the
        # nearest face centre (an upper bound on the distance)
        dc = np.linalg.norm(self._tri_centre[link] - local, axis=1)
        near = dc - self._tri_radius[link] <= dc.min()
        cand = closest_points_on_triangles(local, tris[near])
        return cand[np.argmin(np.einsum("ij,ij->i", cand - local, cand - local))]
