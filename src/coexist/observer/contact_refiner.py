"""ContactRefiner: the contact point that both the depth image and the residual agree on.

Beyond the paper. A single camera cannot see a contact behind the arm or inside a hand's
grip (SPEC section 3, Remark 3): the depth-space point is then the visible robot point nearest
to the visible part of the obstacle, centimetres from the touch, and sometimes on the
neighbouring link. The residual carries independent evidence of where the force acts: a force
``F`` at ``x_c`` on link ``i`` gives ``r = J_c(x_c)^T F`` (SPEC eq. 5, eq. 10), zero beyond joint
``i``, with the torques of joints ``1..i`` set by the line of action through ``x_c``.

The refiner takes the depth-space point as a prior and searches the real surfaces of the
candidate links near it for the point that best explains ``r`` (a maximum a posteriori point
under Gaussian residual noise and a Gaussian prior)::

    cost(x) = |W (r - J_c(x)^T F*(x))|^2 + |x - x_depth|^2 / sigma_d^2,   W = diag(1 / sigma_r),

``sigma_r`` the residual's noise (one value for all joints, or one per joint), ``F*(x)`` the
weighted least-squares force at ``x`` (lever arms under ``lever_tol_m`` regularised away,
as :func:`~coexist.observer.force_estimator.estimate_force` drops them), kept only where it
pushes into the surface (contacts push; the cosine between ``F*`` and the inward normal at
least ``min_push_cos``), plus ``other_link_cost`` for a point on another link than the
camera's: a force through a joint's axis does not move that joint, so the links on both sides
of it explain the residual alike and the image decides. Where the residual says nothing (a
light touch, or a link whose ``J_c^T`` loses rank along the surface, e.g. the LWR4+'s link 3
along its axis) the prior decides; where the image is wrong by a link diameter, the residual
does.

Two optional terms carry a contact from one tick to the next (both off by default): points on
another link than the same contact's a tick ago pay ``switch_cost``, and
``|x - x_prev|^2 / track_std_m^2`` pulls the point towards where that contact was. A third,
``(angle / push_std_rad)^2``, softly prefers forces along the inward normal (off by default).

The surfaces are sampled once (area-uniform, fixed seed, ``spacing`` apart); a coarse pass over
those samples is followed by a fine pass (``spacing / 4``) around the coarse best, and around
each other link's cheapest coarse sample: a strong force's cost valley is narrower than the
coarse samples' spacing, so the coarse pass alone picks among links partly by where its samples
happen to fall. Another link takes over from the coarse best's only when its fine pass is
cheaper by more than ``relink_margin``: where two links explain the residual alike (a box on
both, a hand bouncing between them) the first pass's link stays.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from coexist._optional import optional_module
from coexist._vec import norm
from coexist.errors import InputError, UnknownNameError
from coexist.observer.force_estimator import ForceEstimate, estimate_force
from coexist.robot.mesh import TriMesh, face_normals, sample_surface_faces
from coexist.robot.model import RobotModel

if TYPE_CHECKING:
    from coexist.observer.link_switch_test import LinkSwitchTest

_Found = tuple[float, str, np.ndarray, np.ndarray]  # (cost, link, point, normal)


class Refinement(NamedTuple):
    """Result of :meth:`ContactRefiner.refine`.

    Attributes:
        link: link the refined point is on.
        position: (3,) world position on the link's real surface [m].
        normal: (3,) outward unit surface normal there (world).
        estimate: the force at ``position`` (SPEC eq. 5, truncated SVD).
        unexplained_nm: norm of the residual the point's ``J_c^T`` leaves unexplained [Nm].
        prior_offset_m: distance from the prior (depth-space) point [m].
        cost: the minimised cost, its prior's ``prior_costs`` included [-].
        seconds: wall time of the search [s].
        link_costs: with a ``switch_test``, the cheapest cost on each link with an admissible
            point, over all priors, after each link's fine pass [-] (what a
            :class:`~coexist.observer.LinkSwitchTest` compares); without one, the winner's.
    """

    link: str
    position: np.ndarray  # (3,) [m]
    normal: np.ndarray  # (3,)
    estimate: ForceEstimate
    unexplained_nm: float
    prior_offset_m: float
    cost: float
    seconds: float
    link_costs: Mapping[str, float]


#: the residual noise ``sigma_r`` a refiner assumes unless told [Nm]
DEFAULT_RESIDUAL_STD_NM = 0.2


# a link's rotation R (3, 3), origin o (3,), and Jacobian rows Jv, Jw (3, n) of its origin,
# world-aligned, at one configuration; contiguous, as the compiled search takes them
_LinkKinematics = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _link_kinematics(robot: RobotModel, q: np.ndarray, link: str) -> _LinkKinematics:
    T = robot.link_pose(q, link)
    J6 = robot.link_jacobian(q, link)
    return (
        np.ascontiguousarray(T[:3, :3]),
        np.ascontiguousarray(T[:3, 3]),
        np.ascontiguousarray(J6[:3]),
        np.ascontiguousarray(J6[3:]),
    )


def _plus(found: _Found, extra: float) -> _Found:
    """``found`` with ``extra`` added to its cost."""
    return (found[0] + extra, found[1], found[2], found[3]) if extra else found


def _fast_kernels():  # type: ignore[no-untyped-def]
    """The numba kernel module when numba is installed, else None (the NumPy path)."""
    return optional_module("coexist.observer._refiner_kernels")


class _Surface(NamedTuple):
    points: np.ndarray  # (k, 3) link frame [m]
    normals: np.ndarray  # (k, 3) link frame


def _sample(mesh: TriMesh, spacing: float, rng: np.random.Generator) -> _Surface:
    """Area-uniform samples about ``spacing`` apart, with their face normals."""
    n = max(int(math.ceil(mesh.area / spacing**2)), 1)
    points, faces = sample_surface_faces(mesh, n, rng)
    return _Surface(points, face_normals(mesh)[faces])


def _costs(
    jv: np.ndarray,
    jw: np.ndarray,
    origin: np.ndarray,
    points: np.ndarray,
    r: np.ndarray,
    eps_w: float,
    w: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Whitened unexplained residual squared [-] and weighted least-squares force [N] at each
    world point.

    ``J_c = J_v - S(x - o) J_w`` (eq. 10) for the points ``x`` (k, 3); with the per-joint
    weights ``w = 1 / sigma_r`` [1/Nm] (n,) and ``W = diag(w)``, the force solves
    ``(J_c W^2 J_c^T + eps_w I) F = J_c W^2 r`` and the cost is ``|W (r - J_c^T F)|^2``.
    """
    d = points - origin  # (k, 3)
    # S(d) @ J_w row by row: (d x) applied to each column of J_w
    jc = np.empty((len(d), 3, jv.shape[1]))
    jc[:, 0] = jv[0] - (d[:, 1, None] * jw[2] - d[:, 2, None] * jw[1])
    jc[:, 1] = jv[1] - (d[:, 2, None] * jw[0] - d[:, 0, None] * jw[2])
    jc[:, 2] = jv[2] - (d[:, 0, None] * jw[1] - d[:, 1, None] * jw[0])
    jc *= w
    rw = r * w
    a = np.einsum("kin,kjn->kij", jc, jc)
    a[:, [0, 1, 2], [0, 1, 2]] += eps_w
    b = jc @ rw
    f = np.linalg.solve(a, b[..., None])[..., 0]
    e = rw - np.einsum("kin,ki->kn", jc, f)
    return np.einsum("kn,kn->k", e, e), f


