"""The multi-rate runner: the whole system in the simulated world, deterministic for a seed.

Rates (paper Sec. V): physics 1 kHz; observer, force estimation and control 200 Hz; depth frames
at the camera rate (Kinect V2: 30 Hz), each filtered at the joint configuration of its own
timestamp (joint history); contact point estimation at ``localization.rate_hz`` (>= 170 Hz),
re-rendering the virtual robot at the current ``q`` against the last filtered frame, while the
residual detects a contact (``localization.when = "contact"``, the default) or at every tick
(``"always"``: also the robot-obstacle distance before a touch). Depth frames are made on a
vision thread per camera (:class:`~coexist.experiments.vision.VisionPipeline`, one frame period
of latency) and the contact points on a thread of their own, one control period behind the loop
(:class:`~coexist.experiments.contact_worker.ContactWorker`).

Contact point (each control period while the residual detects a contact): the localizer's
candidates, carried by their links to the current ``q``; the one whose ``J_c^T`` explains the
residual (:func:`~coexist.observer.isolate_contact`); then, beyond the paper and unless
``[localization] residual_refine = false``, the surface point that best explains the residual
near one of the three nearest candidates, each a prior of its own
(:class:`~coexist.observer.ContactRefiner`; the cheapest wins). A refined point that leaves at
most 5 % of ``|r|`` unexplained is a fresh point for the controller even while the camera sees
nothing near the arm (the controller's safe stop is for a contact without a trustworthy
``J_c``). The force is SPEC eq. 5 at that point, from the same residual or, with
``[observer] force_gain``, from a second observer's faster one.

Everything runs in one process and in simulated time, so results do not depend on the host's
speed; wall-clock timings of each stage are measured and reported alongside.
"""

from __future__ import annotations

import math
import signal
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol

import mujoco
import numpy as np

from coexist._vec import norm
from coexist.control.contact_controller import ContactController, ContactInput, ControlState
from coexist.control.controller_config import ControllerConfig
from coexist.control.inverse_kinematics import position_ik
from coexist.control.trajectory import Hexagon, PointToPoint, Trajectory, Waypoints
from coexist.depth.camera import KINECT_V2, Camera, look_at
from coexist.depth.frame import DepthFrame
from coexist.depth.localizer import ContactLocalizer, ContactPoint
from coexist.depth.sync import JointHistory
from coexist.errors import CoexistError, ConfigError, InputError
from coexist.experiments.contact_worker import ContactWorker
from coexist.experiments.vision import VisionPipeline
from coexist.logs import differentiate
from coexist.observer import (
    CollisionDetector,
    ContactRefiner,
    InertiaErrorBound,
    LinkSwitchTest,
    MomentumObserver,
    Refinement,
    complete_along_normal,
    estimate_force,
    isolate_contact,
)
from coexist.observer.contact_refiner import DEFAULT_RESIDUAL_STD_NM
from coexist.robot import RobotModel, load_description
from coexist.robot.description import RobotDescription
from coexist.robot.identification import (
    ExcitationTrajectory,
    Identification,
    identify_inertial_parameters,
)
from coexist.robot.mismatch import scale_link_masses
from coexist.sim.noise import JointNoise
from coexist.sim.pushers import LinkPusher, PusherSpec, Waypoint
from coexist.sim.scenario import Scenario, check_duration
from coexist.sim.sensors import KinectNoise, SimulatedKinect
from coexist.sim.world import World, WorldConfig, contact_centre, contact_weights

STATE_CODES = {s: i for i, s in enumerate(ControlState)}
#: singular values of J_c^T below this [m] count as unobservable directions of the force
FORCE_LEVER_TOL_M = 0.02
#: a refined point that leaves at most this fraction of |r| unexplained is a fresh point [-]
REFINE_FRESH_REL = 0.05
#: the camera's nearest candidates the refiner starts from, each a prior of its own
REFINE_PRIORS = 3
#: lowest residual noise the refiner is given [Nm]: in contact the residual errs by more than
#: its contact-free spread (its lag while the touch moves, the model at the contact), which
#: noise-free joint sensors would put near 0. ``paper`` with every joint noise 0 (sigma_r 0.01
#: from its calibration): 4.2 cm / 78 % link accuracy and a safe stop; at 0.05 Nm 0.92 cm /
#: 95 % (docs/measurements.md); every built-in scenario calibrates over it (0.08-0.11 Nm)
RESIDUAL_STD_FLOOR_NM = 0.05


def prior_order(n: int, chosen: int, max_priors: int = REFINE_PRIORS) -> list[int]:
    """Indices of the camera's ``n`` candidates (nearest first) the refinement starts from:
    the isolated one, ``chosen``, then the nearest others, ``max_priors`` in all."""
    return [chosen, *(i for i in range(n) if i != chosen)][:max_priors]


