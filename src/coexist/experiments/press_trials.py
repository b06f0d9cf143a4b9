"""Press trials: an obstacle pressed on the arm in the MuJoCo world, localised the way a run
localises it (depth image, then the residual), against MuJoCo's contacts.

Each trial draws a configuration, a candidate link and a point of its surface that the camera
sees side-on (the obstacle then lies beside the link in the image), and presses an obstacle
there along the surface normal with a compliant pusher (:mod:`coexist.sim.pushers`, a force
cap drawn from ``force_range``): a box with its largest face flat on the link, or a hand
(capsule) poking with its cap. The robot holds its configuration under its joint impedance;
the momentum observer runs on the noisy joint sensors at the control rate; at the end one
depth frame (noise on) per camera is captured and localised with the scenario's localizer, the
candidate that isolates the residual is the paper's point, and the scenario's refinement
(:func:`~coexist.experiments.runner.refine_camera_candidates`) gives the system's point.

Why both: a box's face pressed flat on a link hides the touch from the camera. Its nearest
visible part is the box's edge, centimetres in front of the touch, at depth-space distance 0
from every hidden point of the padded link; the residual carries where the force acts
(SPEC eq. 5 with eq. 10).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from coexist._vec import norm
from coexist.depth.camera import Camera
from coexist.depth.filter import BackgroundModel
from coexist.depth.frame import DepthFrame
from coexist.depth.localizer import ContactPoint
from coexist.depth.virtual import VirtualRenderer
from coexist.errors import InputError, SimulationError, UnknownNameError
from coexist.experiments.runner import (
    FORCE_LEVER_TOL_M,
    RunSetup,
    joint_noise,
    kinect_noise,
    make_localizer,
    make_refiner,
    observer_model,
    prepare_run,
    refine_camera_candidates,
    torque_offset,
)
from coexist.observer import MomentumObserver, isolate_contact
from coexist.robot import RobotModel
from coexist.robot.mesh import triangle_normals
from coexist.sim.pushers import Pusher, PusherSpec, Waypoint
from coexist.sim.scenario import Scenario, load_scenario
from coexist.sim.sensors import SimulatedKinect
from coexist.sim.world import World, contact_centre

# obstacle -> (MuJoCo shape, size [m]): a box touching with its 18 x 14 cm face, and a hand,
# a capsule of radius 4 cm with 12 cm between its cap centres
OBSTACLES: dict[str, tuple[str, tuple[float, ...]]] = {
    "box": ("box", (0.09, 0.07, 0.05)),
    "hand": ("capsule", (0.04, 0.06)),
}
_PARK = (3.0, 3.0, 3.0)  # the pusher's place between trials, out of every view [m]
# the pusher: carriage mass [kg], its spring [N/m] and the soft mount of a hand [N/m]
_MASS, _STIFFNESS, _COMPLIANCE = 1.0, 400.0, 300.0


@dataclass(frozen=True)
class PressTrial:
    """One press at its end (after ``duration_s``).

    Attributes:
        link: the link the obstacle was pressed on.
        touched: the links MuJoCo reports in contact.
        q: (n,) measured configuration [rad].
        r: (n,) momentum observer residual [Nm].
        force: (3,) true total contact force on the robot, world [N].
        tau_ext: (n,) true external joint torque of MuJoCo's contacts [Nm].
        truth: (3,) force-weighted mean of all MuJoCo's contact positions, world [m].
        regions: each touched link's contact centre (the force-weighted mean of its contact
            positions), world [m]: a box across two links touches each in a region of its own
            (Remark 1), and the mean of both may lie off the arm.
        camera_point: (3,) the depth-space candidate that isolates the residual (the paper's
            point), world [m]; None when the camera gave no candidate.
        camera_link: its link.
        point: (3,) the refined point (depth image and residual), world [m]; the camera's
            where the refinement found no surface point or the scenario does not refine
            (``[localization] residual_refine = false``).
        point_link: its link.
        candidates: the camera's candidates (nearest first), where the refinement started.
        chosen: the index of the candidate that isolates the residual (-1: none).
    """

    link: str
    touched: tuple[str, ...]
    q: np.ndarray
    r: np.ndarray
    force: np.ndarray
    tau_ext: np.ndarray
    truth: np.ndarray
    regions: Mapping[str, np.ndarray]
    camera_point: np.ndarray | None
    camera_link: str | None
    point: np.ndarray | None
    point_link: str | None
    candidates: tuple[ContactPoint, ...] = ()
    chosen: int = -1

    @property
    def camera_error_m(self) -> float:
        """Distance of the camera's point from the nearest touched link's contact centre
        (:attr:`regions`) [m] (inf: no point)."""
        return self._error(self.camera_point)

    @property
    def error_m(self) -> float:
        """Distance of the refined point from the nearest touched link's contact centre
        (:attr:`regions`) [m] (inf: no point)."""
        return self._error(self.point)

    @property
    def mean_error_m(self) -> float:
        """Distance of the refined point from :attr:`truth`, the mean of all contacts [m]."""
        return float("inf") if self.point is None else float(norm(self.point - self.truth))

    @property
    def camera_link_right(self) -> bool:
        """The camera's point is on a touched link."""
        return self.camera_link in self.touched

    @property
    def link_right(self) -> bool:
        """The refined point is on a touched link."""
        return self.point_link in self.touched

    def _error(self, x: np.ndarray | None) -> float:
        if x is None:
            return float("inf")
        return min(float(norm(x - c)) for c in self.regions.values())


