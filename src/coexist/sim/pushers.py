"""Scripted, compliant pushers: a person's hand and forearm (capsules), a box, a probe sphere.

A pusher is a free-floating carriage (three slide joints: it translates, it does not rotate,
gravity is compensated) driven towards a scripted target by a spring-damper
``F = K (x_target - x) - D v`` that saturates to a constant push of ``F_max`` towards the target
when ``K |x_target - x| > F_max``; it carries its contact body on a soft spring. Pressed against
the robot, it pushes with whatever force the spring reaches, at most ``F_max``: contact forces
arise from the interaction, like a person's push, not from a script.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np

from coexist.errors import ConfigError
from coexist.sim.scenario import PushConfig
from coexist.sim.world import OBSTACLE_CONAFFINITY, OBSTACLE_CONTYPE, World, index_or_slice

SHAPES = ("sphere", "capsule", "box")


@dataclass(frozen=True)
class Waypoint:
    """Target of a pusher at time ``t`` [s]: ``position`` (3,) [m], spring force cap [N]."""

    t: float
    position: tuple[float, float, float]
    max_force: float | None = None  # None: keep the pusher's max_force


@dataclass(frozen=True)
class PusherSpec:
    """One scripted obstacle.

    Attributes:
        name: unique body name.
        shape: ``sphere`` (size: radius), ``capsule`` (radius, half-length) or ``box``
            (half-extents x, y, z) [m].
        size: shape parameters [m].
        axis: direction of a capsule's axis in the world (unit vector), or the box's x axis.
        mass: of the driven carriage [kg].
        stiffness: spring towards the target [N/m].
        compliance: stiffness of the soft mount of the contact body on the carriage [N/m]
            (a hand: about 300 N/m).
        contact_mass: mass of the contact body [kg] (a hand: 0.05 kg).
        damping: [N s/m].
        max_force: spring force cap [N].
        waypoints: targets over time, linearly interpolated; before the first and after the
            last the pusher holds the end targets.
        friction: sliding friction coefficient of the pusher's contacts, with the robot
            and anything else [-] (a dry hand on a robot's plastic or painted cover: about
            0.5-1).
        contact_timeconst: MuJoCo time constant of the pusher's contacts [s] (critically
            damped): a soft surface like a hand, 25 ms; MuJoCo's default is 20 ms.
    """

    name: str
    shape: str
    size: tuple[float, ...]
    waypoints: tuple[Waypoint, ...]
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    mass: float = 1.0
    stiffness: float = 400.0
    damping: float = 40.0
    max_force: float = 30.0
    compliance: float = 300.0
    contact_mass: float = 0.05
    friction: float = 1.0
    contact_timeconst: float = 0.025
    rgba: tuple[float, float, float, float] = (0.9, 0.75, 0.6, 1.0)

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise ConfigError(f"pusher {self.name!r}: shape {self.shape!r}; choose from {SHAPES}")
        need = {"sphere": 1, "capsule": 2, "box": 3}[self.shape]
        if len(self.size) != need or min(self.size) <= 0:
            raise ConfigError(
                f"pusher {self.name!r}: a {self.shape} needs {need} positive size values [m], "
                f"got {self.size}"
            )
        if not self.waypoints:
            raise ConfigError(f"pusher {self.name!r}: needs at least one waypoint")
        times = [w.t for w in self.waypoints]
        if any(b < a for a, b in zip(times, times[1:], strict=False)):
            raise ConfigError(f"pusher {self.name!r}: waypoint times must not decrease: {times}")
        for val, key in (
            (self.mass, "mass"),
            (self.stiffness, "stiffness"),
            (self.max_force, "max_force"),
        ):
            if not val > 0:
                raise ConfigError(f"pusher {self.name!r}: {key} must be > 0, got {val}")

    def target(self, t: float) -> tuple[np.ndarray, float]:
        """Target position (3,) [m] and force cap [N] at time ``t`` [s]."""
        wps = self.waypoints
        if t <= wps[0].t:
            w = wps[0]
            return np.array(w.position, float), w.max_force or self.max_force
        for a, b in zip(wps, wps[1:], strict=False):
            if t <= b.t:
                s = (t - a.t) / (b.t - a.t) if b.t > a.t else 1.0
                pos = (1 - s) * np.array(a.position) + s * np.array(b.position)
                return pos, (b.max_force or self.max_force)
        w = wps[-1]
        return np.array(w.position, float), w.max_force or self.max_force


Vec3 = tuple[float, float, float]


def _smooth_lerp(a: Vec3, b: Vec3, t: float, t0: float, t1: float) -> Vec3:
    """From ``a`` at ``t0`` to ``b`` at ``t1`` [s], smooth at both ends (smoothstep). Plain
    floats: the pushers' callback runs at 1 kHz, where NumPy's per-call overhead on 3-vectors
    was most of its time."""
    s = 1.0 if t1 <= t0 else min(max((t - t0) / (t1 - t0), 0.0), 1.0)
    s = s * s * (3 - 2 * s)
    r = 1 - s
    return (r * a[0] + s * b[0], r * a[1] + s * b[1], r * a[2] + s * b[2])


def _vec3(x: np.ndarray | Sequence[float]) -> Vec3:
    a, b, c = (float(v) for v in x)
    return (a, b, c)


def _axis_quat(axis: Sequence[float] | np.ndarray) -> np.ndarray:
    """Quaternion turning +z onto ``axis``."""
    a = np.asarray(axis, dtype=float)
    a /= np.linalg.norm(a)
    q = np.empty(4)
    mujoco.mju_quatZ2Vec(q, a)
    return q


@dataclass
class Pusher:
    """A :class:`PusherSpec` inside a world: builds its body and drives it every physics step."""

    spec: PusherSpec
    # its slide joints' entries of MuJoCo's arrays (slices where consecutive: read at 1 kHz)
    _dofs: slice | np.ndarray = field(default_factory=lambda: np.zeros(3, int))
    _qadr: slice | np.ndarray = field(default_factory=lambda: np.zeros(3, int))
    geom_name: str = ""

    def build(self, mj: mujoco.MjSpec) -> None:
        sp = self.spec
        start, _ = sp.target(0.0)
        # The carriage is driven by the force-limited spring; it carries the contact body on a
        # soft, critically damped spring (the softness of a hand or of a held box), which keeps
        # the contact force a smooth function of the robot's motion.
        carriage = mj.worldbody.add_body(
            name=f"{sp.name}/carriage", pos=start.tolist(), gravcomp=1.0
        )
        for i, ax in enumerate(np.eye(3)):
            carriage.add_joint(
                name=f"{sp.name}/slide{i}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=ax.tolist()
            )
        carriage.add_geom(
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[0.01, 0, 0],
            mass=sp.mass,
            contype=0,
            conaffinity=0,
            group=3,
        )
        body = carriage.add_body(name=sp.name, gravcomp=1.0)
        damping = 2.0 * np.sqrt(sp.compliance * sp.contact_mass)
        for i, ax in enumerate(np.eye(3)):
            body.add_joint(
                name=f"{sp.name}/soft{i}",
                type=mujoco.mjtJoint.mjJNT_SLIDE,
                axis=ax.tolist(),
                stiffness=sp.compliance,
                damping=damping,
            )
        gtype = {
            "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
            "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
            "box": mujoco.mjtGeom.mjGEOM_BOX,
        }[sp.shape]
        size = list(sp.size) + [0.0] * (3 - len(sp.size))
        self.geom_name = f"{sp.name}/geom"
        body.add_geom(
            name=self.geom_name,
            type=gtype,
            size=size,
            quat=_axis_quat(sp.axis).tolist(),
            mass=sp.contact_mass,
            rgba=list(sp.rgba),
            friction=[sp.friction, 0.005, 0.0001],
            # MuJoCo takes the larger of two geoms' frictions (the robot's: 1) and averages
            # their time constants unless one geom has the higher priority: this one's are
            # the contact's
            priority=1,
            solref=[sp.contact_timeconst, 1.0],
            contype=OBSTACLE_CONTYPE,
            conaffinity=OBSTACLE_CONAFFINITY,
        )

    def attach(self, world: World) -> None:
        m = world.model
        jids = [m.joint(f"{self.spec.name}/slide{i}").id for i in range(3)]
        self._dofs = index_or_slice(np.array([m.jnt_dofadr[j] for j in jids]))
        self._qadr = index_or_slice(np.array([m.jnt_qposadr[j] for j in jids]))
        start, _ = self.spec.target(0.0)
        self._origin = start
        self._origin3 = _vec3(start)
        self._geom_id = m.geom(self.geom_name).id
        world.add_step_callback(self.apply)

    def position(self, world: World) -> np.ndarray:
        """World position of the pusher's centre [m], (3,)."""
        return self._origin + world.data.qpos[self._qadr]

    def _touching(self, world: World) -> bool:
        d = world.data
        # (the contact list's geom pairs as one (ncon, 2) array: no object per contact)
        return bool(d.ncon) and bool((d.contact.geom == self._geom_id).any())

    def target_at(self, world: World) -> tuple[np.ndarray, float]:
        """Spring target (3,) [m] and force cap [N] now."""
        target, fmax = self._target(world)
        return np.array(target), fmax

    def _target(self, world: World) -> tuple[Vec3, float]:
        """:meth:`target_at` as plain floats; subclasses script it differently."""
        target, fmax = self.spec.target(float(world.data.time))
        return _vec3(target), fmax

    def apply(self, world: World) -> None:
        # plain floats throughout (1 kHz: NumPy's per-call overhead on 3-vectors dominated)
        d = world.data
        (tx, ty, tz), fmax = self._target(world)
        px, py, pz = d.qpos[self._qadr].tolist()
        ox, oy, oz = self._origin3
        k = self.spec.stiffness
        fx, fy, fz = k * (tx - (ox + px)), k * (ty - (oy + py)), k * (tz - (oz + pz))
        norm = math.sqrt(fx * fx + fy * fy + fz * fz)
        damped = True
        if norm > fmax:
            c = fmax / norm
            fx, fy, fz = fx * c, fy * c, fz * c
            # touching: a constant push of fmax towards the target, as a person leaning on
            # the arm, with no damping, so that the pusher follows a link that yields
            damped = not self._touching(world)
        if damped:
            vx, vy, vz = d.qvel[self._dofs].tolist()
            b = self.spec.damping
            fx, fy, fz = fx - b * vx, fy - b * vy, fz - b * vz
        d.qfrc_applied[self._dofs] = (fx, fy, fz)