def _candidate_distances(
    distances: Sequence[float] | np.ndarray, direct_distances: Sequence[float] | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The camera candidates' (k,) depth-space and direct distances [m], checked alike."""
    d = np.asarray(distances, dtype=float)
    dd = np.asarray(direct_distances, dtype=float)
    if d.shape != dd.shape or d.ndim != 1:
        raise InputError(
            f"one distance and one direct distance per candidate, got {d.shape}, {dd.shape}"
        )
    return d, dd


def camera_saw_touch(
    point: np.ndarray, positions: Sequence[np.ndarray], distances: Sequence[float], gap: float
) -> bool:
    """Whether one camera candidate (its position now (3,) [m] and its depth-space distance
    [m]) lies within ``gap`` [m] of ``point`` and had the obstacle within ``gap`` of the arm
    there: a camera saw the touch at the point. ``gap`` 0: always True. The candidates are
    every camera's (:func:`seen_candidates`): with two cameras the fused candidate of a link
    may be the one that sees the touch from further off."""
    if gap <= 0.0:
        return True
    return any(
        d <= gap and norm(point - x) <= gap for x, d in zip(positions, distances, strict=True)
    )


def seen_candidates(
    model: RobotModel,
    q: np.ndarray,
    points: Sequence[ContactPoint],
    now: Sequence[np.ndarray],
    fused_local: Sequence[Sequence[np.ndarray]],
) -> tuple[list[np.ndarray], list[float]]:
    """Every camera candidate at ``q`` [rad]: ``points`` (at ``now``, (3,) each [m]) and the
    candidates fused into each (``ContactPoint.fused``, at ``fused_local``: their positions in
    their link's frame [m]), with their depth-space distances [m]."""
    positions, distances = list(now), [p.distance for p in points]
    for p, local in zip(points, fused_local, strict=True):
        for f, x in zip(p.fused, local, strict=True):
            positions.append(_to_world(model, q, f.link, x))
            distances.append(f.distance)
    return positions, distances


def camera_prior_costs(
    distances: Sequence[float] | np.ndarray,
    direct_distances: Sequence[float] | np.ndarray,
    std_m: float,
) -> np.ndarray:
    """The camera's evidence against each of its candidates as a prior cost [-] (0 for the
    best supported): ``(d^2 + (d_direct - min d_direct)^2) / std_m^2`` with ``d`` the
    depth-space distance [m] (0 once the obstacle reaches the padding) and ``d_direct`` the
    distance without the occlusion rule [m] (:class:`~coexist.depth.ContactPoint`). Where the
    residual explains two candidates alike (a force through the axis of the joint between
    their links), the one the image supports better is the touch; where the camera cannot
    see the touch, its candidates are all at distance 0 and this cost is about even.
    ``std_m`` 0: no costs."""
    d, dd = _candidate_distances(distances, direct_distances)
    if std_m <= 0 or d.size == 0:
        return np.zeros(d.shape)
    return (d**2 + (dd - dd.min()) ** 2) / std_m**2


def camera_prior_stds(
    distances: Sequence[float] | np.ndarray,
    direct_distances: Sequence[float] | np.ndarray,
    std_m: float,
    gap_scale: float,
) -> np.ndarray:
    """Each camera candidate's spread as a prior of the refinement [m]:
    ``sqrt(std_m^2 + (gap_scale * max(d, d_direct))^2)`` with ``d`` its depth-space distance
    and ``d_direct`` its distance without the occlusion rule [m]
    (:class:`~coexist.depth.ContactPoint`). A candidate the obstacle reaches locates the touch
    to within ``std_m``; one whose obstacle stays ``d`` from it while the residual detects a
    contact sees only the obstacle's nearest visible part, and the hidden touch may lie about
    ``d`` further. ``gap_scale`` 0: ``std_m`` for every candidate."""
    d, dd = _candidate_distances(distances, direct_distances)
    if not (std_m > 0 and gap_scale >= 0):
        raise InputError(f"std_m must be > 0 and gap_scale >= 0, got {std_m}, {gap_scale}")
    return np.hypot(std_m, gap_scale * np.maximum(d, dd))


def refine_from_candidates(
    refiner: ContactRefiner,
    q: np.ndarray,
    r: np.ndarray,
    points: Sequence[np.ndarray],
    links: Sequence[str],
    chosen: int,
    max_priors: int = REFINE_PRIORS,
    stay_on: str | None = None,
    previous: np.ndarray | None = None,
    switch_test: LinkSwitchTest | None = None,
    camera_costs: Sequence[float] | np.ndarray | None = None,
    camera_stds: Sequence[float] | np.ndarray | None = None,
) -> tuple[Refinement | None, float]:
    """The refinement that best explains the residual ``r`` [Nm] at ``q`` [rad] from the
    camera's candidate points (world [m], nearest first) on ``links``, and the seconds spent.

    Each candidate is a prior of its own, all alike (Remark 1: the camera may see several;
    the one that isolates the residual, ``chosen``, and the nearest others, up to
    ``max_priors``); the cheapest refinement wins. None when no candidate has a surface near
    it. (Making the others pay the refiner's ``other_link_cost`` was measured worse: 5.7 against
    3.3 cm in ``lwr4p_front``, the same within a point elsewhere; so was refining from the
    isolated candidate alone whenever it explains all but 10-20 % of the residual: link
    accuracy 91 -> 83 % in ``lwr4p_front`` over two seeds, the ``paper`` force error 14 -> 17 %;
    and keeping the isolated candidate's refinement unless another beats it by one cost unit,
    replayed on seven logs: ``paper`` +1.8, +2.1, +2.4 points of link accuracy, ``panda`` +2.2,
    ``paper`` with a second camera +2.6, but ``lwr4p_front`` -1.8, -2.4: the near-ties it
    settles favour the camera's link at a touch's onset in ``paper`` and the other candidate's
    mid-push in ``lwr4p_front``.)
    ``stay_on``: the link of the same contact at the previous refinement (leaving it costs the
    refiner's ``switch_cost``); ``previous``: that refinement's point carried to ``q`` (the
    refiner's ``track_std_m``); ``switch_test``: the contact's link test (the scenario's
    ``refine_switch_evidence``), updated by the refinement; ``camera_costs``: one prior cost
    per candidate (:func:`camera_prior_costs`; None: none); ``camera_stds``: one prior spread
    per candidate [m] (:func:`camera_prior_stds`; None: the refiner's ``prior_std_m``)."""
    order = prior_order(len(points), chosen, max_priors)
    pts, lks = [points[i] for i in order], [links[i] for i in order]
    costs = None if camera_costs is None else [float(camera_costs[i]) for i in order]
    stds = None if camera_stds is None else [float(camera_stds[i]) for i in order]
    ref = refiner.refine_any(q, r, pts, lks, stay_on, previous, switch_test, costs, stds)
    return ref, 0.0 if ref is None else ref.seconds


def refine_camera_candidates(
    refiner: ContactRefiner,
    sc: Scenario,
    q: np.ndarray,
    r: np.ndarray,
    points: Sequence[ContactPoint],
    positions: Sequence[np.ndarray],
    chosen: int,
    stay_on: str | None = None,
    previous: np.ndarray | None = None,
    switch_test: LinkSwitchTest | None = None,
) -> tuple[Refinement | None, float]:
    """:func:`refine_from_candidates` as a run of ``sc`` calls it: the camera's candidates
    ``points`` (nearest first; ``positions``: their points where they are at ``q`` [rad],
    world [m]) weighed by :func:`camera_prior_costs` and :func:`camera_prior_stds` with the
    scenario's ``[localization]`` settings; ``chosen``: the candidate that isolates the
    residual ``r`` [Nm] (:func:`~coexist.observer.isolate_contact`)."""
    lc = sc.localization
    dists = [p.distance for p in points]
    directs = [p.direct_distance for p in points]
    return refine_from_candidates(
        refiner,
        q,
        r,
        positions,
        [p.link for p in points],
        chosen,
        stay_on=stay_on,
        previous=previous,
        switch_test=switch_test,
        camera_costs=camera_prior_costs(dists, directs, lc.refine_camera_std),
        camera_stds=camera_prior_stds(
            dists, directs, lc.refine_prior_std, lc.refine_prior_gap_scale
        ),
    )


def make_localizer(
    sc: Scenario,
    model: RobotModel,
    backend: str | None = None,
    history: JointHistory | None = None,
) -> ContactLocalizer:
    """The contact localizer a run of ``sc`` uses on ``model``: the scenario's candidate
    links and ``[localization]`` padding, cell, ``rho`` and tie-break; ``backend`` None: the
    fastest available; ``history``: the joint history frames are synchronised against."""
    lc = sc.localization
    return ContactLocalizer(
        model,
        candidate_links=sc.robot.contact_links,
        padding=lc.padding,
        cell=lc.cell,
        rho=lc.rho,
        backend=backend,
        history=history,
        tie_padding=lc.tie_padding if lc.tie_break else None,
    )


def _to_link(model: RobotModel, q: np.ndarray, link: str, x: np.ndarray) -> np.ndarray:
    """World point ``x`` [m] in ``link``'s frame at ``q``."""
    T = model.link_pose(q, link)
    return T[:3, :3].T @ (np.asarray(x, dtype=float) - T[:3, 3])


def _to_world(model: RobotModel, q: np.ndarray, link: str, x: np.ndarray) -> np.ndarray:
    """Link-frame point ``x`` [m] in the world at ``q``."""
    T = model.link_pose(q, link)
    return T[:3, :3] @ x + T[:3, 3]


def make_trajectory(sc: Scenario) -> Trajectory:
    """The end-effector path of ``sc.task``.

    Raises:
        ConfigError: the path's parameters are out of range (named with ``task.``).
    """
    task = sc.task
    try:
        if task.type == "hexagon":
            return Hexagon(task.center, task.radius, task.speed)
        if task.type == "waypoints":
            return Waypoints(task.points, task.speed, closed=task.closed)
        return PointToPoint(task.points[0], task.points[-1], task.duration)
    except CoexistError as exc:  # the trajectories' own checks, without the key's name
        raise ConfigError(f"task ({task.type}): {exc}") from exc


def make_cameras(sc: Scenario) -> list[Camera]:
    cams = []
    for c in sc.cameras:
        intr = KINECT_V2 if c.width is None else KINECT_V2.scaled(c.width, int(c.height or 0))
        pose = look_at(c.eye, c.target, c.up) if c.pose is None else np.array(c.pose, dtype=float)
        cams.append(Camera(intr, pose, c.name))
    return cams


def kinect_noise(sc: Scenario) -> KinectNoise:
    """The depth cameras' noise model of ``sc`` (``[noise] depth``: the Kinect's, else none)."""
    return KinectNoise() if sc.noise.depth else KinectNoise.off()


def believed_cameras(
    sc: Scenario,
    cams: Sequence[Camera],
    world_desc: RobotDescription,
    desc: RobotDescription,
    q0: np.ndarray,
) -> tuple[list[Camera], list[dict[str, Any]]]:
    """The cameras as the localisation knows them: each true camera of ``cams`` moved by its
    ``pose_error`` (a calibration error), then, with ``fit_pose``, refined by
    :func:`coexist.depth.camera_pose_fit.fit_camera_pose` from ``fit_views`` frames of the
    robot shown at configurations around ``q0`` [rad] (as one calibrates a real cell: the robot
    moved to a few postures in front of the camera, nothing else near it). Also, per camera,
    the believed pose's error against the true one, before and after the fit."""
    from coexist.depth.camera_pose_fit import fit_camera_pose, perturb_pose, pose_distance

    out, info = [], []
    views: dict[str, tuple[list[DepthFrame], list[np.ndarray]]] = {}
    # the robot where the run's world puts it (the fit renders the nominal model there)
    model = RobotModel(desc, base_pose=WorldConfig().base_pose())
    if any(c.fit_pose for c in sc.cameras):
        rng = np.random.default_rng(sc.seed + 2000)
        noise = kinect_noise(sc)
        with World(world_desc, WorldConfig(), cameras=list(cams), q0=q0) as world:
            for c in sc.cameras:
                if not c.fit_pose:
                    continue
                kinect = SimulatedKinect(world, c.name, noise=noise, seed=sc.seed + 3000)
                frames, qs = [], []
                for _ in range(c.fit_views):
                    q = np.clip(
                        q0 + rng.uniform(-0.3, 0.3, len(q0)),
                        model.q_min + 1e-3,
                        model.q_max - 1e-3,
                    )
                    world.set_qpos(q)
                    frames.append(kinect.capture())
                    qs.append(q)
                kinect.close()
                views[c.name] = frames, qs
    for c, cam in zip(sc.cameras, cams, strict=True):
        believed = cam  # (no error: the very pose, not one re-orthonormalised)
        if any(c.pose_error):
            pose = perturb_pose(cam.pose, np.array(c.pose_error, dtype=float))
            believed = Camera(cam.intrinsics, pose, cam.name)
        entry: dict[str, Any] = {"name": cam.name, "fitted": c.fit_pose}
        err = pose_distance(believed.pose, cam.pose)
        entry["initial_error_m"], entry["initial_error_rad"] = err
        if c.name in views:
            frames, qs = views[c.name]
            fit = fit_camera_pose(model, frames, qs, believed)
            believed = fit.camera
            entry["fit_iou"] = [float(v) for v in fit.iou]
            entry["fit_seconds"] = fit.seconds
        entry["error_m"], entry["error_rad"] = pose_distance(believed.pose, cam.pose)
        out.append(believed)
        info.append(entry)
    return out, info


def make_pushers(sc: Scenario, model: RobotModel) -> list[LinkPusher]:
    pushers = []
    for i, p in enumerate(sc.pushers):
        for j, push in enumerate(p.pushes):
            if push.link not in model.link_names:
                raise ConfigError(
                    f"pushers[{i}].pushes[{j}].link: unknown link {push.link!r}; "
                    f"available links: {', '.join(model.link_names)}"
                )
        spec = PusherSpec(
            p.name,
            p.shape,
            p.size,
            (Waypoint(0.0, p.park),),
            axis=p.axis,
            mass=p.mass,
            stiffness=p.stiffness,
            damping=p.damping,
            max_force=p.max_force,
            friction=p.friction,
            contact_timeconst=p.contact_timeconst,
        )
        pushers.append(LinkPusher(spec, np.array(p.park), p.pushes))
    return pushers


def start_posture(sc: Scenario, model: RobotModel, traj: Trajectory) -> np.ndarray:
    if sc.robot.q0 is not None:
        q0 = model.check_q(np.array(sc.robot.q0), "robot.q0")
        out = np.flatnonzero((q0 < model.q_min) | (q0 > model.q_max))
        if out.size:
            j = int(out[0])
            raise ConfigError(
                f"robot.q0: joint {j + 1} ({model.joint_names[j]}) = {q0[j]:.3f} rad is outside "
                f"its limits [{model.q_min[j]:.3f}, {model.q_max[j]:.3f}] rad"
            )
        return q0
    if sc.robot.q_guess is None:
        # elbow up, arm reaching towards -x (the task side), within the limits; joints past
        # the seventh (a gripper's) at the middle of their range
        q_guess = model.posture(np.array([0.0, 0.5, 0.0, -1.5, 0.0, 0.9, 0.0]), margin=0.05)
    else:  # its own error (a wrong length), not "the path is out of reach"
        q_guess = model.check_q(np.asarray(sc.robot.q_guess, dtype=float), "robot.q_guess")
    x0 = traj.position(0.0)
    try:
        return position_ik(model, x0, q_guess)
    except InputError as exc:
        raise ConfigError(
            f"task: the path starts at {np.round(x0, 3).tolist()} [m], which robot {model.name} "
            f"does not reach from robot.q_guess {np.round(q_guess, 3).tolist()} ({exc}); move "
            f"the path into its workspace, or give robot.q_guess or robot.q0"
        ) from exc


class Progress:
    """A small progress bar on stderr (no dependency), quiet when not a terminal."""

    def __init__(self, total: float, label: str, enabled: bool | None = None) -> None:
        self.total, self.label = total, label
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self._last = -1

    def update(self, t: float, extra: str = "") -> None:
        if not self.enabled:
            return
        pct = int(100 * t / self.total)
        if pct != self._last:
            self._last = pct
            bar = "#" * (pct // 4) + "." * (25 - pct // 4)
            sys.stderr.write(f"\r{self.label} [{bar}] {pct:3d}% t={t:6.2f} s {extra:20s}")
            sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


@dataclass
class RunLog:
    """Every signal of a run, one row per control tick (200 Hz). Arrays after :meth:`arrays`."""

    rows: dict[str, list[Any]] = field(default_factory=dict)

    def add(self, **values: Any) -> None:
        for k, v in values.items():
            self.rows.setdefault(k, []).append(v)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.rows.items()}


@dataclass
class RunResult:
    scenario: Scenario
    log: dict[str, np.ndarray]
    thresholds: np.ndarray
    wall_s: float
    contact_ms: list[float]
    control_ms: list[float]
    snapshots: list[dict[str, Any]]
    link_names: tuple[str, ...]
    #: the refiner's residual noise sigma_r [Nm] (one value or one per joint); None: no refiner
    refine_residual_std: np.ndarray | None = None
    #: wall time of the kernels' warm-up before the timed loop [s]
    warm_up_s: float = 0.0
    #: per camera: the localisation's pose error against the true one, before and after the
    #: fit (``believed_cameras``)
    cameras: list[dict[str, Any]] = field(default_factory=list)
    #: the simulated time the run was stopped at [s] (Ctrl-C, or ``stop``), its log holding
    #: every tick until then; None: it ran its whole duration
    stopped_at_s: float | None = None
    #: the observers' model identification before the calibration (``[observer]
    #: identify_s``); None: the model as described
    identification: Identification | None = None
    #: the links the localisation may report (the paper leaves out links 1-2); empty: unknown
    candidate_links: tuple[str, ...] = ()


def _force_observer(
    sc: Scenario, model: RobotModel, torque_offset: np.ndarray | None = None
) -> MomentumObserver | None:
    """The observer of ``observer.force_gain`` whose residual the force estimate uses (None:
    the force comes from the detection's residual)."""
    g = sc.observer.force_gain
    if g is None or g == sc.observer.gain:
        return None
    return MomentumObserver(model, g, torque_offset=torque_offset, torque_sampling="mean")


#: gain of the joint-space tracking of the identification's excitation [1/s]
EXCITATION_TRACKING_GAIN = 5.0


def identify_model(
    sc: Scenario, desc: RobotDescription, world_desc: RobotDescription, q0: np.ndarray
) -> Identification | None:
    """Move the arm contact-free through an excitation about ``q0`` for
    ``observer.identify_s`` and fit the observer's model to it (None when it is 0).

    Raises:
        ConfigError: the excitation touches something (the table or the floor; this world
            has no pushers): ``observer.identify_amplitude`` is too large for this posture.
    """
    oc = sc.observer
    if oc.identify_s <= 0:
        return None
    with World(world_desc, WorldConfig(), cameras=[], q0=q0) as world:
        model = RobotModel(desc, base_pose=world.robot.base_pose)
        ex = ExcitationTrajectory(
            q0, oc.identify_s, oc.identify_amplitude, model.q_min, model.q_max, seed=sc.seed
        )
        nz = joint_noise(sc).sampler(model.n, sc.seed + 2000)
        dt = world.config.fri.control_period_s
        states = []
        for _ in range(int(round(oc.identify_s / dt)) + 1):
            s = nz(world.joint_state())
            states.append(s)
            touching = world.contacts()
            if touching:
                c = touching[0]
                raise ConfigError(
                    f"observer.identify_amplitude: the identification's excitation "
                    f"({oc.identify_amplitude} rad) makes {c.link} touch {c.other!r} at "
                    f"t = {s.t:.2f} s; lower it or start from another posture"
                )
            q_ref, dq_ref = ex(s.t)
            world.command_velocity(dq_ref + EXCITATION_TRACKING_GAIN * (q_ref - s.q))
            world.step_control_period()
    t = np.array([s.t for s in states])
    q = np.array([s.q for s in states])
    dq = np.array([s.dq for s in states])
    tau = np.array([s.tau for s in states])
    ddq = differentiate(t, dq)

    # each sample's torque is the mean over the period before it (World.joint_state): pair
    # it with the motion at that period's middle
    def mid(x: np.ndarray) -> np.ndarray:
        return 0.5 * (x[1:] + x[:-1])

    return identify_inertial_parameters(
        model, mid(q), mid(dq), mid(ddq), tau[1:], prior_rel=oc.identify_prior, every=2
    )


def observer_model(model: RobotModel, identification: Identification | None) -> RobotModel:
    """The model the observers use: ``model``, or it corrected by ``identification``."""
    return model if identification is None else identification.apply(model)


def calibrate_thresholds(
    sc: Scenario,
    desc: RobotDescription,
    world_desc: RobotDescription,
    q0: np.ndarray,
    identification: Identification | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Run the task contact-free for ``observer.calibration_s``; the detection thresholds
    [Nm] (n,) set from it, and the residual's standard deviation there [Nm] (n,) (None when
    the scenario gives the thresholds and no run is made). ``identification``: the observer's
    model and torque offset corrected by it (:func:`identify_model`)."""
    oc = sc.observer
    if oc.thresholds is not None:
        return np.array(oc.thresholds, dtype=float), None
    with World(world_desc, WorldConfig(), cameras=[], q0=q0) as world:
        model = RobotModel(desc, base_pose=world.robot.base_pose)
        ctrl = _controller(sc, model, make_trajectory(sc))
        obs = MomentumObserver(
            observer_model(model, identification),
            oc.gain,
            torque_offset=torque_offset(identification),
            torque_sampling="mean",
        )
        nz = joint_noise(sc).sampler(model.n, sc.seed + 1000)
        dt = world.config.fri.control_period_s
        zero = ContactInput(np.zeros(3), None, None, False, None)
        rmax = np.zeros(model.n)
        rs = []
        for k in range(int(round(oc.calibration_s / dt))):
            world.step_control_period()
            s = nz(world.joint_state())
            r = obs.step(s.q, s.dq, s.tau, dt)
            if k * dt > 0.2:  # past the start-up transient
                np.maximum(rmax, np.abs(r), out=rmax)
                rs.append(r.copy())
            world.command_velocity(ctrl.step(s.t, s.q, zero).dq)
    std = np.std(rs, axis=0) if rs else None
    return oc.margin * rmax + oc.floor, std


def refiner_residual_std(sc: Scenario, calibrated_std: np.ndarray | None) -> float | np.ndarray:
    """The refiner's residual noise ``sigma_r`` [Nm]: the scenario's value, else
    ``refine_residual_scale`` times the calibration run's residual spread (the RMS over the
    joints of each joint's standard deviation: in contact the residual lags the force and the
    arm moves faster than in the contact-free run), else the refiner's default.

    One value for all joints: weighting each joint by its own contact-free spread (which
    trusts the quiet wrist joints most) was measured worse, 5-7 cm against about 2 cm on the
    ``paper`` logs."""
    lc = sc.localization
    if lc.refine_residual_std is not None:
        return np.asarray(lc.refine_residual_std, dtype=float)
    if calibrated_std is None:
        return DEFAULT_RESIDUAL_STD_NM
    rms = float(np.sqrt(np.mean(np.square(calibrated_std))))
    return max(lc.refine_residual_scale * rms, RESIDUAL_STD_FLOOR_NM)


def make_switch_test(sc: Scenario) -> LinkSwitchTest | None:
    """The link test of a run of ``sc`` (``[localization] refine_switch_evidence``; None when
    it is 0 or the residual refinement is off)."""
    lc = sc.localization
    if not lc.residual_refine or lc.refine_switch_evidence <= 0:
        return None
    return LinkSwitchTest(lc.refine_switch_evidence)


def make_refiner(
    sc: Scenario, model: RobotModel, calibrated_std: np.ndarray | None = None, **overrides: Any
) -> ContactRefiner:
    """The refiner a run of ``sc`` uses on ``model``: the scenario's links and
    ``[localization]`` settings, ``sigma_r`` from :func:`refiner_residual_std`, and
    ``overrides`` of the refiner's arguments.

    Raises:
        ConfigError: a per-joint ``refine_residual_std`` of another length than the robot's.
    """
    lc = sc.localization
    sigma_r = refiner_residual_std(sc, calibrated_std)
    if np.ndim(sigma_r) and np.size(sigma_r) != model.n:
        raise ConfigError(
            f"localization.refine_residual_std: one value or {model.n} (one per joint "
            f"of {sc.robot.name}) [Nm], got {np.size(sigma_r)}"
        )
    kwargs: dict[str, Any] = {
        "links": sc.robot.contact_links,
        "residual_std_nm": sigma_r,
        "prior_std_m": lc.refine_prior_std,
        "radius": lc.refine_radius,
        "lever_tol_m": FORCE_LEVER_TOL_M,
        "min_push_cos": lc.refine_min_push_cos,
        "push_std_rad": lc.refine_push_std,
        "spacing": lc.refine_spacing,
        "switch_cost": lc.refine_switch_cost,
        "other_link_cost": lc.refine_other_link_cost,
        "track_std_m": lc.refine_track_std,
        "relink_margin": math.inf if lc.refine_relink_margin < 0 else lc.refine_relink_margin,
    }
    kwargs.update(overrides)
    return ContactRefiner(model, **kwargs)


def joint_noise(sc: Scenario) -> JointNoise:
    """The joint sensors' noise of ``sc`` (``[noise]``: q, dq, tau spreads and tau bias)."""
    n = sc.noise
    return JointNoise(n.q_std, n.dq_std, n.tau_std, n.tau_bias)