class SideOnPoints:
    """Random points of a link's real surface that the camera sees, and sees side-on.

    Args:
        robot: the robot's kinematics (the world's base pose).
        camera: the camera that must see the points.
        max_cos: largest ``|n . view|`` of a point's normal ``n`` and the viewing direction
            [-] (0.5: the surface at least 60 degrees from facing the camera).
    """

    def __init__(self, robot: RobotModel, camera: Camera, max_cos: float = 0.5) -> None:
        if not 0.0 < max_cos <= 1.0:
            raise InputError(f"max_cos must be in (0, 1], got {max_cos}")
        self.robot, self.camera, self.max_cos = robot, camera, float(max_cos)
        # visibility on the full, unpadded meshes; the points drawn from the same surfaces
        # (each link's triangles, all its meshes, in its frame)
        self.renderer = VirtualRenderer(robot, padding=0.0, cell=0.0)
        self._normals: dict[str, np.ndarray] = {}

    def draw(
        self, q: np.ndarray, link: str, rng: np.random.Generator, tries: int = 60
    ) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """Up to ``tries`` surface points of ``link`` at ``q`` [rad] (a random face, a random
        point of it), each yielded as (position (3,), outward normal (3,)) in the world [m]
        when the camera sees it side-on; the caller stops when one suits it."""
        tris = self.renderer.surface_triangles(link)  # (names the links that have any)
        normals = self._normals.get(link)
        if normals is None:
            normals = self._normals[link] = triangle_normals(tris)
        cam = self.camera
        w, h = cam.intrinsics.width, cam.intrinsics.height
        T = self.robot.link_pose(q, link)
        img = self.renderer.render(q, cam)
        surface, surface_id = img.surface, img.surface_id
        assert surface is not None and surface_id is not None  # rendered with its surface
        k = self.renderer.link_index[link]
        for _ in range(tries):
            f = rng.integers(len(tris))
            a, b = rng.random(2)
            if a + b > 1:
                a, b = 1 - a, 1 - b
            t = tris[f]
            p = T[:3, :3] @ (t[0] + a * (t[1] - t[0]) + b * (t[2] - t[0])) + T[:3, 3]
            n = T[:3, :3] @ normals[f]
            view = (p - cam.pose[:3, 3]) / np.linalg.norm(p - cam.pose[:3, 3])
            if abs(n @ view) > self.max_cos:
                continue  # seen side-on, so an obstacle there is beside the link in the image
            uvz = cam.project(p[None])[0]
            u, v = np.rint(uvz[:2]).astype(int).tolist()
            if not (0 <= u < w and 0 <= v < h):
                continue
            if surface_id[v, u] != k or abs(surface[v, u] - uvz[2]) > 0.01:
                continue  # that point of the link is hidden
            yield p, n


