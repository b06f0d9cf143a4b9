"""ContactLocalizer: where on the robot a contact is, from depth frames (SPEC section 3).

Pipeline per camera: virtual render of the padded robot at the frame's configuration ->
robot filter (``d_f``, labels) -> virtual render at the current configuration -> depth-space
distances -> contact candidates. The visible robot point at minimum distance is the contact
point; it is back-projected to the world (eq. 9), moved onto the link's real (unpadded) surface
(the nearest surface point of that link's mesh), and given its contact Jacobian (eq. 10).

Multi-rate use (the paper's 30 Hz camera, ~170 Hz localisation): :meth:`ContactLocalizer.filter`
a new frame once, at the configuration the robot had when it was taken (from a
:class:`~coexist.depth.sync.JointHistory`), then :meth:`ContactLocalizer.update` with the current
configuration as often as needed: it re-renders the robot and measures against the last
filtered frame of every camera. :meth:`ContactLocalizer.localize` does both in one call.

Several contacts (Remark 1): every connected region of a link's pixels closer than ``d_th`` to
an obstacle gives one point (its nearest pixel). Candidates of different links tied at the
nearest distance (the obstacle inside both links' padding) are told apart with a finer padding
(``tie_padding``). Several cameras (Remark 3): the candidates of
all cameras are fused: points on the same link within ``fuse_radius`` of each other are one
contact, the one of smallest distance kept (the others in its ``fused``).

"No contact point" is a result, not an error: :class:`Localization` with ``points == ()``,
``min_distance == inf`` and ``status`` saying why (no obstacle near the candidate links, no
valid depth data, no frame filtered yet).
"""

from __future__ import annotations

import time
import types
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from coexist._optional import optional_module
from coexist._vec import norm
from coexist.depth._numpy_kernels import window_half_size
from coexist.depth.backends import Backend, get_backend
from coexist.depth.camera import Camera
from coexist.depth.distances import DEFAULT_RHO, DistanceImage, depth_distances
from coexist.depth.filter import FilteredFrame, RobotFilter
from coexist.depth.frame import DepthFrame
from coexist.depth.sync import JointHistory
from coexist.depth.virtual import DEFAULT_PADDING, VirtualImage, VirtualRenderer
from coexist.errors import InputError, UnknownNameError
from coexist.robot.description import RobotDescription
from coexist.robot.model import RobotModel

#: Default padding of the tie-break of candidates tied at the nearest distance [m].
DEFAULT_TIE_PADDING = 0.01


@dataclass(frozen=True, eq=False)
class ContactPoint:
    """One contact candidate.

    Attributes:
        link: the robot link it is on.
        position: (3,) world position on the link's real surface [m]: the surface point nearest
            to the obstacle point (see ``obstacle_position``).
        distance: the paper's depth-space distance ``d(O, P)`` from the padded robot pixel to
            the nearest obstacle pixel [m] (0 once the obstacle is inside the padding).
        surface_distance: distance from the obstacle point to the link's real surface [m]
            (the padding taken out; about 0 at a contact, up to sensor noise).
        direct_distance: the patch's depth-space distance without the occlusion rule [m]: the
            smallest distance from a padded robot pixel of the patch to its obstacle pixel at
            the obstacle's measured depth. It ranks candidates of equal ``distance``: an
            obstacle in front of the robot gives 0 to every pixel it hides, but it is near the
            padded pixels at their own depth only beside the link it touches.
        pixel: (u, v) robot pixel it came from [px].
        camera: name of the camera that saw it.
        obstacle_position: (3,) world position of the nearest obstacle pixel, at the depth the
            occlusion rule gives it [m].
        robot_position: (3,) the padded-surface point of the pixel, back-projected [m] (eq. 9).
        jacobian: (3, n) contact Jacobian ``J_c`` at ``position`` (eq. 10) [m/rad].
        fused: the candidates of the same link within ``fuse_radius`` that were fused into
            this one (another camera's view of the same contact, Remark 3, or another region
            of this camera's): where else the cameras saw the obstacle reach the link.
    """

    link: str
    position: np.ndarray  # (3,) [m]
    distance: float
    surface_distance: float
    direct_distance: float
    pixel: tuple[int, int]
    camera: str
    obstacle_position: np.ndarray  # (3,) [m]
    robot_position: np.ndarray  # (3,) [m]
    jacobian: np.ndarray  # (3, n)
    fused: tuple[ContactPoint, ...] = ()