def _controller(sc: Scenario, model: RobotModel, traj: Trajectory) -> ContactController:
    """The scenario's controller; a bad ``[controller]`` value is named as that key, a gain
    with the wrong number of values for this robot (known only once the controller is built)
    as well."""
    try:
        cfg = ControllerConfig(**sc.controller)
    except CoexistError as exc:
        raise ConfigError(f"controller: {exc}") from exc
    try:
        return ContactController(model, traj, cfg)
    except ConfigError as exc:
        raise ConfigError(f"controller: {exc}") from exc


#: Python's GIL switch interval while a scenario runs [s] (the default, 5 ms, is a whole
#: control period: a vision or contact thread that released the GIL for a compiled kernel or
#: a GL call waited up to that long to get it back from the main loop, and the main loop from
#: them). On the 2-core VM, ``paper``'s first 30 s: realtime factor 0.97 at 5 ms, 1.03 at
#: 1 ms, 1.19 at 0.5 ms, 1.26 at 0.2 ms, 1.32 at 0.1 ms, 1.2-1.4 at 0.05 ms (the same run).
GIL_SWITCH_INTERVAL_S = 1e-4


class StopSignal(Protocol):
    """What :func:`run_scenario` asks once per control tick whether to stop (e.g. a
    ``threading.Event``)."""

    def is_set(self) -> bool: ...


