"""Closed-loop helpers for the controller tests: a MuJoCo pusher and a 200 Hz loop.

The contact force and point the controller gets are the simulator's ground truth (the observer
and the vision are tested on their own): the total force the pusher's contacts put on the robot,
their force-weighted mean position, and the link carrying most of the force.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from coexist.control import ContactController, ContactInput, ControlOutput, Hexagon, position_ik
from coexist.robot import load_description
from coexist.sim.world import OBSTACLE_CONAFFINITY, OBSTACLE_CONTYPE, World

Q_GUESS = np.array([0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0])
HEXAGON = Hexagon()


def start_posture(world: World) -> np.ndarray:
    """A posture with the end effector at the hexagon's start point."""
    return position_ik(world.robot, HEXAGON.start, Q_GUESS)


@dataclass
class Pusher:
    """A compliant "hand": a carriage on a slide joint through ``start`` along ``direction``,
    driven by a force-limited spring, carrying a light sphere on a soft spring (``k_hand``).

    The carriage force ``k (s_target - s) - c ds`` is limited to ``+-f_max``; advancing the target
    beyond the robot presses the hand on it with at most ``f_max``, retracting it pulls the hand
    away. The hand spring stands for the softness of a human hand: it keeps the contact force a
    smooth function of the robot's motion, as a person's push is.
    """

    start: np.ndarray
    direction: np.ndarray
    radius: float = 0.03
    mass: float = 0.3
    k: float = 400.0
    c: float = 40.0
    f_max: float = 15.0
    target: float = 0.0
    k_hand: float = 300.0
    hand_mass: float = 0.05
    friction: float = 0.1
    name: str = "pusher"
    _dof: int = field(default=-1, init=False)
    _qadr: int = field(default=-1, init=False)

    def build(self, spec: mujoco.MjSpec) -> None:
        d = self.direction / np.linalg.norm(self.direction)
        carriage = spec.worldbody.add_body(name=self.name + "_carriage", pos=self.start)
        carriage.gravcomp = 1.0
        carriage.add_joint(name=self.name + "_slide", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=d)
        carriage.add_geom(
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[0.01, 0, 0],
            mass=self.mass,
            contype=0,
            conaffinity=0,
        )
        hand = carriage.add_body(name=self.name, pos=[0.0, 0.0, 0.0])
        hand.gravcomp = 1.0
        hand.add_joint(
            name=self.name + "_hand",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=d,
            stiffness=self.k_hand,
            damping=2.0 * np.sqrt(self.k_hand * self.hand_mass),
        )
        hand.add_geom(
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[self.radius, 0, 0],
            mass=self.hand_mass,
            friction=[self.friction, 0.005, 0.0001],
            contype=OBSTACLE_CONTYPE,
            conaffinity=OBSTACLE_CONAFFINITY,
        )

    def attach(self, world: World) -> None:
        j = world.model.joint(self.name + "_slide")
        self._dof = int(j.dofadr[0])
        self._qadr = int(j.qposadr[0])

    def apply(self, world: World) -> None:
        s = world.data.qpos[self._qadr]
        ds = world.data.qvel[self._dof]
        f = float(np.clip(self.k * (self.target - s), -self.f_max, self.f_max)) - self.c * ds
        world.data.qfrc_applied[self._dof] = f

    def position(self, world: World) -> float:
        return float(world.data.qpos[self._qadr])


def truth_contact(world: World, t: float, pusher: str = "pusher") -> ContactInput | None:
    """Ground-truth contact of ``pusher`` on the robot as the controller's input (None if none)."""
    cs = [c for c in world.contacts() if c.other == pusher]
    if not cs:
        return None
    forces = np.array([c.force for c in cs])
    total = forces.sum(axis=0)
    w = np.linalg.norm(forces, axis=1)
    point = (w[:, None] * np.array([c.position for c in cs])).sum(0) / max(w.sum(), 1e-12)
    by_link: dict[str, float] = {}
    for c, wi in zip(cs, w, strict=True):
        by_link[c.link] = by_link.get(c.link, 0.0) + wi
    link = max(by_link, key=lambda k: by_link[k])
    return ContactInput(total, link, point, True, t)


@dataclass
class Log:
    t: list[float] = field(default_factory=list)
    q: list[np.ndarray] = field(default_factory=list)
    out: list[ControlOutput] = field(default_factory=list)
    contact: list[ContactInput | None] = field(default_factory=list)
    pusher: list[float] = field(default_factory=list)

    def array(self, name: str) -> np.ndarray:
        return np.array([getattr(o, name) for o in self.out])

    @property
    def states(self) -> list[str]:
        return [o.state.value for o in self.out]

    @property
    def force_norm(self) -> np.ndarray:
        return np.array(
            [0.0 if c is None else float(np.linalg.norm(c.force)) for c in self.contact]
        )


def make_world(pusher: Pusher | None = None) -> World:
    world = World(load_description("lwr4p"), build_extra=None if pusher is None else pusher.build)
    if pusher is not None:
        pusher.attach(world)
    return world


def run(
    world: World,
    ctrl: ContactController,
    duration: float,
    pusher: Pusher | None = None,
    schedule: Callable[[float], float] | None = None,
    sense: Callable[[World, float], ContactInput | None] = truth_contact,
    log: Log | None = None,
) -> Log:
    """Close the loop for ``duration`` [s]; ``schedule(t)`` sets the pusher's spring target."""
    log = log or Log()
    steps = int(round(duration / world.config.fri.control_period_s))
    for _ in range(steps):
        s = world.joint_state()
        contact = sense(world, s.t)
        out = ctrl.step(s.t, s.q, contact)
        world.command_velocity(out.dq)
        if pusher is not None:
            if schedule is not None:
                pusher.target = schedule(s.t)
            pusher.apply(world)
            log.pusher.append(pusher.position(world))
        world.step_control_period()
        log.t.append(s.t)
        log.q.append(s.q)
        log.out.append(out)
        log.contact.append(contact)
    return log