class ContactRefiner:
    """Refines a depth-space contact point with the residual (see the module docstring).

    Args:
        robot: the robot model (its base pose in the world of the prior points).
        links: links the contact may be on (default: the description's ``contact_links``,
            else every link with geometry).
        spacing: distance between surface samples of the coarse pass [m].
        residual_std_nm: residual noise ``sigma_r`` [Nm]: one value, or (n,) one per joint
            (e.g. the residual's spread in contact-free motion, scaled for the observer's lag
            in contact).
        prior_std_m: spread of the depth-space point around the contact ``sigma_d`` [m]: the
            one camera's error when the touch is hidden, a link's diameter.
        radius: only surface points within this of the prior are searched [m].
        min_push_cos: smallest cosine between the force and the inward normal [-]: contacts
            push (some slack: the force of a rank-deficient ``J_c^T`` is only its observable
            part). Testing instead the most inward force that explains ``r`` alike (any part
            added along a direction ``J_c^T`` cannot observe, as on the LWR4+'s link 3) was
            measured with 0.6, the runs' value. Directions of lever arm under 2 cm: replayed,
            ``panda`` strict link accuracy 85.4 -> 90.6 %, but closed loop ``paper`` seed 0
            97.6 -> 94.1 % (the box's touches of link 6, which link 5 explains alike, went
            more often to link 5); under 4.5 mm (exact rank loss only): closed loop ``panda``
            89.0 -> 90.9 %, ``paper`` seeds 0-4 97.6, 97.8, 96.7, 97.9, 95.2 -> 97.0, 97.5,
            96.9, 95.9, 95.0 % and the force error of seeds 1 and 4 over 10 %. Not kept.
        lever_tol_m: lever arms under this count as zero [m] (regularisation ``lever_tol_m^2``
            and the final estimate's SVD tolerance).
        other_link_cost: added to the cost of points on another link than the prior's [-]:
            where two links explain the residual alike (a force through a joint's axis moves
            it not, so the links on both sides of it fit), the camera's link decides.
        switch_cost: added to the cost of points on another link than ``stay_on`` when
            :meth:`refine_any` is given one (the link of the same touch a moment ago) [-]: a
            touch does not jump between links from one tick to the next, so leaving its link
            takes that much more evidence.
        track_std_m: how far the same contact's point may move from one refinement to the
            next [m] (0: no such term): with :meth:`refine_any`'s ``previous``, the cost gains
            ``|x - previous|^2 / track_std_m^2``, a random-walk prior on the touch point: a
            touch slides, it does not jump to the other side of a joint.
        push_std_rad: spread of the angle between the force and the inward normal [rad] (0:
            no such term): the cost gains ``(angle / push_std_rad)^2``, a prior that contacts
            push along the normal, within friction (the hard limit stays ``min_push_cos``).
        relink_margin: how much cheaper [-] another link's best point after its own fine pass
            must be than the coarse best's link's to replace it (``inf``: only the coarse best
            is fine-searched). The cost is a chi-square: 4 is two standard deviations. A 15 N
            push's cost is 0.13 at the touch and 8.8 at a coarse sample 1.8 cm off, so the
            coarse pass can rank another link first; on 300 synthetic single-point pushes
            with the camera's point 1.5 cm off (``tests/observer``) the touched link came out
            in 89.3 % with 4 against 85.3 % with ``inf`` on the LWR4+ (Panda 96.0 / 94.3 %;
            with 0, every link's fine minimum, 93.7 / 98.0 %, but in closed loop the touches
            two links explain alike went more often to the untouched one: ``paper`` seeds 0-4
            link accuracy 94.8-95.9 % against 94.7-97.9 %).
        seed: seed of the surface sampling (the samples are fixed at construction).

    Raises:
        InputError: non-positive lengths or spreads.
        UnknownNameError: a link that does not exist or has no geometry.
    """

    def __init__(
        self,
        robot: RobotModel,
        links: Sequence[str] | None = None,
        spacing: float = 0.02,
        residual_std_nm: float | Sequence[float] | np.ndarray = DEFAULT_RESIDUAL_STD_NM,
        prior_std_m: float = 0.1,
        radius: float = 0.2,
        min_push_cos: float = -0.2,
        lever_tol_m: float = 0.02,
        other_link_cost: float = 4.0,
        switch_cost: float = 0.0,
        track_std_m: float = 0.0,
        push_std_rad: float = 0.0,
        relink_margin: float = 4.0,
        seed: int = 0,
    ) -> None:
        sigma = np.asarray(residual_std_nm, dtype=float)
        if sigma.ndim == 0:
            sigma = np.full(robot.n, float(sigma))
        if sigma.shape != (robot.n,) or not np.all(np.isfinite(sigma) & (sigma > 0)):
            raise InputError(
                f"residual_std_nm must be one positive number or {robot.n} (one per joint) "
                f"[Nm], got {residual_std_nm}"
            )
        for name, value in (
            ("spacing", spacing),
            ("prior_std_m", prior_std_m),
            ("radius", radius),
            ("lever_tol_m", lever_tol_m),
        ):
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"{name} must be a positive finite number, got {value}")
        for name, value in (
            ("other_link_cost", other_link_cost),
            ("switch_cost", switch_cost),
            ("track_std_m", track_std_m),
            ("push_std_rad", push_std_rad),
        ):
            if not (math.isfinite(value) and value >= 0):
                raise InputError(f"{name} must be a finite number >= 0, got {value}")
        if not -1.0 <= min_push_cos <= 1.0:
            raise InputError(f"min_push_cos must be in [-1, 1], got {min_push_cos}")
        if not relink_margin >= 0:  # (inf allowed: NaN fails too)
            raise InputError(f"relink_margin must be >= 0 (inf: off), got {relink_margin}")
        self.robot = robot
        desc = robot.description
        meshes: dict[str, list[TriMesh]] = {}
        for g in desc.geometry:
            meshes.setdefault(g.link, []).append(g.mesh.transformed(g.placement))
        if links is None:
            cl = desc.contact_links
            links = tuple(n for n in (cl if cl is not None else meshes) if n in meshes)
        for name in links:
            if name not in meshes:
                raise UnknownNameError("link with geometry", name, tuple(meshes))
        self.links = tuple(links)
        self.spacing = float(spacing)
        self.residual_std_nm = sigma  # (n,) [Nm]
        self._w = 1.0 / sigma
        self.prior_std_m = float(prior_std_m)
        self.radius = float(radius)
        self.min_push_cos = float(min_push_cos)
        self.lever_tol_m = float(lever_tol_m)
        # the regularisation lever_tol_m^2 of the normal matrix, in the weighted units
        self._eps_w = self.lever_tol_m**2 * float(np.mean(self._w**2))
        self.other_link_cost = float(other_link_cost)
        self.switch_cost = float(switch_cost)
        self.track_std_m = float(track_std_m)
        self._inv_st2 = 1.0 / self.track_std_m**2 if self.track_std_m > 0 else 0.0
        self.push_std_rad = float(push_std_rad)
        self._inv_sa = 1.0 / self.push_std_rad if self.push_std_rad > 0 else 0.0
        self.relink_margin = float(relink_margin)
        rng = np.random.default_rng(seed)
        self._coarse: dict[str, _Surface] = {}
        self._fine: dict[str, _Surface] = {}
        for name in self.links:
            for store, step in ((self._coarse, self.spacing), (self._fine, self.spacing / 4)):
                parts = [_sample(m, step, rng) for m in meshes[name]]
                store[name] = _Surface(
                    np.concatenate([p.points for p in parts]),
                    np.concatenate([p.normals for p in parts]),
                )

    def warm_up(self, q: np.ndarray) -> float:
        """Refine once, at configuration ``q`` [rad], the residual of a push on a sample of
        the last link, so that the compiled search kernel is built (or loaded from numba's
        cache) before a real-time loop starts. Keeps no state. Returns the seconds it took."""
        t0 = time.perf_counter()
        q = self.robot.check_q(q)
        link = self.links[-1]
        pose = self.robot.link_pose(q, link)
        surface = self._coarse[link]
        x = pose[:3, :3] @ surface.points[0] + pose[:3, 3]
        push = -10.0 * (pose[:3, :3] @ surface.normals[0])  # 10 N inwards [N]
        r = self.robot.contact_jacobian(q, link, x).T @ push
        self.refine(q, r, x, link)
        return time.perf_counter() - t0

    def refine(
        self, q: np.ndarray, r: np.ndarray, prior: np.ndarray, link: str | None = None
    ) -> Refinement | None:
        """The surface point near ``prior`` that best explains the residual.

        Args:
            q: (n,) configuration [rad].
            r: (n,) residual [Nm].
            prior: (3,) the depth-space contact point, world [m].
            link: the link the camera put it on (None: no preference).

        Returns:
            The refinement, or None when no candidate link's surface lies within ``radius`` of
            ``prior`` (keep the prior then).

        Raises:
            InputError: wrong shapes or non-finite values.
        """
        return self.refine_any(q, r, [prior], [link])

    def refine_any(
        self,
        q: np.ndarray,
        r: np.ndarray,
        priors: Sequence[np.ndarray],
        links: Sequence[str | None],
        stay_on: str | None = None,
        previous: np.ndarray | None = None,
        switch_test: LinkSwitchTest | None = None,
        prior_costs: Sequence[float] | None = None,
        prior_stds_m: Sequence[float] | None = None,
    ) -> Refinement | None:
        """The cheapest of the refinements from several priors (e.g. the camera's candidates,
        each a prior of its own, with the link it put each on): each is searched as
        :meth:`refine` searches one, and only the winner's force is estimated.
        ``prior_costs``: one cost per prior added to every point searched from it [-] (how
        much less the evidence behind that prior says a touch is there, e.g.
        :func:`~coexist.experiments.runner.camera_prior_costs`); None: none. ``stay_on``:
        the link the same contact was on a moment ago (points on other links pay
        ``switch_cost``); None: no such link. ``previous``: (3,) that contact's refined point a
        moment ago, carried with its link to ``q`` (world [m]; the ``track_std_m`` term);
        None: none. ``switch_test``: the contact's :class:`~coexist.observer.LinkSwitchTest`,
        updated with this refinement's ``link_costs``; the point is then the cheapest on the
        link it keeps (None: on the cheapest link). ``prior_stds_m``: one spread ``sigma_d``
        per prior [m] (e.g. :func:`~coexist.experiments.runner.camera_prior_stds`: a camera
        point whose obstacle does not reach it locates a hidden touch less well); None:
        ``prior_std_m`` for every prior.

        Returns:
            The refinement (its ``prior_offset_m`` from its own prior, its ``seconds`` the
            whole search), or None when no prior has a candidate link's surface near it.

        Raises:
            InputError: wrong shapes or non-finite values, or ``links`` not one per prior.
        """
        t0 = time.perf_counter()
        q = self.robot.check_q(q)
        r = np.asarray(r, dtype=float)
        if r.shape != (self.robot.n,) or not np.all(np.isfinite(r)):
            raise InputError(f"residual must be {self.robot.n} finite values [Nm], got {r}")
        if stay_on is not None and stay_on not in self._coarse:
            raise UnknownNameError("link to stay on", stay_on, self.links)
        prev = np.zeros(3)
        if previous is not None:
            prev = np.asarray(previous, dtype=float)
            if prev.shape != (3,) or not np.all(np.isfinite(prev)):
                raise InputError(f"previous point must be 3 finite coordinates [m], got {prev}")
        track = (prev, self._inv_st2 if previous is not None else 0.0)
        if len(priors) != len(links):
            raise InputError(f"{len(priors)} priors but {len(links)} links: give one per prior")
        extras = np.zeros(len(priors))
        if prior_costs is not None:
            extras = np.asarray(prior_costs, dtype=float)
            if extras.shape != (len(priors),) or not np.all(np.isfinite(extras) & (extras >= 0)):
                raise InputError(
                    f"prior_costs must be one finite cost >= 0 per prior ({len(priors)}), "
                    f"got {prior_costs}"
                )
        stds = np.full(len(priors), self.prior_std_m)
        if prior_stds_m is not None:
            stds = np.asarray(prior_stds_m, dtype=float)
            if stds.shape != (len(priors),) or not np.all(np.isfinite(stds) & (stds > 0)):
                raise InputError(
                    f"prior_stds_m must be one positive finite spread per prior "
                    f"({len(priors)}) [m], got {prior_stds_m}"
                )
        # each link's pose and Jacobian at q, computed once: every prior's coarse and fine
        # searches visit the same links
        kin: dict[str, _LinkKinematics] = {}
        best: _Found | None = None
        best_prior = np.zeros(3)
        # for a switch test, per link: the cheapest coarse sample over all priors, and the
        # prior it came from
        per_link: dict[str, tuple[_Found, np.ndarray, str | None, float, float]] = {}
        for prior_in, link, extra, std in zip(
            priors, links, extras.tolist(), stds.tolist(), strict=True
        ):
            spread = 1.0 / std**2  # [1/m^2]
            prior = np.asarray(prior_in, dtype=float)
            if prior.shape != (3,) or not np.all(np.isfinite(prior)):
                raise InputError(f"prior point must be 3 finite coordinates [m], got {prior}")
            if link is not None and link not in self._coarse:
                raise UnknownNameError("candidate link", link, self.links)
            found_on = self._search(
                kin, q, r, prior, link, self._coarse, None, stay_on, track, spread
            )
            if not found_on:
                continue
            if switch_test is not None:
                for name, f in found_on.items():
                    held = per_link.get(name)
                    if held is None or f[0] + extra < held[0][0] + held[3]:
                        per_link[name] = (f, prior, link, extra, spread)
            coarse = min(found_on.values(), key=lambda f: f[0])
            found = self._fine_pass(kin, q, r, prior, link, coarse, stay_on, track, spread)
            if math.isfinite(self.relink_margin):
                # each other link's cheapest coarse sample, fine-searched too (the module
                # docstring): it replaces the coarse best's link only when clearly cheaper
                for other in found_on.values():
                    if other is coarse:
                        continue
                    f = self._fine_pass(kin, q, r, prior, link, other, stay_on, track, spread)
                    if f[0] + self.relink_margin < found[0]:
                        found = f
            found = _plus(found, extra)
            if best is None or found[0] < best[0]:
                best, best_prior = found, prior
        if best is None:
            return None
        link_costs = {best[1]: best[0]}
        if switch_test is not None:
            # each link's cheapest point after the fine pass around its coarse best: coarse
            # costs alone differ between links by where their samples happen to fall
            fine_on = {best[1]: (best, best_prior)}
            for name, (coarse, prior, prior_link, extra, spread) in per_link.items():
                if name != best[1]:
                    f = self._fine_pass(
                        kin, q, r, prior, prior_link, coarse, stay_on, track, spread
                    )
                    fine_on[name] = (_plus(f, extra), prior)
            link_costs = {name: v[0][0] for name, v in fine_on.items()}
            best, best_prior = fine_on[switch_test.update(link_costs)]
        cost, on, x, normal = best
        J = self.robot.contact_jacobian(q, on, x)
        est = estimate_force(J, r, atol=self.lever_tol_m)
        return Refinement(
            on,
            x,
            normal,
            est,
            est.residual_nm,
            norm(x - best_prior),
            float(cost),
            time.perf_counter() - t0,
            link_costs,
        )

    def _fine_pass(
        self,
        kin: dict[str, _LinkKinematics],
        q: np.ndarray,
        r: np.ndarray,
        prior: np.ndarray,
        prior_link: str | None,
        coarse: _Found,
        stay_on: str | None,
        track: tuple[np.ndarray, float],
        spread: float,
    ) -> _Found:
        """The cheaper of the coarse best and the best fine sample around it, on its link."""
        reach = (coarse[1], coarse[2], 1.5 * self.spacing)
        fine = self._search(kin, q, r, prior, prior_link, self._fine, reach, stay_on, track, spread)
        f = fine.get(coarse[1])
        return f if f is not None and f[0] <= coarse[0] else coarse

    def _search(
        self,
        kin: dict[str, _LinkKinematics],
        q: np.ndarray,
        r: np.ndarray,
        prior: np.ndarray,
        prior_link: str | None,
        surfaces: dict[str, _Surface],
        around: tuple[str, np.ndarray, float] | None,
        stay_on: str | None,
        track: tuple[np.ndarray, float],
        inv_sd2: float,
    ) -> dict[str, _Found]:
        """Per link, (cost, link, point, normal) of its cheapest admissible sample (links
        without one left out): within ``radius`` of the prior, or within ``around = (link,
        centre, reach)``; ``kin``: the links' kinematics at ``q`` found so far (filled in);
        ``track``: (previous point, 1 / track_std_m^2), the second 0 when
        there is none; ``inv_sd2``: the prior's 1 / sigma_d^2 [1/m^2]."""
        prev, inv_st2 = track
        best: dict[str, _Found] = {}
        if around is None:
            links, centre, reach = self.links, prior, self.radius
        else:
            links, centre, reach = (around[0],), around[1], around[2]
        fast = _fast_kernels()
        for link in links:
            lk = kin.get(link)
            if lk is None:
                lk = kin[link] = _link_kinematics(self.robot, q, link)
            R, o, Jv, Jw = lk
            s = surfaces[link]
            extra = self.other_link_cost if prior_link is not None and link != prior_link else 0.0
            if stay_on is not None and link != stay_on:
                extra += self.switch_cost
            if fast is not None:  # the same search, one compiled pass over the samples
                c, k = fast.search_link(
                    s.points,
                    s.normals,
                    R,
                    o,
                    prior,
                    np.asarray(centre, dtype=float),
                    float(reach**2),
                    Jv,
                    Jw,
                    r,
                    self._w,
                    self._eps_w,
                    inv_sd2,
                    self.min_push_cos,
                    extra,
                    prev,
                    inv_st2,
                    self._inv_sa,
                )
                if k >= 0:
                    best[link] = (float(c), link, R @ s.points[k] + o, R @ s.normals[k])
                continue
            pw = s.points @ R.T + o
            near = np.einsum("ki,ki->k", pw - centre, pw - centre) < reach**2
            if not near.any():
                continue
            pw = pw[near]
            nw = s.normals[near] @ R.T
            un2, f = _costs(Jv, Jw, o, pw, r, self._eps_w, self._w)
            fn = np.linalg.norm(f, axis=1)
            push = -np.einsum("ki,ki->k", f, nw) / np.maximum(fn, 1e-12)
            ok = (push >= self.min_push_cos) | (fn < 1e-9)
            if not ok.any():
                continue
            dp = pw - prior
            cost = un2 + np.einsum("ki,ki->k", dp, dp) * inv_sd2 + extra
            if inv_st2 > 0:
                dt = pw - prev
                cost = cost + np.einsum("ki,ki->k", dt, dt) * inv_st2
            if self._inv_sa > 0:  # the force's angle to the inward normal (none: no force)
                ang = np.arccos(np.clip(push, -1.0, 1.0)) * self._inv_sa
                cost = cost + np.where(fn >= 1e-9, ang * ang, 0.0)
            cost = np.where(ok, cost, np.inf)
            k = int(np.argmin(cost))
            best[link] = (float(cost[k]), link, pw[k].copy(), nw[k].copy())
        return best