def run_scenario(
    sc: Scenario,
    duration: float | None = None,
    progress: bool | None = None,
    snapshot_times: tuple[float, ...] | None = None,
    stop: StopSignal | None = None,
) -> RunResult:
    """Simulate ``sc`` (optionally shortened to ``duration`` [s]) and log every signal.

    ``stop``: asked before every control tick; once set the run ends there and its result
    holds the ticks simulated (``RunResult.stopped_at_s``). Run from the main thread with
    Python's default SIGINT handler, the first Ctrl-C does the same once the simulation loop
    has begun, so that a long run stopped early keeps what it simulated; a second one, or one
    during the set-up, interrupts at once (KeyboardInterrupt).
    Python's GIL switch interval is :data:`GIL_SWITCH_INTERVAL_S` while it runs (restored
    after)."""
    ctrl_c = threading.Event()
    flags = _AnyOf(ctrl_c, stop)
    old = sys.getswitchinterval()
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    handler = None
    # only where Ctrl-C would raise KeyboardInterrupt: a job started with SIGINT ignored (a
    # shell's background job) or a caller's own handler are left as they are
    if (
        threading.current_thread() is threading.main_thread()
        and signal.getsignal(signal.SIGINT) is signal.default_int_handler
    ):

        def on_sigint(signum: int, frame: Any) -> None:
            if not flags.looping:  # setting up: nothing simulated yet to keep
                raise KeyboardInterrupt
            ctrl_c.set()
            signal.signal(signal.SIGINT, signal.default_int_handler)  # the next one: at once

        handler = signal.signal(signal.SIGINT, on_sigint)
    try:
        return _run_scenario(sc, duration, progress, snapshot_times, flags)
    finally:
        sys.setswitchinterval(old)
        if handler is not None:
            signal.signal(signal.SIGINT, handler)


