"""Validation of the observer in the MuJoCo world: pushes with known forces at known points.

Each trial puts the LWR4+ (or any robot) in a random posture held by the FRI emulation, presses a
compliant probe sphere on a random surface point of a chosen link (force cap = the wanted force,
static or slowly varying) and runs the observer at 200 Hz on noisy joint measurements. The
estimate ``F = (J_c^T)# r`` at the true contact point is compared with MuJoCo's contact force.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from coexist.logs import JointLog
from coexist.observer import MomentumObserver, estimate_force
from coexist.robot.description import RobotDescription
from coexist.robot.mesh import face_normals
from coexist.robot.mismatch import scale_link_masses
from coexist.robot.model import RobotModel
from coexist.sim.noise import JointNoise
from coexist.sim.pushers import PusherSpec, Waypoint, build_pushers
from coexist.sim.world import World


class SurfacePoint(NamedTuple):
    link: str
    position: np.ndarray  # (3,) world [m]
    normal: np.ndarray  # (3,) outward unit normal, world


def sample_surface_point(
    robot: RobotModel, q: np.ndarray, link: str, rng: np.random.Generator
) -> SurfacePoint:
    """A random point (area-uniform) on ``link``'s surface at ``q``, with its outward normal."""
    geoms = [g for g in robot.description.geometry if g.link == link]
    T_link = robot.link_pose(q, link)
    areas = []
    for g in geoms:
        tri = g.mesh.vertices[g.mesh.faces]
        areas.append(
            0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        )
    sizes = np.array([a.sum() for a in areas])
    gi = rng.choice(len(geoms), p=sizes / sizes.sum())
    g, a = geoms[gi], areas[gi]
    fi = rng.choice(len(a), p=a / a.sum())
    u, v = rng.random(2)
    if u + v > 1:
        u, v = 1 - u, 1 - v
    tri = g.mesh.vertices[g.mesh.faces[fi]]
    p_local = tri[0] + u * (tri[1] - tri[0]) + v * (tri[2] - tri[0])
    n_local = face_normals(g.mesh)[fi]
    T = T_link @ g.placement
    return SurfacePoint(link, T[:3, :3] @ p_local + T[:3, 3], T[:3, :3] @ n_local)


@dataclass(frozen=True)
class PushTrial:
    """Result of one trial. Forces [N] averaged over the last ``window_s`` of the trial."""

    link: str
    force_true: np.ndarray  # (3,)
    force_est: np.ndarray  # (3,)
    rank: int
    sigma_min: float  # smallest singular value of J_c^T [m]
    valid: bool  # the probe touched only the intended link, the whole window
    q: np.ndarray | None = None  # (n,) configuration at the end [rad]
    r: np.ndarray | None = None  # (n,) residual at the end [Nm]
    position: np.ndarray | None = None  # (3,) true contact position at the end [m]

    @property
    def error_n(self) -> float:
        return float(np.linalg.norm(self.force_est - self.force_true))

    @property
    def rel_error(self) -> float:
        return self.error_n / max(float(np.linalg.norm(self.force_true)), 1e-9)


def push_trial(
    description: RobotDescription,
    q: np.ndarray,
    point: SurfacePoint,
    force_n: float,
    noise: JointNoise,
    seed: int,
    world_description: RobotDescription | None = None,
    duration_s: float = 1.5,
    window_s: float = 0.25,
    varying: bool = False,
) -> PushTrial:
    """Press a probe on ``point`` with about ``force_n`` [N]; estimate the force at 200 Hz.

    ``world_description`` (default: ``description``) is the robot the simulator runs, which
    may differ from the observer's model (model mismatch).
    """
    radius = 0.02
    start = point.position + point.normal * (radius + 0.03)
    inside = point.position - point.normal * 0.05
    cap_end = 0.5 * force_n if varying else force_n
    spec = PusherSpec(
        "probe",
        "sphere",
        (radius,),
        (
            Waypoint(0.0, tuple(start)),
            Waypoint(0.3, tuple(start)),
            Waypoint(0.5, tuple(inside), force_n),
            Waypoint(duration_s, tuple(inside), cap_end),
        ),
        stiffness=2000.0,
        damping=60.0,
        max_force=force_n,
        mass=0.3,
    )
    pushers, build = build_pushers([spec])
    world = World(world_description or description, build_extra=build, q0=q)
    pushers[0].attach(world)
    model = RobotModel(description, base_pose=world.robot.base_pose)
    obs = MomentumObserver(model, torque_sampling="mean")  # the world's sensor integrates
    sampler = noise.sampler(model.n, seed)
    dt = world.config.fri.control_period_s
    steps = int(round(duration_s / dt))
    n_win = int(round(window_s / dt))
    est, true, ok = [], [], True
    rank, smin = 3, 0.0
    q_end = r_end = p_end = None
    for k in range(steps):
        world.step_control_period()
        s = sampler(world.joint_state())
        r = obs.step(s.q, s.dq, s.tau, dt)
        if k >= steps - n_win:
            contacts = world.contacts()
            ok &= bool(contacts) and all(c.link == point.link for c in contacts)
            if not contacts:
                continue
            F = np.sum([c.force for c in contacts], axis=0)
            p = np.mean([c.position for c in contacts], axis=0)
            Jc = model.contact_jacobian(s.q, point.link, p)
            fe = estimate_force(Jc, r)
            rank, smin = fe.rank, float(fe.singular_values[-1])
            est.append(fe.force)
            true.append(F)
            q_end, r_end, p_end = s.q.copy(), r.copy(), p
    world.close()
    if not est:
        return PushTrial(point.link, np.zeros(3), np.zeros(3), 0, 0.0, False)
    return PushTrial(
        point.link, np.mean(true, 0), np.mean(est, 0), rank, smin, ok, q_end, r_end, p_end
    )