def obstacle_fits(
    kinect: SimulatedKinect,
    centre: np.ndarray,
    extent_m: float,
    bottom_m: float,
    penetration: Callable[[], float],
) -> bool:
    """Whether an obstacle placed (in the world ``kinect`` renders) with its centre at
    ``centre`` (3,) [m] is a fair trial: its centre inside the camera's image and not hidden
    behind the robot (the rendered depth there within ``extent_m`` + 1 cm of the centre's, its
    largest half-width [m]), its lowest point (``bottom_m`` below the centre [m]) 2 cm above
    the table, and ``penetration()``, its deepest penetration of the arm [m], at most 5 mm (a
    hand cannot be inside the arm, and MuJoCo's contacts of such an overlap are no ground
    truth)."""
    cam = kinect.camera
    w, h = cam.intrinsics.width, cam.intrinsics.height
    hu, hv, hz = cam.project(np.asarray(centre, dtype=float)[None])[0]
    if not (0 <= hu < w - 1 and 0 <= hv < h - 1):
        return False
    if abs(kinect.exact_depth()[round(hv), round(hu)] - hz) > extent_m + 0.01:
        return False  # hidden behind the robot
    if centre[2] - bottom_m < 0.02:
        return False  # in the table
    return penetration() <= 0.005


class _Press(Pusher):
    """A pusher aimed by the trial: a fixed target and force cap."""

    aim: tuple[tuple[float, float, float], float] = (_PARK, 1.0)

    def _target(self, world: World) -> tuple[tuple[float, float, float], float]:
        return self.aim


def run_press_trials(
    n_trials: int,
    obstacle: str = "box",
    scenario: str | Scenario = "paper",
    links: Sequence[str] | None = None,
    force_range: tuple[float, float] = (8.0, 30.0),
    seed: int = 0,
    duration_s: float = 0.8,
    max_attempts: int | None = None,
) -> list[PressTrial]:
    """``n_trials`` presses of ``obstacle`` (``"box"`` or ``"hand"``, :data:`OBSTACLES`) on the
    robot, camera, noise and localisation settings of ``scenario`` (a built-in name, a TOML
    path or a :class:`~coexist.sim.scenario.Scenario`: every camera's frame is localised, the
    candidates fused across cameras as Remark 3, the placements drawn for its first), on ``links``
    (default: the scenario's candidate links), seeded.

    A drawn placement is skipped where the obstacle would sink more than 5 mm into the arm,
    reach into the table, hide behind the robot, touch the arm before it presses, touch a
    non-candidate link, leave the arm touching anything else, or end with a contact force
    under half the drawn one (it slid off) or over 1.5 times it (wedged).

    Everything is prepared as a run of the scenario prepares it
    (:func:`~coexist.experiments.runner.prepare_run`): the simulated robot (its masses off the
    model by ``mass_spread``), the observer's identification (``observer.identify_s``), the
    contact-free calibration run that sets the refiner's ``sigma_r`` (unless the scenario gives
    ``refine_residual_std``), and the cameras as the localisation knows them (``pose_error``,
    ``fit_pose``); the world renders from the true ones.

    Raises:
        UnknownNameError: an unknown obstacle or link.
        InputError: ``n_trials`` < 1, a force range that is not ``0 < lo <= hi``, or
            ``duration_s`` under 0.1 s (the press would not have settled).
        SimulationError: fewer than ``n_trials`` placements in ``max_attempts`` (default
            ``60 n_trials``) draws.
    """
    if obstacle not in OBSTACLES:
        raise UnknownNameError("obstacle", obstacle, OBSTACLES)
    lo, hi = force_range
    if n_trials < 1 or not 0 < lo <= hi or not duration_s >= 0.1:
        raise InputError(
            f"n_trials must be >= 1, force_range 0 < lo <= hi [N] and duration_s >= 0.1 [s], "
            f"got {n_trials}, {force_range}, {duration_s}"
        )
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    shape, size = OBSTACLES[obstacle]
    setup = prepare_run(sc)
    # the carriage on its spring in series with the soft mount, critically damped: the press
    # settles (time constant about 80 ms) and the residual then equals the contact's torque
    k_series = 1.0 / (1.0 / _STIFFNESS + 1.0 / _COMPLIANCE)
    spec = PusherSpec(
        "press",
        shape,
        size,
        (Waypoint(0.0, _PARK),),
        mass=_MASS,
        stiffness=_STIFFNESS,
        damping=2.0 * np.sqrt(k_series * _MASS),
        compliance=_COMPLIANCE,
        max_force=1.5 * hi,
    )
    pusher = _Press(spec)
    with World(setup.world_description, cameras=setup.cameras, build_extra=pusher.build) as world:
        pusher.attach(world)
        return _Trials(world, pusher, sc, setup, obstacle, seed).run(
            n_trials, links, force_range, duration_s, max_attempts or 60 * n_trials
        )