class _AnyOf:
    """Set when Ctrl-C was pressed during the loop or the caller's ``stop`` is set."""

    def __init__(self, ctrl_c: threading.Event, stop: StopSignal | None) -> None:
        self.ctrl_c, self.stop = ctrl_c, stop
        self.looping = False  # whether the simulation loop has begun

    def is_set(self) -> bool:
        return self.ctrl_c.is_set() or (self.stop is not None and self.stop.is_set())


class RunSetup(NamedTuple):
    """What a run of a scenario prepares before its loop (:func:`prepare_run`).

    Attributes:
        description: the robot's description, the model the observer and controller use.
        world_description: the simulated robot (its links' masses off the model by the
            scenario's ``mass_spread``; else ``description``).
        q0: (n,) start posture [rad].
        identification: the observer's model fitted to a contact-free excitation
            (``observer.identify_s``; None when 0).
        thresholds: (n,) the detection thresholds [Nm].
        residual_std: (n,) the contact-free residual's standard deviation [Nm] (None: no
            calibration run, the scenario gives the thresholds).
        cameras: the true cameras (the world's).
        known_cameras: the cameras as the localisation knows them (the scenario's calibration
            error, fitted where it asks).
        camera_info: per camera, the believed pose's error before and after the fit.
    """

    description: RobotDescription
    world_description: RobotDescription
    q0: np.ndarray
    identification: Identification | None
    thresholds: np.ndarray
    residual_std: np.ndarray | None
    cameras: list[Camera]
    known_cameras: list[Camera]
    camera_info: list[dict[str, Any]]