class StageTimings(NamedTuple):
    """Wall time of each stage of one localisation [s] (summed over cameras)."""

    render: float  # virtual renders (filter-time and current configuration)
    filter: float  # robot filter
    distances: float  # depth-space distances
    contact: float  # candidates, back-projection, surface point, Jacobian, fusion
    total: float


@dataclass(frozen=True, eq=False)
class Localization:
    """Result of one localisation.

    Attributes:
        points: contact candidates sorted by distance (nearest first); () when none.
        min_distance: smallest depth-space distance ``d(O, P)`` seen, to the padded robot [m];
            inf when none.
        timings: per-stage wall time [s].
        q: (n,) configuration the distances are measured at [rad].
        frame_times: time of the frame used per camera [s].
        status: ``"ok"``, or why there is no point: ``"no obstacle near the candidate
            links"``, ``"no valid depth data"``, ``"no filtered frame"``.
        distances: the per-camera distance images (for plots and diagnostics).
    """

    points: tuple[ContactPoint, ...]
    min_distance: float
    timings: StageTimings
    q: np.ndarray
    frame_times: dict[str, float]
    status: str = "ok"
    distances: tuple[DistanceImage, ...] = ()

    @property
    def surface_distance(self) -> float:
        """Distance of the nearest candidate's obstacle point to the real surface [m] (inf)."""
        return self.points[0].surface_distance if self.points else float("inf")

    @property
    def contact(self) -> ContactPoint | None:
        """The nearest candidate (the paper's contact point), None when there is none."""
        return self.points[0] if self.points else None