class _Trials:
    """The state shared by one batch of press trials (one world and its cameras)."""

    def __init__(
        self,
        world: World,
        pusher: _Press,
        sc: Scenario,
        setup: RunSetup,
        obstacle: str,
        seed: int,
    ) -> None:
        self.world, self.pusher, self.sc, self.setup = world, pusher, sc, setup
        m = world.model
        self.geom = m.geom(pusher.geom_name).id
        joints = [f"press/slide{i}" for i in range(3)] + [f"press/soft{i}" for i in range(3)]
        self.qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in joints])
        self.vadr = np.array([m.jnt_dofadr[m.joint(j).id] for j in joints])
        self.robot_geoms = [g for g in range(m.ngeom) if m.geom(g).name.startswith("robot/")]
        shape, size = OBSTACLES[obstacle]
        # the obstacle's centre from its touching end along its axis, its largest half-width
        # (how far its visible surface may lie from the centre's depth), how far it may reach
        # below its centre [m]
        if shape == "box":
            self.reach, self.extent, self.bottom = size[2], size[0], float(np.linalg.norm(size))
        else:
            self.reach, self.extent, self.bottom = size[0] + size[1], size[0], size[0] + size[1]
        self.rng = np.random.default_rng(seed)
        self.seed = seed
        self.cam = world.cameras[0]
        # one sensor per camera, each with its own noise stream; the first is the one the
        # placements are drawn for (seen side-on, the obstacle in view)
        self.kinects = [
            SimulatedKinect(world, c, noise=kinect_noise(sc), seed=seed + 1 + 1000 * i)
            for i, c in enumerate(world.cameras)
        ]
        self.kinect = self.kinects[0]
        # the observer's, the localizer's and the refiner's robot: the model, which the world
        # may not be (mass_spread)
        self.model = RobotModel(setup.description, base_pose=world.robot.base_pose)
        self.localizer = make_localizer(sc, self.model)
        if sc.localization.background:  # the empty scene: the pusher parked, the robot hidden
            for k, known in zip(self.kinects, setup.known_cameras, strict=True):
                self.localizer.filter_.set_background(BackgroundModel(k.background().depth, known))
        self.refiner = make_refiner(sc, self.model, setup.residual_std)
        self.points = SideOnPoints(world.robot, self.cam)

    def close(self) -> None:
        for k in self.kinects:
            k.close()

    def _put(self, centre: np.ndarray, normal: np.ndarray) -> None:
        """The obstacle at rest at ``centre`` [m], its z axis (a box's face normal, a capsule's
        axis) along ``normal``: its touching end (a face, a cap) faces the surface."""
        w = self.world
        quat = np.zeros(4)
        mujoco.mju_quatZ2Vec(quat, normal)
        w.model.geom_quat[self.geom] = quat
        w.data.qpos[self.qadr] = np.concatenate([centre - np.array(_PARK), np.zeros(3)])
        w.data.qvel[self.vadr] = 0.0
        mujoco.mj_forward(w.model, w.data)

    def _penetration(self) -> float:
        m, d, ft = self.world.model, self.world.data, np.zeros(6)
        dist = min(mujoco.mj_geomDistance(m, d, self.geom, g, 0.05, ft) for g in self.robot_geoms)
        return max(-dist, 0.0)

    def _place(self, q: np.ndarray, link: str) -> tuple[np.ndarray, np.ndarray] | None:
        """A side-on point of ``link`` where the obstacle fits, with its normal."""
        for p, n in self.points.draw(q, link, self.rng):
            c = p + n * (self.reach - 0.002)  # pressed 2 mm in
            self._put(c, n)
            if obstacle_fits(self.kinect, c, self.extent, self.bottom, self._penetration):
                return p, n
        return None

    def run(
        self,
        n_trials: int,
        links: Sequence[str] | None,
        force_range: tuple[float, float],
        duration_s: float,
        max_attempts: int,
    ) -> list[PressTrial]:
        try:
            cands = tuple(links) if links is not None else tuple(self.localizer.candidate_links)
            for link in cands:
                if link not in self.localizer.candidate_links:
                    raise UnknownNameError("candidate link", link, self.localizer.candidate_links)
            out: list[PressTrial] = []
            attempts = 0
            while len(out) < n_trials:
                if attempts >= max_attempts:
                    raise SimulationError(
                        f"only {len(out)} of {n_trials} press placements in {attempts} draws: "
                        "raise max_attempts, or press where the obstacle fits (fewer or other "
                        "links, a smaller obstacle; a draw is rejected where it would sink into "
                        "the arm, hide behind it or reach into the table)"
                    )
                attempts += 1
                trial = self._trial(cands, force_range, duration_s, attempts)
                if trial is not None:
                    out.append(trial)
            return out
        finally:
            self.close()

    def _trial(
        self,
        links: Sequence[str],
        force_range: tuple[float, float],
        duration_s: float,
        attempt: int,
    ) -> PressTrial | None:
        w, sc, model = self.world, self.sc, self.model
        q = w.robot.random_configuration(self.rng, 0.2)
        w.reset(q)
        link = links[int(self.rng.integers(len(links)))]
        placed = self._place(q, link)
        if placed is None:
            return None
        p, n = placed
        force_n = float(self.rng.uniform(*force_range))
        w.reset(q)
        self._put(p + n * (self.reach + 0.02), n)  # 2 cm off, then pressed
        if w.contacts():
            return None  # touching the arm elsewhere before it presses
        # the carriage's target where its spring and the soft mount in series hold about
        # force_n at rest (the arm yields a little under its joint impedance); the cap, 1.5
        # times that, only limits the approach
        inside = force_n * (1.0 / _STIFFNESS + 1.0 / _COMPLIANCE) - self.reach
        cap = 1.5 * force_n
        self.pusher.aim = (tuple((p - inside * n).tolist()), cap)  # type: ignore[assignment]
        try:
            ident = self.setup.identification
            obs = MomentumObserver(
                observer_model(model, ident),
                sc.observer.gain,
                torque_offset=torque_offset(ident),
                torque_sampling="mean",
            )
            sampler = joint_noise(sc).sampler(model.n, self.seed * 100_003 + attempt)
            dt = w.config.fri.control_period_s
            s, r = None, np.zeros(model.n)
            for _ in range(int(round(duration_s / dt))):
                w.step_control_period()
                s = sampler(w.joint_state())
                r = obs.step(s.q, s.dq, s.tau, dt)
            assert s is not None
            cs = w.contacts()
            if not cs or any(c.other != self.pusher.spec.name for c in cs):
                return None  # no touch, or the arm on the table
            touched = tuple(sorted({c.link for c in cs}))
            force = np.sum([c.force for c in cs], axis=0)
            if not set(touched) <= set(self.localizer.candidate_links):
                return None
            if not 0.5 * force_n <= norm(force) <= cap:
                return None  # slid off (or held by its edge), or wedged
            truth = contact_centre(cs)
            regions = {k: contact_centre([c for c in cs if c.link == k]) for k in touched}
            tau_ext = w.external_torque()
            # each frame as the localisation knows its camera (the scenario's pose error)
            frames = [
                DepthFrame(f.t, f.depth, known)
                for f, known in zip(
                    (k.capture() for k in self.kinects), self.setup.known_cameras, strict=True
                )
            ]
            res = self.localizer.localize(s.q, frames)
        finally:
            self.pusher.aim = (_PARK, 1.0)
        cam_pt = cam_link = pt = pt_link = None
        chosen = -1
        if res.points:
            now = [c.position for c in res.points]
            Js = [c.jacobian for c in res.points]
            iso = isolate_contact(Js, r, atol=FORCE_LEVER_TOL_M)
            chosen = iso.chosen
            cam_pt, cam_link = now[chosen], res.points[chosen].link
            ref = None
            if sc.localization.residual_refine:  # else a run keeps the camera's point
                ref, _ = refine_camera_candidates(self.refiner, sc, s.q, r, res.points, now, chosen)
            pt, pt_link = (cam_pt, cam_link) if ref is None else (ref.position, ref.link)
        return PressTrial(
            link,
            touched,
            s.q.copy(),
            r.copy(),
            force,
            tau_ext,
            truth,
            regions,
            cam_pt,
            cam_link,
            pt,
            pt_link,
            tuple(res.points),
            chosen,
        )