def prepare_run(sc: Scenario) -> RunSetup:
    """The robot, start posture, identification, thresholds and cameras of a run of ``sc``,
    in the order a run makes them (each contact-free run seeded from ``sc.seed``)."""
    desc = load_description(sc.robot.name, package_dirs=sc.robot.package_dirs)
    world_desc = (
        scale_link_masses(desc, spread=sc.mass_spread, seed=sc.seed) if sc.mass_spread else desc
    )
    q0 = start_posture(sc, RobotModel(desc), make_trajectory(sc))
    identification = identify_model(sc, desc, world_desc, q0)
    thresholds, residual_std = calibrate_thresholds(sc, desc, world_desc, q0, identification)
    cams = make_cameras(sc)
    known, camera_info = believed_cameras(sc, cams, world_desc, desc, q0)
    return RunSetup(
        desc, world_desc, q0, identification, thresholds, residual_std, cams, known, camera_info
    )


def torque_offset(identification: Identification | None) -> np.ndarray | None:
    """The joint torque sensors' offset [Nm] (n,) an identification found (None: none)."""
    return None if identification is None else identification.torque_offset


def _run_scenario(
    sc: Scenario,
    duration: float | None,
    progress: bool | None,
    snapshot_times: tuple[float, ...] | None,
    stop: _AnyOf,
) -> RunResult:
    duration = sc.duration if duration is None else check_duration(duration)
    setup = prepare_run(sc)
    desc, world_desc, q0 = setup.description, setup.world_description, setup.q0
    identification = setup.identification
    thresholds, residual_std = setup.thresholds, setup.residual_std
    cams, known, camera_info = setup.cameras, setup.known_cameras, setup.camera_info
    nominal = RobotModel(desc)
    traj = make_trajectory(sc)
    pushers = make_pushers(sc, nominal)

    def build(spec: Any) -> None:
        for p in pushers:
            p.build(spec)

    world = World(world_desc, WorldConfig(), cameras=cams, build_extra=build, q0=q0)
    worker: ContactWorker | None = None
    try:
        for p in pushers:
            p.attach(world)
        at_start = world.contacts()
        for i, cfg in enumerate(sc.pushers):  # a pusher parked in the arm would shove it at once
            parked_in = sorted(
                {c.link for c in at_start if c.other in (cfg.name, f"{cfg.name}/carriage")}
            )
            if parked_in:
                raise ConfigError(
                    f"pushers[{i}].park: parked at {list(cfg.park)} [m], {cfg.name!r} touches "
                    f"the robot's {', '.join(parked_in)} at the start; park it clear of the arm"
                )
        model = RobotModel(desc, base_pose=world.robot.base_pose)
        dt = world.config.fri.control_period_s
        history = JointHistory(model.n, capacity=64)
        knoise = kinect_noise(sc)
        lc = sc.localization
        rates = {c.rate_hz for c in sc.cameras}
        if len(rates) != 1:
            raise ConfigError(f"cameras: one frame rate for all cameras, got {sorted(rates)}")
        backend = None if lc.backend == "auto" else lc.backend
        refiner = make_refiner(sc, model, residual_std) if lc.residual_refine else None
        empty = None
        if lc.background:
            # the empty scene: pushers at their parking places (as at t = 0), robot hidden
            empty = mujoco.MjData(world.model)
            mujoco.mj_copyData(empty, world.model, world.data)
        vision = VisionPipeline(
            world.model,
            desc,
            world.robot.base_pose,
            known,
            rates.pop(),
            knoise,
            sc.seed,
            lc.padding,
            empty,
            backend,
            warm_up_q=q0,
        )
        # the contact worker's own localizer, with kinematics of its own (it runs beside the
        # main loop's, see ContactWorker)
        localizer = make_localizer(
            sc, RobotModel(desc, base_pose=world.robot.base_pose), backend, history
        )
        # the observers' model: the kinematics are the same, the dynamics maybe identified
        obs_model = observer_model(model, identification)
        offset = torque_offset(identification)
        obs = MomentumObserver(
            obs_model, sc.observer.gain, torque_offset=offset, torque_sampling="mean"
        )
        obs_force = _force_observer(sc, obs_model, offset)
        det = CollisionDetector(thresholds)
        # the thresholds grow by what the model's inertia error can explain (0: the paper's)
        bound = (
            InertiaErrorBound(obs_model, sc.observer.inertia_uncertainty, sc.observer.gain)
            if sc.observer.inertia_uncertainty > 0
            else None
        )
        no_extra = np.zeros(model.n)
        no_torque = np.zeros(model.n)  # the true external torque without a contact
        ctrl = _controller(sc, model, traj)
        nz = joint_noise(sc).sampler(model.n, sc.seed)
        loc_period = 1.0 / lc.rate_hz
        next_loc = 0.0
        complete = sc.observer.force_prior == "normal"
        log = RunLog()
        contact_ms: list[float] = []
        control_ms: list[float] = []
        snaps = _Snapshots(world, cams[0], snapshot_times)
        last_points: tuple[Any, ...] = ()
        last_point_t: float | None = None
        last_local: list[np.ndarray] = []
        last_fused_local: list[list[np.ndarray]] = []  # their fused candidates, link frames
        stay_link: str | None = None  # the refined link of the contact going on ...
        stay_local = np.zeros(3)  # ... and its point there, in that link's frame [m]
        switch_test = make_switch_test(sc)
        # every compiled kernel built before the timed loop, as a real-time loop needs (the
        # first build after installing takes tens of seconds); no state is kept
        warm_up_s = sum(vision.warm_up_seconds) + localizer.warm_up(q0, known)
        if refiner is not None:
            warm_up_s += refiner.warm_up(q0)
        worker = ContactWorker(localizer, threaded=lc.threaded)
        job_detected = False  # whether the pending job was submitted during a contact
        bar = Progress(duration, sc.name, progress)
        t_wall = time.perf_counter()
        state_prev = None
        s = nz(world.joint_state())
        history.append(s.t, s.q)
        stopped_at: float | None = None
        stop.looping = True
        for _k in range(int(round(duration / dt))):
            if _k and stop.is_set():  # between ticks (the log keeps whole rows), after one
                stopped_at = float(s.t)
                break
            world.step_control_period()
            s = nz(world.joint_state())
            history.append(s.t, s.q)
            for filtered in vision.poll(s.t, world.data, s.q):
                worker.hand_over(filtered)
            r = obs.step(s.q, s.dq, s.tau, dt)
            d = det.step(r, dt, None if bound is None else bound.step(s.q, s.dq, dt))
            # the residual of the force estimate (observer.force_gain; else r itself)
            r_force = r if obs_force is None else obs_force.step(s.q, s.dq, s.tau, dt)
            if not d.detected:
                stay_link = None  # that contact is over
                if switch_test is not None:
                    switch_test.reset()
            # the contact points estimated in the previous control period, at its q
            job = worker.collect()
            loc = None if job is None else job.localization
            if loc is not None:
                contact_ms.append(loc.timings.total * 1e3)
            if not (d.detected or lc.when == "always"):
                # nothing stale once the contact is over
                last_points, last_local, last_fused_local = (), [], []
            else:
                if job is not None and loc is not None and job_detected and loc.points:
                    last_points, last_point_t = loc.points, job.t
                    # material points of their links: they follow the arm until the next ones
                    last_local = [_to_link(model, loc.q, p.link, p.position) for p in loc.points]
                    last_fused_local = [
                        [_to_link(model, loc.q, f.link, f.position) for f in p.fused]
                        for p in loc.points
                    ]
                if s.t + 1e-9 >= next_loc and worker.has_frames:
                    next_loc += loc_period * max(1, int((s.t - next_loc) / loc_period) + 1)
                    worker.submit(s.t, s.q)
                    # only a job of a detected contact gives the controller points ("always"
                    # estimates before a touch too, for the log: the same points either way)
                    job_detected = d.detected
            # the last candidates, with their time stamp: the controller decides when they are
            # too old (ControllerConfig.point_timeout, 100 ms)
            force = np.zeros(3)
            force_eq5: np.ndarray | None = None  # eq. 5's minimum-norm force, before completion
            basis = np.zeros((3, 3))
            # the priors the refinement starts from, as refine_from_candidates orders them
            cand_point = np.full((REFINE_PRIORS, 3), np.nan)
            cand_link = [""] * REFINE_PRIORS
            # the camera's evidence for each prior: depth-space distance and the distance
            # without the occlusion rule (ContactPoint.distance, .direct_distance) [m]
            cand_dist = np.full((REFINE_PRIORS, 2), np.nan)
            normal = None  # the refined point's surface normal
            c_link = depth_link = last_points[0].link if last_points else None
            c_pos = depth_pos = None
            point_t = last_point_t
            if last_points and not d.detected:
                c_pos = depth_pos = _to_world(model, s.q, last_points[0].link, last_local[0])
            elif last_points:
                now = [
                    _to_world(model, s.q, p.link, x)
                    for p, x in zip(last_points, last_local, strict=True)
                ]
                # the candidate whose J_c^T explains the residual (depth-space ties: an
                # obstacle in front of the arm is at distance 0 from every link it hides);
                # lever arms under 2 cm make a force unobservable, not huge
                Js = [
                    model.contact_jacobian(s.q, p.link, x)
                    for p, x in zip(last_points, now, strict=True)
                ]
                iso = isolate_contact(Js, r, atol=FORCE_LEVER_TOL_M)
                for j, i in enumerate(prior_order(len(now), iso.chosen)):
                    cand_point[j], cand_link[j] = now[i], last_points[i].link
                    cand_dist[j] = last_points[i].distance, last_points[i].direct_distance
                c_link = depth_link = last_points[iso.chosen].link
                c_pos = depth_pos = now[iso.chosen]
                est = iso.estimate
                if refiner is not None:
                    # beyond the paper: the surface point near the camera's candidates that
                    # best explains the residual (a touch the one camera cannot see)
                    prev = None
                    if stay_link is not None:  # the material point, where it is now
                        prev = _to_world(model, s.q, stay_link, stay_local)
                    ref, spent = refine_camera_candidates(
                        refiner,
                        sc,
                        s.q,
                        r,
                        last_points,
                        now,
                        iso.chosen,
                        stay_on=stay_link,
                        previous=prev,
                        switch_test=switch_test,
                    )
                    if loc is not None:
                        contact_ms[-1] += spent * 1e3
                    if ref is not None:
                        c_link, c_pos, est = ref.link, ref.position, ref.estimate
                        normal = ref.normal
                        stay_link = ref.link
                        stay_local = _to_link(model, s.q, ref.link, ref.position)
                        if ref.unexplained_nm <= REFINE_FRESH_REL * norm(r):
                            # the residual alone pins the point down: it is a fresh one,
                            # even while the camera sees nothing near the arm
                            point_t = s.t
                if obs_force is not None:  # eq. 5 at the chosen point, the force's residual
                    est = estimate_force(
                        model.contact_jacobian(s.q, c_link, c_pos), r_force, atol=FORCE_LEVER_TOL_M
                    )
                if (
                    complete
                    and normal is not None
                    and camera_saw_touch(
                        c_pos,
                        *seen_candidates(model, s.q, last_points, now, last_fused_local),
                        sc.observer.force_prior_gap,
                    )
                ):  # the part eq. 5 cannot see, from the surface normal
                    force_eq5 = est.force
                    est = complete_along_normal(est, normal)
                force = est.force
                basis[:, : est.rank] = est.observable
            cin = ContactInput(
                force,
                c_link if d.detected else None,
                c_pos if d.detected else None,
                d.detected,
                point_t,
                # the motion answers eq. 5's part: the prior's lies along a direction the
                # contact point cannot move in (the range of J_c misses it), and would only
                # shrink the capped admittance and raise the loop's gain where the model is off
                force_eq5,
            )
            t0 = time.perf_counter()
            out = ctrl.step(s.t, s.q, cin)
            control_ms.append((time.perf_counter() - t0) * 1e3)
            world.command_velocity(out.dq)
            truth = world.contacts()
            f_true = np.sum([c.force for c in truth], axis=0) if truth else np.zeros(3)
            tau_true = world.external_torque(truth) if truth else no_torque
            if truth:
                w = contact_weights(truth)
                p_true = contact_centre(truth, w)
                by_link: dict[str, float] = {}
                for c, wi in zip(truth, w, strict=True):
                    by_link[c.link] = by_link.get(c.link, 0.0) + wi
                link_true = max(by_link, key=by_link.__getitem__)
            else:
                p_true, link_true = np.full(3, np.nan), ""
            # eq. 5 at the true contact (its main link, its force-weighted point): the estimate
            # a perfect localisation would give, for the metrics' share of the force error that
            # no localisation removes
            f_true_point, rank_true = np.full(3, np.nan), 0
            if d.detected and link_true in model.link_names:
                e_true = estimate_force(
                    model.contact_jacobian(s.q, link_true, p_true),
                    r_force,
                    atol=FORCE_LEVER_TOL_M,
                )
                f_true_point, rank_true = e_true.force, e_true.rank
            # against the true contact nearest to the estimate (a hand on two links at once
            # is one contact, Remark 2: either link and either touch point is right)
            if truth and c_pos is not None:
                touched = {c.link for c in truth}
                point_error = min(norm(c_pos - c.position) for c in truth)
                depth_error = min(norm(depth_pos - c.position) for c in truth)
                link_touched, depth_touched = c_link in touched, depth_link in touched
            else:
                point_error = depth_error = np.nan
                link_touched = depth_touched = False
            log.add(
                t=s.t,
                q=s.q,
                dq=s.dq,
                dq_cmd=out.dq,
                tau=s.tau,
                r=r.copy(),
                r_force=r_force.copy(),
                cd=d.ratio,
                detected=d.detected,
                threshold_extra=no_extra if bound is None else bound.bound.copy(),
                force_est=force,
                force_est_eq5=force if force_eq5 is None else force_eq5,
                force_true=f_true,
                force_true_point=f_true_point,
                force_true_rank=rank_true,
                tau_ext_true=tau_true,
                force_obs_basis=basis,
                cand_point=cand_point,
                cand_link=np.array(cand_link),
                cand_distance=cand_dist,
                point_est=c_pos if c_pos is not None else np.full(3, np.nan),
                link_est=c_link if c_link is not None else "",
                point_depth=depth_pos if depth_pos is not None else np.full(3, np.nan),
                link_depth=depth_link if depth_link is not None else "",
                point_true=p_true,
                link_true=link_true,
                point_error=point_error,
                link_touched=link_touched,
                point_error_depth=depth_error,
                link_touched_depth=depth_touched,
                state=STATE_CODES[out.state],
                x=out.x,
                x_d=out.x_d,
                admittance_error=out.admittance_error,
                task_error=out.task_error,
                min_distance=loc.min_distance if loc is not None else np.nan,
                loc_status=loc.status if loc is not None else "",
                pusher_pos=np.array([p.position(world) for p in pushers]).reshape(-1, 3),
            )
            if out.state != state_prev:
                snaps.on_state(s.t, out.state)
                state_prev = out.state
            snaps.maybe(s.t, c_link, c_pos, force, out.state)
            bar.update(s.t, out.state.value)
        wall = time.perf_counter() - t_wall
        stop.looping = False
        bar.close()
        vision.close()
        snaps.render()
        return RunResult(
            sc,
            log.arrays(),
            thresholds,
            wall,
            contact_ms,
            control_ms,
            snaps.taken,
            model.link_names,
            None if refiner is None else np.array(refiner.residual_std_nm),
            warm_up_s,
            camera_info,
            stopped_at,
            identification,
            localizer.candidate_links,
        )
    finally:
        if worker is not None:
            worker.close()
        world.close()