class ContactLocalizer:
    """Contact point localisation in depth space, for one robot and one or more cameras.

    Args:
        robot: the robot model (its base pose must be the robot's in the camera's world).
        candidate_links: links that may be reported (default: the description's
            ``contact_links``; the paper leaves out links 1-2). Filtering always removes
            the whole robot.
        padding: enlargement of the link meshes [m], one value or per link.
        rho: half-side of the surveillance cube [m] (the paper: 0.10).
        d_th: distance under which a region is a contact point of its own [m] (Remark 1).
        fuse_radius: points of one link nearer than this (across cameras) are one [m].
        backend: kernel backend (``"numpy"``, ``"numba"``, ``"cuda"``; None: default).
        robot_filter: the filter (default: ``RobotFilter(backend)``), e.g. with backgrounds.
        history: joint history used to find the configuration at a frame's time.
        cell: mesh simplification cell of the padded meshes [m] (see VirtualRenderer); the
            default 2 cm, a third of the default padding, halves the faces drawn at no cost
            in accuracy (measured on 300 hands against 1 cm) and keeps no robot pixel of the
            real CAD meshes as an obstacle.
        renderer: a prepared VirtualRenderer (overrides padding, cell, backend of the render).
        label_surface: also render the unpadded robot when filtering, so the label image
            tells robot from shadow by the real surface (else by ``RobotFilter.rim_tol``
            behind the padded one; ``d_f`` is the same either way). Off by default: it costs a
            third render per frame.
        tie_tol: robot pixels connected to the nearest one whose distance is within this of
            its are one contact patch, averaged into one point [m] (Remark 2).
        direct_tol: of a patch's pixels, only those whose obstacle, at its measured depth, is
            within this of the patch's nearest (``direct_distance``) make its point [m]. An
            obstacle in front of a link is at distance 0 from every pixel it hides (the
            occlusion rule), but it touches where its visible surface comes nearest; without
            this the point is the middle of the hidden area. 10 cm: on seven draws of 100
            hands against MuJoCo's contacts the p95 error went from 3.4-4.7 to 2.6-3.6 cm,
            medians alike (5 cm: 2.3-3.6 cm, but boxes pressed flat on a link 0.9 cm worse
            in median, 10 cm: 0.1 cm; ``tests/depth/test_localizer.py``).
        tie_padding: padding of the tie-break [m] (None: none, the ranking by ``direct_tol``
            alone). Where candidates of two or more links tie at the nearest distance (within
            ``tie_tol``: an obstacle inside the padding of both, e.g. a hand beside a joint),
            the frame is filtered again with the robot padded by this much and the distances
            to those links measured again: the link nearer by more than 1 mm comes first.
            The padding that removes the robot reliably also removes the part of the
            obstacle nearest to the surface, which is what tells the touched link from its
            neighbour. 1 cm: on 600 hands (``tests/depth``) the link right 94.3 -> 96.7 %,
            on 300 boxes 82 -> 86 %; KUKA's CAD meshes of the LWR4+ behind our meshes padded
            by 1 cm leave no pixel as obstacle (5 mm: 2.6 % in median), and with the camera's
            pose off by 5 mm and 0.2 degrees (1 cm, 0.5 degrees; 2 cm, 0.8 degrees) 300 hands
            were right in 96.0 % against 95.0 % without it (93.7 / 93.0; 74.3 / 73.7). Only
            a window round the tied candidates is filtered again (the raw frame is kept in
            ``FilteredFrame.source``).
        update_threads: CPU threads the numba kernels of :meth:`update` may use (None: numba's
            setting). The multi-rate step is small work run next to a control loop and a
            vision thread: one thread (the default) is faster there than a thread team.
    """

    def __init__(
        self,
        robot: RobotModel | RobotDescription,
        candidate_links: Sequence[str] | None = None,
        padding: float | dict[str, float] = DEFAULT_PADDING,
        rho: float = DEFAULT_RHO,
        d_th: float = 0.02,
        fuse_radius: float = 0.05,
        backend: str | Backend | None = None,
        robot_filter: RobotFilter | None = None,
        history: JointHistory | None = None,
        cell: float = 0.02,
        renderer: VirtualRenderer | None = None,
        tie_tol: float = 0.005,
        direct_tol: float = 0.1,
        label_surface: bool = False,
        tie_padding: float | None = DEFAULT_TIE_PADDING,
        update_threads: int | None = 1,
    ) -> None:
        self.backend = get_backend(backend)
        self.renderer = renderer or VirtualRenderer(
            robot, padding=padding, backend=self.backend, cell=cell
        )
        self.robot = self.renderer.robot
        if not rho > 0:
            raise InputError(f"rho must be a positive length [m], got {rho}")
        self.rho = float(rho)
        self.d_th = float(d_th)
        self.fuse_radius = float(fuse_radius)
        if not 0 <= tie_tol < float("inf"):  # an infinite one would take in pixels that
            # have no obstacle in their window (no nearest pixel to back-project)
            raise InputError(f"tie_tol must be a finite length >= 0 [m], got {tie_tol}")
        self.tie_tol = float(tie_tol)
        if not direct_tol >= 0:
            raise InputError(f"direct_tol must be a length >= 0 [m], got {direct_tol}")
        self.direct_tol = float(direct_tol)
        self.label_surface = bool(label_surface)
        self._tie_radius_px = 40
        if tie_padding is not None and not 0 <= tie_padding < float("inf"):
            raise InputError(
                f"tie_padding must be a finite length >= 0 [m] or None, got {tie_padding}"
            )
        self.tie_padding = None if tie_padding is None else float(tie_padding)
        self._fine = None if tie_padding is None else self.renderer.with_padding(tie_padding)
        self.filter_ = robot_filter or RobotFilter(self.backend)
        self.history = history
        links = self.renderer.link_names
        if candidate_links is None:
            cl = self.robot.description.contact_links
            candidate_links = tuple(cl) if cl is not None else links
        for name in candidate_links:
            if name not in links:
                raise UnknownNameError("candidate link", name, links)  # links with geometry
        self.candidate_links = tuple(candidate_links)
        self.candidate = np.array([n in self.candidate_links for n in links], dtype=np.bool_)
        self._filtered: dict[str, FilteredFrame] = {}
        self.update_threads = None if update_threads is None else max(1, int(update_threads))

    # ----------------------------------------------------------------- frames
    @property
    def filtered_frames(self) -> dict[str, FilteredFrame]:
        """The last filtered frame of each camera (by camera name)."""
        return dict(self._filtered)

    def filter(
        self, frame: DepthFrame, q_frame: np.ndarray | None = None
    ) -> tuple[FilteredFrame, VirtualImage]:
        """Remove the robot from ``frame`` and keep the result for :meth:`update`.

        Args:
            frame: the depth frame.
            q_frame: the robot's configuration at ``frame.t`` [rad]; None: from ``history``.

        Raises:
            StaleDataError: the frame is older than the joint history (or newer than it).
            InputError: no ``q_frame`` and no history.
        """
        if not isinstance(frame, DepthFrame):
            raise InputError(f"expected a DepthFrame, got {type(frame).__name__}")
        if q_frame is None:
            if self.history is None:
                raise InputError(
                    "filter() needs q_frame or a JointHistory (ContactLocalizer(history=...))"
                )
            q_frame = self.history.at(frame.t)
        virtual = self.renderer.render(q_frame, frame.camera, surface=self.label_surface)
        filtered = self.filter_.apply(frame, virtual)
        self._filtered[frame.camera.name] = filtered
        return filtered, virtual

    def set_filtered(self, filtered: FilteredFrame) -> None:
        """Use ``filtered`` (made elsewhere, e.g. by a vision thread) as its camera's last
        filtered frame for :meth:`update`."""
        if not isinstance(filtered, FilteredFrame):
            raise InputError(f"expected a FilteredFrame, got {type(filtered).__name__}")
        self._filtered[filtered.camera.name] = filtered

    def forget(self, camera: str | None = None) -> None:
        """Drop the filtered frame of ``camera`` (None: of every camera)."""
        if camera is None:
            self._filtered.clear()
        else:
            self._filtered.pop(camera, None)

    # ----------------------------------------------------------------- localisation
    def localize(
        self,
        q: np.ndarray,
        frames: Sequence[DepthFrame] | DepthFrame,
        q_frames: Sequence[np.ndarray] | np.ndarray | None = None,
    ) -> Localization:
        """Filter ``frames`` and localise at the current configuration ``q`` [rad].

        Each frame is filtered at ``q_frames`` (one per frame), else at the history's q at the
        frame's time when the localizer has a history, else at ``q`` (a robot that has not
        moved since the frame).
        """
        t0 = time.perf_counter()
        q = self.robot.check_q(q)
        frames = [frames] if isinstance(frames, DepthFrame) else list(frames)
        if not frames:
            raise InputError("localize() needs at least one DepthFrame")
        for f in frames:
            if not isinstance(f, DepthFrame):
                raise InputError(f"localize() takes DepthFrames, got {type(f).__name__}")
        names = [f.camera.name for f in frames]
        if len(set(names)) != len(names):
            raise InputError(f"one frame per camera, got cameras {names}")
        if q_frames is not None:
            qf = np.asarray(q_frames, dtype=float)
            qfs = [qf] * len(frames) if qf.ndim == 1 else list(qf)
            if len(qfs) != len(frames):
                raise InputError(f"{len(frames)} frames but {len(qfs)} configurations")
        t_render = t_filter = 0.0
        reuse: dict[str, VirtualImage] = {}
        for i, frame in enumerate(frames):
            if q_frames is not None:
                qi = qfs[i]
            elif self.history is not None:
                qi = self.history.at(frame.t)
            else:
                qi = q
            qi = self.robot.check_q(qi)
            if self.backend.render_many is not None and not self.label_surface and (qi != q).any():
                # the robot at the frame's and at the current configuration in one call (numba:
                # one thread each)
                v_frame, v_now = self.renderer.render_many([qi, q], frame.camera)
                filtered = self.filter_.apply(frame, v_frame)
                self._filtered[frame.camera.name] = filtered
                t_render += v_frame.seconds + v_now.seconds
                t_filter += filtered.seconds
                reuse[frame.camera.name] = v_now
                continue
            filtered, virtual = self.filter(frame, qi)
            t_render += virtual.seconds
            t_filter += filtered.seconds
            if np.array_equal(virtual.q, q):
                reuse[frame.camera.name] = virtual
        return self._measure(q, names, reuse, t_render, t_filter, t0)

    def update(self, q: np.ndarray, cameras: Sequence[str] | None = None) -> Localization:
        """Localise at configuration ``q`` [rad] against the last filtered frame of each camera
        (or of ``cameras``): the fast, multi-rate step."""
        t0 = time.perf_counter()
        q = self.robot.check_q(q)
        names = list(self._filtered) if cameras is None else list(cameras)
        for n in names:
            if n not in self._filtered:
                raise UnknownNameError("filtered camera", n, self._filtered)
        with self._threads():
            return self._measure(q, names, {}, 0.0, 0.0, t0)

    def warm_up(self, q: np.ndarray, cameras: Sequence[Camera]) -> float:
        """Run :meth:`filter` and :meth:`update` once on a synthetic touch of a candidate link
        seen by each camera, at configuration ``q`` [rad], so that every compiled kernel they
        call is built (or loaded from numba's cache) before a real-time loop starts: the first
        build after installing takes tens of seconds, which inside the loop would stall it at
        the first contact. Keeps no state (the filtered frames are restored). Returns the
        seconds it took."""
        t0 = time.perf_counter()
        q = self.robot.check_q(q)
        kept = dict(self._filtered)
        try:
            for cam in cameras:
                frame = self._synthetic_touch(q, cam)
                if frame is None:  # no candidate link in view: nothing this camera will run
                    continue
                self._filtered.clear()
                self.filter(frame, q)
                res = self.update(q)
                if self._fine is not None and res.points:  # the tie-break's kernels, at a
                    # configuration other than the frame's, on update()'s threads
                    moved = q.copy()
                    moved[0] += 1e-3
                    with self._threads():
                        self._fine_distances(moved, cam.name, [res.points[0].link], [res.points[0]])
        finally:
            self._filtered.clear()
            self._filtered.update(kept)
        return time.perf_counter() - t0

    def _synthetic_touch(self, q: np.ndarray, cam: Camera) -> DepthFrame | None:
        """A depth frame of the robot at ``q`` (no data elsewhere) with a 5x5 pixel obstacle
        1 cm in front of the padded surface of a candidate link in view."""
        v = self.renderer.render(q, cam, surface=False)
        on = (v.link_id >= 0) & self.candidate[np.maximum(v.link_id, 0)]
        ys, xs = np.nonzero(on)
        if not len(ys):
            return None
        k = cam.intrinsics
        depth = np.zeros(v.depth.shape, dtype=np.float32)
        robot = v.link_id >= 0
        depth[robot] = np.minimum(v.depth[robot] + 0.03, 0.99 * k.far)
        y, x = int(ys[len(ys) // 2]), int(xs[len(xs) // 2])
        patch = np.zeros_like(on)
        patch[max(y - 2, 0) : y + 3, max(x - 2, 0) : x + 3] = True
        patch &= on
        depth[patch] = np.maximum(v.depth[patch] - 0.01, k.near)
        return DepthFrame(0.0, depth, cam)

    @contextmanager
    def _threads(self) -> Iterator[None]:
        """Run the numba kernels on ``update_threads`` threads (numba's setting is per thread)."""
        n = self.update_threads
        if n is None or self.backend.name != "numba":
            yield
            return
        from coexist.depth._numba_kernels import _team

        with _team(n):
            yield

    def _measure(
        self,
        q: np.ndarray,
        names: list[str],
        reuse: dict[str, VirtualImage],
        t_render: float,
        t_filter: float,
        t0: float,
    ) -> Localization:
        t_dist = t_contact = 0.0
        dimgs: list[DistanceImage] = []
        candidates: list[ContactPoint] = []
        min_d = float("inf")
        any_valid = False
        frame_times = {}
        for name in names:
            filtered = self._filtered[name]
            frame_times[name] = filtered.t
            any_valid = any_valid or filtered.valid_count() > 0
            virtual = reuse.get(name)
            if virtual is None:
                # only the part of the robot whose windows can reach the frame's obstacles
                near = (filtered.obstacle_box(), self.rho)
                virtual = self.renderer.render(q, filtered.camera, surface=False, near=near)
                t_render += virtual.seconds
            di = depth_distances(virtual, filtered, self.candidate, self.rho, self.backend)
            t_dist += di.seconds
            dimgs.append(di)
            t1 = time.perf_counter()
            summary = _summary(di, self.d_th)
            candidates += self._candidates(q, di, summary)
            t_contact += time.perf_counter() - t1
            min_d = min(min_d, summary[1])
        t1 = time.perf_counter()
        points = self._fuse(candidates, self._tie_winner(q, candidates))
        t_contact += time.perf_counter() - t1
        if not names:
            status = "no filtered frame"
        elif points:
            status = "ok"
        elif not any_valid:
            status = "no valid depth data"
        else:
            status = "no obstacle near the candidate links"
        total = time.perf_counter() - t0
        return Localization(
            points,
            min_d,
            StageTimings(t_render, t_filter, t_dist, t_contact, total),
            q.copy(),
            frame_times,
            status,
            tuple(dimgs),
        )

    # ----------------------------------------------------------------- candidates
    def _candidates(
        self, q: np.ndarray, di: DistanceImage, summary: tuple | None = None
    ) -> list[ContactPoint]:
        flat, best, box = summary if summary is not None else _summary(di, self.d_th)
        if not np.isfinite(best):
            return []
        seeds = [flat]
        if best < self.d_th:
            seeds = self._regions(di, box)
        return [self._point(q, di, s) for s in seeds]

    def _regions(
        self, di: DistanceImage, box: tuple[int, int, int, int] | None = None
    ) -> list[int]:
        """Flat index of the nearest pixel of each connected under-threshold region per link
        (``box``: rows y0..y1, columns x0..x1 holding every pixel under the threshold)."""
        if box is None:
            box = _summary(di, self.d_th)[2]
        dsub, _, y0, x0 = di.window(*box)
        y1, x1 = y0 + dsub.shape[0], x0 + dsub.shape[1]
        sub = dsub < self.d_th
        ids = di.virtual.link_id[y0:y1, x0:x1]
        w = di.shape[1]
        out = []
        # contiguous copies: one compiled signature whatever the window (a window as wide as
        # the image would be contiguous, another build inside a real-time loop)
        ids, dsub = np.ascontiguousarray(ids), np.ascontiguousarray(dsub)
        for j in _region_kernels().region_minima(sub, ids, dsub):
            jy, jx = divmod(int(j), x1 - x0)
            out.append(int((y0 + jy) * w + x0 + jx))
        return out

    def _point(self, q: np.ndarray, di: DistanceImage, flat: int) -> ContactPoint:
        v = di.virtual
        cam = v.camera
        y, x = divmod(flat, v.depth.shape[1])
        k = cam.intrinsics
        # the seed's patch (pixels of its link connected to it with distance within tie_tol of
        # its: a surface contact, a hand, gives near-equal distances, one point: Remark 2) and
        # the patch's distances without the occlusion rule: the smallest ranks candidates of
        # equal distance (a hand beside a link is near its padded pixels at their depth, one
        # in front is not), and the pixels near it make the point (where the obstacle's
        # visible surface comes nearest, not the middle of what it hides)
        p_robot, p_obst, direct_d = _region_kernels().patch_point(
            di.window_distance,
            di.window_nearest,
            di.origin,
            v.link_id,
            v.depth,
            di.filtered.depth,
            y,
            x,
            self._tie_radius_px,
            self.tie_tol,
            self.direct_tol,
            k.pinhole,
            cam.pose,
        )
        link = v.link_names[int(v.link_id[y, x])]
        position = self.renderer.surface_point(q, link, p_obst, pose=v.link_pose(link))
        J = self.robot.contact_jacobian(q, link, position)
        return ContactPoint(
            link,
            position,
            float(di.distance_at(y, x)),
            norm(p_obst - position),
            float(direct_d),
            (x, y),
            cam.name,
            p_obst,
            p_robot,
            J,
        )

    def _tie_class(self, c: ContactPoint) -> float:
        """Candidates of one class tie: their distances are equal within ``tie_tol``."""
        return float(np.floor(c.distance / max(self.tie_tol, 1e-9)))

    def _tie_winner(self, q: np.ndarray, candidates: list[ContactPoint]) -> str | None:
        """The link that the finer padding puts nearest among the links tied at the nearest
        distance (None: no tie, no tie-break, or no link nearer by more than 1 mm)."""
        if self._fine is None or len(candidates) < 2:
            return None
        first = min(self._tie_class(c) for c in candidates)
        tied = [c for c in candidates if self._tie_class(c) == first]
        links = list(dict.fromkeys(c.link for c in tied))
        if len(links) < 2:
            return None
        fine = dict.fromkeys(links, float("inf"))
        for name in dict.fromkeys(c.camera for c in tied):
            seeds = [c for c in tied if c.camera == name]
            for link, d in self._fine_distances(q, name, links, seeds).items():
                fine[link] = min(fine[link], d)
        order = sorted(links, key=fine.__getitem__)
        # 1 mm: below it the two are equal to the sensor (its noise is a few mm at 2 m)
        return order[0] if fine[order[1]] - fine[order[0]] > 1e-3 else None

    def _fine_distances(
        self, q: np.ndarray, camera: str, links: list[str], seeds: list[ContactPoint]
    ) -> dict[str, float]:
        """Per link of ``links``, the smallest depth-space distance [m] at ``q`` to the
        obstacles of ``camera``'s last frame with the robot padded by ``tie_padding``, around
        the pixels of the tied candidates ``seeds`` (of that camera): that window of the frame
        filtered again at the frame's configuration and measured at ``q`` ({}: the frame's raw
        depth was not kept)."""
        filtered = self._filtered[camera]
        fine_r = self._fine
        if filtered.source is None or fine_r is None:
            return {}
        cam = filtered.camera
        k = cam.intrinsics
        us, vs = [c.pixel[0] for c in seeds], [c.pixel[1] for c in seeds]
        z = min(
            float(cam.world_to_camera[2, :3] @ c.robot_position + cam.world_to_camera[2, 3])
            for c in seeds
        )
        # two surveillance windows round the seeds (at their depth, the padding's 2-3 cm
        # nearer: a few pixels of margin): their pixels' windows, and the robot pixels whose
        # removal decides what in those windows is obstacle
        win = window_half_size(z, max(k.fx, k.fy), self.rho, max(k.width, k.height))
        reach = 2 * win + 4
        window = (
            max(min(vs) - reach, 0),
            min(max(vs) + reach, k.height - 1),
            max(min(us) - reach, 0),
            min(max(us) + reach, k.width - 1),
        )
        y0, y1, x0, x1 = window
        filt, crop = self.filter_.cropped(cam, window)
        frame = DepthFrame(filtered.t, filtered.source.depth[y0 : y1 + 1, x0 : x1 + 1], crop)
        if np.array_equal(filtered.q, q):
            v_frame = v_now = fine_r.render(q, crop, surface=False)
        elif self.backend.render_many is not None:  # both at once (numba: a thread each)
            v_frame, v_now = fine_r.render_many([filtered.q, q], crop)
        else:
            v_frame, v_now = (fine_r.render(x, crop, surface=False) for x in (filtered.q, q))
        fine_f = filt.apply(frame, v_frame)
        cand = np.array([n in links for n in fine_r.link_names], dtype=np.bool_)
        di = depth_distances(v_now, fine_f, cand, self.rho, self.backend)
        dist, ids = di.distance, v_now.link_id
        out = {}
        for link in links:
            d = dist[ids == fine_r.link_index[link]]
            out[link] = float(d.min()) if d.size else float("inf")
        return out

    def _fuse(
        self, candidates: list[ContactPoint], winner: str | None = None
    ) -> tuple[ContactPoint, ...]:
        kept: list[ContactPoint] = []
        # nearest first; distances equal within tie_tol rank by the tie-break's link, then by
        # the direct distance

        def key(c: ContactPoint) -> tuple[float, bool, float]:
            return self._tie_class(c), c.link != winner, c.direct_distance

        for c in sorted(candidates, key=key):
            into = next(
                (
                    i
                    for i, k in enumerate(kept)
                    if k.link == c.link and norm(k.position - c.position) < self.fuse_radius
                ),
                None,
            )
            if into is None:
                kept.append(c)
            else:  # one contact: the kept candidate remembers where else it was seen
                kept[into] = replace(kept[into], fused=(*kept[into].fused, c))
        return tuple(kept)


def _region_kernels() -> types.ModuleType:
    """The connected-region kernels: numba's when installed, else the SciPy reference."""
    from coexist.depth import _numpy_kernels

    return optional_module("coexist.depth._numba_kernels") or _numpy_kernels


def _summary(di: DistanceImage, d_th: float) -> tuple[int, float, tuple[int, int, int, int]]:
    """``(flat, best, box)`` of a distance image: the first minimum's flat index and value (as
    ``np.argmin`` of the whole image), the bounding box ``(y0, y1, x0, x1)`` of the pixels under
    ``d_th`` (y0 > y1 when none). Only the computed window is scanned, cut to the bounds of
    the finite distances where the backend reported them. One compiled pass when numba is
    installed."""
    h, w = di.shape
    none = (h, -1, w, -1)
    box = di.box if di.box is not None else (0, h - 1, 0, w - 1)
    if box[0] > box[1]:
        return 0, float("inf"), none
    dist, _, by, bx = di.window(*box)
    if dist.size == 0:
        return 0, float("inf"), none
    kernels = optional_module("coexist.depth._numba_kernels")
    if kernels is None:
        j = int(np.argmin(dist))
        best = float(dist.flat[j])
        ys, xs = np.nonzero(dist < d_th)
        y0, y1 = (int(ys.min()), int(ys.max())) if len(ys) else (0, -1)
        x0, x1 = (int(xs.min()), int(xs.max())) if len(ys) else (0, -1)
    else:
        # float64 threshold: the box holds every pixel NumPy's ``dist < d_th`` may count
        # a contiguous copy: one compiled signature whatever the window (see _regions)
        dist = np.ascontiguousarray(dist)
        j, best, y0, y1, x0, x1 = kernels.distance_summary(dist, float(d_th))
    if not np.isfinite(best):
        return 0, float(best), none
    fy, fx = divmod(int(j), dist.shape[1])
    close = (int(y0) + by, int(y1) + by, int(x0) + bx, int(x1) + bx) if y0 <= y1 else none
    return (fy + by) * w + fx + bx, float(best), close