def build_pushers(
    specs: Sequence[PusherSpec],
) -> tuple[list[Pusher], Callable[[mujoco.MjSpec], None]]:
    """Pushers for ``specs`` and a ``build_extra`` callback for :class:`World`.

    After the world is made, call ``pusher.attach(world)`` for each.
    """
    names = [s.name for s in specs]
    if len(set(names)) != len(names):
        raise ConfigError(f"pusher names must be unique, got {names}")
    pushers = [Pusher(s) for s in specs]

    def build(mj: mujoco.MjSpec) -> None:
        for p in pushers:
            p.build(mj)

    return pushers, build


class LinkPusher(Pusher):
    """A pusher whose pushes aim at points on robot links (the scenario format's pushers).

    Each push (``PushConfig``: link, point in the link frame, world direction, times, depth,
    force caps) moves the spring target from the parking place to a stand-off point
    ``standoff`` before the link point, then through it to ``depth`` past it, holds, and goes
    back. The link point is read from the robot when the push starts (or all along with
    ``follow``).
    """

    standoff = 0.12  # [m]
    approach_s = 1.0  # time to close the stand-off distance [s]: a gentle touch, no impact
    shove_s = 0.5  # time to reach ``depth`` past the link point (and then ``hold_depth``) [s]

    def __init__(self, spec: PusherSpec, park: np.ndarray, pushes: Sequence[PushConfig]) -> None:
        super().__init__(spec)
        self.park = np.asarray(park, dtype=float)
        self._park3 = _vec3(self.park)
        self.pushes = list(pushes)
        # per push, once it starts (all along with ``follow``): the spring targets from the
        # link point (stand-off, deep, at the point), and the point it backs off to
        self._targets: dict[int, tuple[Vec3, Vec3, Vec3, Vec3]] = {}
        # per push, what does not change while it runs (the callback runs at 1 kHz):
        # (start, end, unit direction, the pusher's extent along it)
        self._fixed: list[tuple[float, float, np.ndarray, float]] = []
        for push in self.pushes:
            end = push.end if push.end is not None else push.release + 1.0
            d = np.asarray(push.direction, dtype=float)
            d /= np.linalg.norm(d)
            self._fixed.append((push.start, end, d, self.extent(d)))

    def extent(self, d: np.ndarray) -> float:
        """Distance from the pusher's centre to its surface along unit direction ``d`` [m]."""
        sp = self.spec
        a = np.asarray(sp.axis, dtype=float)
        a /= np.linalg.norm(a)
        if sp.shape == "sphere":
            return sp.size[0]
        if sp.shape == "capsule":
            return sp.size[0] + sp.size[1] * abs(float(a @ d))
        # box: its x axis along ``axis`` (rotated from z as the geom is), half-extents size
        flat = np.empty(9)
        mujoco.mju_quat2Mat(flat, _axis_quat(a))
        R = flat.reshape(3, 3)
        return float(sum(h * abs(float(R[:, i] @ d)) for i, h in enumerate(sp.size)))

    def _link_point(self, world: World, push: PushConfig) -> np.ndarray:
        T = world.link_pose(push.link)
        return T[:3, :3] @ np.asarray(push.point) + T[:3, 3]

    def _target(self, world: World) -> tuple[Vec3, float]:
        t = float(world.data.time)
        for i, push in enumerate(self.pushes):
            start, end, d, lead = self._fixed[i]
            if not start <= t < end:
                continue
            if i not in self._targets or push.follow:
                p = self._link_point(world, push)
                # targets are for the pusher's leading surface: its centre trails by its
                # extent (kept: the callback runs at 1 kHz)
                pre = p - d * (self.standoff + lead)
                self._targets[i] = (
                    _vec3(pre),
                    _vec3(p + d * (push.depth - lead)),
                    _vec3(p - d * lead),
                    _vec3(pre - d * self.standoff),
                )
            pre3, deep, p3, back = self._targets[i]
            f0 = push.max_force if push.max_force is not None else self.spec.max_force
            f1 = push.max_force_end if push.max_force_end is not None else f0
            t_pre = max(push.start, push.contact - self.approach_s)

            if t < t_pre:
                return _smooth_lerp(self._park3, pre3, t, push.start, t_pre), f0
            if t < push.contact:
                return _smooth_lerp(pre3, p3, t, t_pre, push.contact), f0
            if t < push.release:
                span = push.release - push.contact
                fcap = f0 + (f1 - f0) * ((t - push.contact) / span if span > 0 else 1.0)
                t_deep = push.contact + self.shove_s
                if push.hold_depth is None or t < t_deep:
                    return _smooth_lerp(p3, deep, t, push.contact, t_deep), fcap
                # a shove, then held still at hold_depth: an arm that yielded and comes back
                # meets the obstacle where it stands (wedged) instead of going round it
                h = push.hold_depth  # (p3: the leading face at the link point)
                hold = (p3[0] + d[0] * h, p3[1] + d[1] * h, p3[2] + d[2] * h)
                return _smooth_lerp(deep, hold, t, t_deep, t_deep + self.shove_s), fcap
            # let go briskly and clear the way: the arm resumes its task right after
            t_back = min(push.release + 0.3, end)
            if t < t_back:
                return _smooth_lerp(deep, back, t, push.release, t_back), f1
            return _smooth_lerp(back, self._park3, t, t_back, end), f1
        return self._park3, self.spec.max_force