class _Snapshots:
    """RGB views of the camera at chosen moments, with the contact point and force to draw."""

    def __init__(self, world: World, cam: Camera, times: tuple[float, ...] | None) -> None:
        self.world, self.cam = world, cam
        self.times = list(times) if times is not None else None
        self.pending: list[float] = []
        self.taken: list[dict[str, Any]] = []
        self._states: list[mujoco.MjData] = []

    def on_state(self, t: float, state: ControlState) -> None:
        # like the paper's image sequences: moments into each contact state, and the return
        if self.times is None and len(self.taken) + len(self.pending) < 15:
            if state == ControlState.IDLE:
                if t > 1.0:
                    self.pending.append(t + 0.5)
            else:
                self.pending += [t + 0.3, t + 1.2]
            self.pending.sort()

    def maybe(
        self,
        t: float,
        link: str | None,
        position: np.ndarray | None,
        force: np.ndarray,
        state: ControlState,
    ) -> None:
        due = self.times if self.times is not None else self.pending
        if not due or t + 1e-9 < due[0]:
            return
        due.pop(0)
        # the state now, rendered by render() after the timed loop: a snapshot is an output of
        # the run, like its plots, not part of the system whose speed the run measures
        state_copy = mujoco.MjData(self.world.model)
        mujoco.mj_copyData(state_copy, self.world.model, self.world.data)
        self._states.append(state_copy)
        self.taken.append(
            {
                "t": t,
                "rgb": None,
                "state": state.value,
                "point": None if position is None else np.array(position, dtype=float),
                "link": link,
                "force": force.copy(),
            }
        )

    def render(self) -> None:
        """The RGB image of each snapshot taken (``taken[i]["rgb"]``, (H, W, 3) uint8)."""
        if not self._states:
            return
        from coexist.sim.render import Renderer

        k = self.cam.intrinsics
        with Renderer(self.world.model, k.width, k.height) as renderer:
            for snap, data in zip(self.taken, self._states, strict=True):
                snap["rgb"] = renderer.rgb(data, self.cam.name)
        self._states.clear()