def run_push_trials(
    description: RobotDescription,
    n_trials: int,
    links: Sequence[str],
    force_range: tuple[float, float] = (2.0, 40.0),
    noise: JointNoise | None = None,
    mass_spread: float = 0.0,
    seed: int = 0,
    varying: bool = False,
    min_sigma_m: float = 0.05,
) -> list[PushTrial]:
    """``n_trials`` pushes at random postures, links, points and forces (seeded)."""
    rng = np.random.default_rng(seed)
    model = RobotModel(description)
    noise = JointNoise() if noise is None else noise
    world_desc = (
        scale_link_masses(description, spread=mass_spread, seed=seed) if mass_spread else None
    )
    trials: list[PushTrial] = []
    attempts = 0
    while len(trials) < n_trials and attempts < 20 * n_trials:
        attempts += 1
        q = model.random_configuration(rng, margin=0.3)
        link = links[int(rng.integers(len(links)))]
        point = sample_surface_point(model, q, link, rng)
        # keep the probe's path clear of the table and of the arm's other links
        if point.position[2] < 0.15 or point.normal[2] < -0.5:
            continue
        Jc = model.contact_jacobian(q, link, point.position)
        if np.linalg.svd(Jc, compute_uv=False)[-1] < min_sigma_m:
            continue  # the issue asks for full-rank J_c: skip nearly singular contacts
        force = float(rng.uniform(*force_range))
        trial = push_trial(
            description,
            q,
            point,
            force,
            noise,
            seed + attempts,
            world_description=world_desc,
            varying=varying,
        )
        if trial.valid:
            trials.append(trial)
    return trials


def _excitation(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    return rng.uniform(0.1, 0.35, n), rng.uniform(0.15, 0.5, n)


def simulate_free_motion(
    description: RobotDescription,
    duration_s: float,
    noise: JointNoise | None = None,
    seed: int = 0,
    q0: np.ndarray | None = None,
) -> JointLog:
    """A contact-free excitation motion in the world, as the robot's sensors record it (200 Hz)."""
    rng = np.random.default_rng(seed)
    noise = JointNoise() if noise is None else noise
    with World(description, q0=q0) as world:
        sampler = noise.sampler(world.n, seed)
        amp, freq = _excitation(world.n, rng)
        dt = world.config.fri.control_period_s
        rows = []
        for k in range(int(round(duration_s / dt))):
            t = k * dt
            world.command_velocity(amp * 2 * np.pi * freq * np.sin(2 * np.pi * freq * t))
            world.step_control_period()
            rows.append(sampler(world.joint_state()))
    times = np.array([s.t for s in rows])
    dq = np.array([s.dq for s in rows])
    return JointLog(
        times,
        np.array([s.q for s in rows]),
        dq,
        np.gradient(dq, times, axis=0),
        np.array([s.tau for s in rows]),
        True,
        f"simulated free motion of {description.name}",
    )


def detection_delay(
    description: RobotDescription,
    thresholds: np.ndarray,
    force: np.ndarray,
    link: str = "link4",
    local_point: tuple[float, float, float] = (0.0, 0.06, 0.1),
    t_contact_s: float = 1.0,
    duration_s: float = 1.5,
    noise: JointNoise | None = None,
    seed: int = 0,
    q0: np.ndarray | None = None,
    torque_offset: np.ndarray | None = None,
) -> tuple[float | None, int]:
    """Delay [s] from a force step (``force`` (3,) [N] at ``local_point`` on ``link``, world
    directions) to its detection, while the robot moves; also the false alarms before the step.

    Returns ``(delay or None if never detected, false alarms before the step)``.
    """
    import mujoco

    from coexist.observer import CollisionDetector

    rng = np.random.default_rng(seed)
    noise = JointNoise() if noise is None else noise
    with World(description, q0=q0) as world:
        model = RobotModel(description, base_pose=world.robot.base_pose)
        obs = MomentumObserver(model, torque_offset=torque_offset, torque_sampling="mean")
        det = CollisionDetector(thresholds)
        sampler = noise.sampler(world.n, seed)
        amp, freq = _excitation(world.n, rng)
        body = world.model.body(
            World.ROBOT_PREFIX + world.robot.joint_names[world.robot.link_parent_joint(link)]
        ).id
        dt = world.config.fri.control_period_s
        false_alarms, delay = 0, None
        F = np.asarray(force, dtype=float)

        def push(w: World) -> None:
            w.data.xfrc_applied[body] = 0.0
            if w.data.time >= t_contact_s:
                T = w.link_pose(link)
                p = T[:3, :3] @ np.asarray(local_point) + T[:3, 3]
                # a force at point p: force plus its moment about the body's centre of mass
                w.data.xfrc_applied[body, :3] = F
                w.data.xfrc_applied[body, 3:] = np.cross(p - w.data.xipos[body], F)

        world.add_step_callback(push)
        _ = mujoco  # the world steps MuJoCo; xfrc_applied is MuJoCo's applied body wrench
        for k in range(int(round(duration_s / dt))):
            t = k * dt
            world.command_velocity(amp * 2 * np.pi * freq * np.sin(2 * np.pi * freq * t))
            world.step_control_period()
            s = sampler(world.joint_state())
            d = det.step(obs.step(s.q, s.dq, s.tau, dt), dt)
            if d.onset and s.t < t_contact_s:
                false_alarms += 1
            if d.detected and s.t >= t_contact_s and delay is None:
                delay = s.t - t_contact_s
    return delay, false_alarms
