"""The simulated world on MuJoCo: a table, the robot on it, a Kinect V2, room for obstacles.

The robot's bodies are built from the same Pinocchio model that coexist's estimators use
(joint placements, axes, inertias) and its geoms from the description's meshes, so simulator and
model agree to round-off (tested). The joint-level controller emulates the KUKA LWR's FRI
joint-velocity interface (:class:`FriConfig`): a velocity command at the control rate is
integrated into a joint reference, which a stiff joint impedance with gravity and Coriolis
feedforward tracks at the physics rate. The measured joint torque is what link-side torque
sensors see: the motor torque, which includes friction where the robot's model has friction
(the Panda).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import mujoco
import numpy as np
import pinocchio as pin

from coexist._vec import norm
from coexist.depth.camera import KINECT_V2, Camera, look_at
from coexist.errors import SimulationError
from coexist.robot.description import RobotDescription
from coexist.robot.model import RobotModel
from coexist.sim.render import STATIC_GROUP

#: MuJoCo site group of the link-frame markers (hidden in renders: a depth camera must not see
#: them)
MARKER_GROUP = 4


def index_or_slice(idx: np.ndarray) -> slice | np.ndarray:
    """``idx`` (k,) as the equal slice when its entries are evenly spaced and increasing (e.g.
    consecutive), else itself: indexing MuJoCo's state with a slice reads a view, with an array
    gathers a copy (1 kHz loops)."""
    idx = np.asarray(idx)
    if idx.ndim != 1 or not len(idx):
        return idx
    step = int(idx[1] - idx[0]) if len(idx) > 1 else 1
    start = int(idx[0])
    if step >= 1 and np.array_equal(idx, np.arange(start, start + step * len(idx), step)):
        return slice(start, start + step * (len(idx) - 1) + 1, step)
    return idx


@dataclass(frozen=True)
class FriConfig:
    """Joint-velocity interface emulation (KUKA FRI, joint position mode).

    Attributes:
        control_period_s: period of velocity commands [s] (FRI: 5 ms).
        bandwidth_hz: closed-loop bandwidth of the joint impedance [Hz]; the stiffness of joint
            j is ``max_q M_jj(q) (2 pi f)^2`` so every joint is at least that fast.
        damping_ratio: damping ratio of the joint impedance [-].
        clamp_velocity: clamp commands to the joint velocity limits (as the robot would).
    """

    control_period_s: float = 0.005
    bandwidth_hz: float = 30.0
    damping_ratio: float = 1.0
    clamp_velocity: bool = True


@dataclass(frozen=True)
class WorldConfig:
    """Layout and physics of the world. Lengths [m], times [s].

    The world frame has z up with the table top at z = 0; the robot base stands at
    ``robot_base`` on it, the task workspace lies on the -x side, and the camera looks at the
    robot from 2.2 m behind it (+x), as in the paper.
    """

    physics_dt: float = 0.001
    robot_base: tuple[float, float, float] = (0.0, 0.0, 0.0)
    table_size: tuple[float, float, float] = (1.6, 1.2, 0.05)  # full extents x, y, thickness
    table_center: tuple[float, float] = (-0.35, 0.0)
    camera_distance: float = 2.2
    camera_height: float = 0.9
    camera_target: tuple[float, float, float] = (-0.2, 0.0, 0.55)
    fri: FriConfig = field(default_factory=FriConfig)
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)

    def base_pose(self) -> np.ndarray:
        """(4, 4) pose of the robot base in the world (at ``robot_base``, unrotated)."""
        base = np.eye(4)
        base[:3, 3] = self.robot_base
        return base

    def default_camera(self) -> Camera:
        """The Kinect V2, ``camera_distance`` behind the robot base along +x."""
        eye = np.array(self.robot_base) + [self.camera_distance, 0.0, self.camera_height]
        return Camera(KINECT_V2, look_at(eye, self.camera_target), "kinect")


class JointState(NamedTuple):
    """What the robot's sensors give at one instant."""

    t: float  # [s]
    q: np.ndarray  # (n,) [rad]
    dq: np.ndarray  # (n,) [rad/s]
    tau: np.ndarray  # (n,) measured joint torque [Nm]


class ContactTruth(NamedTuple):
    """One simulator contact between a robot link and something else."""

    link: str  # robot link touched
    other: str  # name of the other geom's body
    position: np.ndarray  # (3,) world position [m]
    force: np.ndarray  # (3,) force on the robot, world frame [N]


def contact_weights(contacts: Sequence[ContactTruth]) -> np.ndarray:
    """(k,) each contact's force magnitude [N] (plus 1e-12: a weight for every contact)."""
    return np.array([norm(c.force) for c in contacts]) + 1e-12


def contact_centre(
    contacts: Sequence[ContactTruth], weights: np.ndarray | None = None
) -> np.ndarray:
    """(3,) the force-weighted mean of the contacts' positions, world [m] (``weights``:
    :func:`contact_weights` of them when already at hand)."""
    w = contact_weights(contacts) if weights is None else weights
    return np.sum([wi * c.position for wi, c in zip(w, contacts, strict=True)], 0) / w.sum()


#: Collision bits: robot geoms collide with the world and obstacles (bit 0) but not with each
#: other (adjacent link hulls overlap); obstacles use contype 1, conaffinity 3 (OBSTACLE_*).
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 2, 1
OBSTACLE_CONTYPE, OBSTACLE_CONAFFINITY = 1, 3


def _mat_to_quat(R: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).reshape(-1))
    return q


class World:
    """A MuJoCo world with one robot. Use as a context manager or call :meth:`close`.

    Args:
        robot: the robot's description.
        config: layout, physics and interface parameters.
        cameras: depth cameras (default: the Kinect V2 of ``config``).
        build_extra: called with the :class:`mujoco.MjSpec` before compiling, to add obstacles.
        q0: initial joint configuration [rad] (default: zeros clipped into the limits).
        model_for_control: the RobotModel the FRI emulation uses for gravity compensation
            (default: the world's own, i.e. exact).
    """

    ROBOT_PREFIX = "robot/"

    def __init__(
        self,
        robot: RobotDescription,
        config: WorldConfig | None = None,
        cameras: Sequence[Camera] | None = None,
        build_extra: Callable[[mujoco.MjSpec], None] | None = None,
        q0: np.ndarray | None = None,
    ) -> None:
        self.config = config or WorldConfig()
        self.robot = RobotModel(
            robot, base_pose=self.config.base_pose(), gravity=self.config.gravity
        )
        self.cameras = tuple(cameras) if cameras is not None else (self.config.default_camera(),)
        self.n = self.robot.n
        spec = self._build_spec(build_extra)
        try:
            self.model = spec.compile()
        except Exception as exc:
            raise SimulationError(f"MuJoCo cannot compile the world: {exc}") from exc
        self.spec = spec
        self.data = mujoco.MjData(self.model)
        m = self.model
        # the robot's entries of MuJoCo's arrays, read at 1 kHz: slices where consecutive
        self._qadr = index_or_slice(
            np.array(
                [m.jnt_qposadr[m.joint(self.ROBOT_PREFIX + j).id] for j in self.robot.joint_names]
            )
        )
        self._dadr = index_or_slice(
            np.array(
                [m.jnt_dofadr[m.joint(self.ROBOT_PREFIX + j).id] for j in self.robot.joint_names]
            )
        )
        self._geom_link: dict[int, str] = {}
        for gid in range(m.ngeom):
            name = m.geom(gid).name
            if name.startswith(self.ROBOT_PREFIX):
                self._geom_link[gid] = name[len(self.ROBOT_PREFIX) :].split("#")[0]
        self._pos_act = index_or_slice(
            np.array([m.actuator(f"pos/{j}").id for j in self.robot.joint_names])
        )
        self._ff_act = index_or_slice(
            np.array([m.actuator(f"ff/{j}").id for j in self.robot.joint_names])
        )
        self._q_ref = np.zeros(self.n)
        self._tau_applied = np.zeros(self.n)
        self._tau_sum = np.zeros(self.n)
        # the velocity reference as the 1 kHz step uses it, dq_ref dt and kv dq_ref: they change
        # only with the command (200 Hz, not 1 kHz)
        self._dq_ref_dt = np.zeros(self.n)
        self._damped_ref = np.zeros(self.n)
        self._v_before = np.zeros(self.n)
        self._friction_torque = np.zeros(self.n)
        # views of the robot's entries of MuJoCo's arrays (its joints are added first and in
        # order, its two actuators per joint alternate, so each is a slice): the 1 kHz step
        # reads and writes them in place, without indexing MjData at each use
        idx = (self._qadr, self._dadr, self._pos_act, self._ff_act)
        if not all(isinstance(i, slice) for i in idx):
            raise SimulationError(
                f"the robot's joints and actuators are not evenly spaced in MuJoCo's model: {idx}"
            )
        d = self.data
        self._qpos = d.qpos[self._qadr]
        self._qvel = d.qvel[self._dadr]
        self._qfrc_actuator = d.qfrc_actuator[self._dadr]
        self._qfrc_applied = d.qfrc_applied[self._dadr]
        self._ctrl_pos = d.ctrl[self._pos_act]
        self._ctrl_ff = d.ctrl[self._ff_act]
        self._tau_count = 0
        self._tau_last: np.ndarray | None = None
        self._substeps = max(1, round(self.config.fri.control_period_s / self.config.physics_dt))
        self._callbacks: list[Callable[[World], None]] = []
        self.reset(q0)

    # ----------------------------------------------------------------- building
    def _build_spec(self, build_extra: Callable[[mujoco.MjSpec], None] | None) -> mujoco.MjSpec:
        cfg = self.config
        spec = mujoco.MjSpec()
        spec.modelname = f"coexist_{self.robot.name}"
        # robot bodies carry explicit inertials (from the model); obstacles may use their geoms
        spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_AUTO
        spec.compiler.autolimits = True
        spec.compiler.degree = False  # ranges and angles in radians, as everywhere in coexist
        spec.option.timestep = cfg.physics_dt
        spec.option.gravity = cfg.gravity
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
        world = spec.worldbody
        world.add_light(pos=[0.5, 0.0, 3.0], dir=[0.0, 0.0, -1.0], diffuse=[0.8, 0.8, 0.8])
        tx, ty, tz = cfg.table_size
        world.add_geom(
            name="floor",
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[4, 4, 0.1],
            pos=[0, 0, -0.75],
            rgba=[0.6, 0.6, 0.6, 1],
            group=STATIC_GROUP,  # a fixed depth camera renders the static scene once
        )
        world.add_geom(
            name="table",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[tx / 2, ty / 2, tz / 2],
            pos=[cfg.table_center[0], cfg.table_center[1], -tz / 2],
            rgba=[0.55, 0.4, 0.3, 1],
            group=STATIC_GROUP,
        )
        self._add_robot(spec)
        for cam in self.cameras:
            self._add_camera(spec, cam)
        if build_extra is not None:
            build_extra(spec)
        return spec

    def _add_robot(self, spec: mujoco.MjSpec) -> None:
        pm = self.robot.model
        P = self.ROBOT_PREFIX
        bodies: dict[int, mujoco.MjsBody] = {0: spec.worldbody}
        # The largest diagonal of M over the workspace sets each joint's stiffness, so the
        # bandwidth is at least bandwidth_hz everywhere (higher where the arm is folded, which
        # the implicit damping keeps stable).
        rng = np.random.default_rng(0)
        samples = [self.home_configuration()] + [
            self.robot.random_configuration(rng, 0.0) for _ in range(64)
        ]
        Mjj = np.max([np.diag(self.robot.mass_matrix(q)) for q in samples], axis=0)
        w = 2 * np.pi * self.config.fri.bandwidth_hz
        self.stiffness = Mjj * w**2  # [Nm/rad]
        self.damping = 2 * self.config.fri.damping_ratio * Mjj * w  # [Nm s/rad]
        for jid in range(1, pm.njoints):
            placement = pm.jointPlacements[jid]
            name = pm.names[jid]
            body = bodies[pm.parents[jid]].add_body(
                name=P + name, pos=placement.translation, quat=_mat_to_quat(placement.rotation)
            )
            bodies[jid] = body
            inertia = pm.inertias[jid]
            if inertia.mass > 0:
                evals, evecs = np.linalg.eigh(inertia.inertia)
                if np.linalg.det(evecs) < 0:
                    evecs[:, 0] *= -1
                body.mass = inertia.mass
                body.ipos = inertia.lever
                body.iquat = _mat_to_quat(evecs)
                body.inertia = np.maximum(evals, 1e-12)
                body.explicitinertial = True
            axis, revolute = _joint_axis_and_type(pm, jid)
            jtype = mujoco.mjtJoint.mjJNT_HINGE if revolute else mujoco.mjtJoint.mjJNT_SLIDE
            j = jid - 1
            body.add_joint(
                name=P + name,
                type=jtype,
                axis=axis,
                range=[self.robot.q_min[j], self.robot.q_max[j]],
                limited=True,
            )
        # link frames as sites (for pose checks) and link geometry as geoms
        frames_of_joint: dict[str, pin.Frame] = {}
        for frame in pm.frames:
            if frame.type == pin.FrameType.BODY:
                frames_of_joint[frame.name] = frame
                bodies[frame.parentJoint].add_site(
                    name=P + "frame/" + frame.name,
                    pos=frame.placement.translation,
                    quat=_mat_to_quat(frame.placement.rotation),
                    size=[0.005, 0, 0],
                    group=MARKER_GROUP,  # not seen by the cameras
                )
        for k, lg in enumerate(self.robot.description.geometry):
            frame = frames_of_joint.get(lg.link)
            if frame is None:
                continue  # geometry of a link removed from the model (e.g. the Panda's hand)
            T = frame.placement.homogeneous @ lg.placement
            mesh_name = f"{P}mesh{k}"
            spec.add_mesh(
                name=mesh_name,
                uservert=lg.mesh.vertices.reshape(-1).tolist(),
                userface=lg.mesh.faces.reshape(-1).tolist(),
            )
            bodies[frame.parentJoint].add_geom(
                name=f"{P}{lg.link}#{k}",
                type=mujoco.mjtGeom.mjGEOM_MESH,
                meshname=mesh_name,
                pos=T[:3, 3],
                quat=_mat_to_quat(T[:3, :3]),
                rgba=[1.0, 0.45, 0.1, 1.0],
                contype=ROBOT_CONTYPE,
                conaffinity=ROBOT_CONAFFINITY,
                group=1,
            )
        for j, jname in enumerate(self.robot.joint_names):
            # Stiff impedance to the reference; the damping acts on velocity and is integrated
            # implicitly (implicitfast), which keeps a stiff joint stable at 1 kHz.
            act = spec.add_actuator(name=f"pos/{jname}", target=P + jname)
            act.trntype = mujoco.mjtTrn.mjTRN_JOINT
            act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
            act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
            act.gainprm[0] = self.stiffness[j]
            act.biasprm[:3] = [0.0, -self.stiffness[j], -self.damping[j]]
            ff = spec.add_actuator(name=f"ff/{jname}", target=P + jname)
            ff.trntype = mujoco.mjtTrn.mjTRN_JOINT
            ff.gaintype = mujoco.mjtGain.mjGAIN_FIXED
            ff.gainprm[0] = 1.0

    @staticmethod
    def _add_camera(spec: mujoco.MjSpec, cam: Camera) -> None:
        k = cam.intrinsics
        # MuJoCo cameras look along -z with y up: flip the OpenCV y and z axes.
        R = cam.pose[:3, :3] @ np.diag([1.0, -1.0, -1.0])
        c = spec.worldbody.add_camera(name=cam.name, pos=cam.pose[:3, 3], quat=_mat_to_quat(R))
        c.resolution = [k.width, k.height]
        c.sensor_size = [k.width, k.height]  # 1 "unit" per pixel: focal lengths in pixels
        c.focal_length = [k.fx, k.fy]
        # MuJoCo's principal point is measured from the image centre, both axes pointing
        # towards the image origin (checked pixel-exact against coexist's own rasteriser in
        # tests/sim/test_sensors.py)
        c.principal_length = [(k.width - 1) / 2 - k.cx, (k.height - 1) / 2 - k.cy]

    # ----------------------------------------------------------------- state
    def home_configuration(self) -> np.ndarray:
        """Zeros, moved inside the joint limits where zero is outside them [rad]."""
        q = np.zeros(self.robot.n)
        return np.clip(q, self.robot.q_min + 1e-3, self.robot.q_max - 1e-3)

    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return float(self.data.time)

    def reset(self, q0: np.ndarray | None = None) -> None:
        """Back to rest at ``q0`` [rad] (default: :meth:`home_configuration`), time 0."""
        mujoco.mj_resetData(self.model, self.data)
        q0 = self.home_configuration() if q0 is None else self.robot.check_q(q0, "q0")
        self._qpos[:] = q0
        self._q_ref[:] = q0
        self._set_dq_ref(0.0)
        mujoco.mj_forward(self.model, self.data)
        self._update_control()
        mujoco.mj_forward(self.model, self.data)
        self._tau_applied[:] = self._qfrc_actuator
        self._tau_sum[:] = 0.0
        self._tau_count = 0
        self._tau_last = None

    def set_qpos(self, q: np.ndarray, dq: np.ndarray | None = None) -> None:
        """Teleport the robot to ``q`` [rad] (and ``dq`` [rad/s]) and recompute (for checks)."""
        self._qpos[:] = self.robot.check_q(q)
        self._qvel[:] = 0.0 if dq is None else self.robot.check_q(dq, "dq")
        mujoco.mj_forward(self.model, self.data)

    def joint_state(self) -> JointState:
        """Joint positions, velocities and the measured joint torque (noise-free).

        The torque is that of an integrating sensor: the mean joint torque applied since the
        previous call (over one control period when called once per period), so that sampled
        torques explain the momentum change between samples exactly, as the observer assumes
        (see :class:`coexist.observer.MomentumObserver`, ``torque_sampling="mean"``).
        """
        d = self.data
        if self._tau_count:
            self._tau_last = self._tau_sum / self._tau_count
            self._tau_sum[:] = 0.0
            self._tau_count = 0
        tau = self._tau_last.copy() if self._tau_last is not None else self._tau_applied.copy()
        return JointState(float(d.time), self._qpos.copy(), self._qvel.copy(), tau)

    # ----------------------------------------------------------------- control
    def command_velocity(self, dq_cmd: np.ndarray) -> None:
        """Set the joint velocity command [rad/s], held until the next call (FRI semantics)."""
        dq_cmd = self.robot.check_q(dq_cmd, "dq_cmd")
        if self.config.fri.clamp_velocity:
            dq_cmd = np.clip(dq_cmd, -self.robot.dq_max, self.robot.dq_max)
        self._set_dq_ref(dq_cmd)

    def _set_dq_ref(self, dq: np.ndarray | float) -> None:
        np.multiply(dq, self.config.physics_dt, out=self._dq_ref_dt)
        np.multiply(self.damping, dq, out=self._damped_ref)

    def _update_control(self) -> None:
        # gravity and Coriolis/centrifugal feedforward (the LWR's joint controller has a
        # dynamic model too); the impedance then only corrects small errors. MuJoCo's state
        # is finite here (step checks it), so pinocchio is called without RobotModel's checks;
        # its result is its data's buffer, used at once
        h = pin.nonLinearEffects(self.robot.model, self.robot.data, self._qpos, self._qvel)
        ff = self._ctrl_ff
        np.add(h, self._damped_ref, out=ff)
        if self.robot.friction is not None:
            self.robot.friction.torque(self._qvel, out=self._friction_torque)
            ff += self._friction_torque
        np.copyto(self._ctrl_pos, self._q_ref)

    def add_step_callback(self, fn: Callable[[World], None]) -> None:
        """Call ``fn(world)`` before every physics step (pushers apply their forces there)."""
        self._callbacks.append(fn)

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps, integrating the velocity reference at each one."""
        m, d = self.model, self.data
        q_ref, dq_ref_dt, v_before = self._q_ref, self._dq_ref_dt, self._v_before
        q_min, q_max = self.robot.q_min, self.robot.q_max
        friction = self.robot.friction
        for _ in range(n):
            for fn in self._callbacks:
                fn(self)
            q_ref += dq_ref_dt
            # np.clip's result, without its dispatch overhead (the limits are ordered)
            np.maximum(q_ref, q_min, out=q_ref)
            np.minimum(q_ref, q_max, out=q_ref)
            self._update_control()  # (the friction torque at this velocity, too)
            if friction is not None:
                np.negative(self._friction_torque, out=self._qfrc_applied)
            np.copyto(v_before, self._qvel)
            mujoco.mj_step(m, d)
            # implicitfast integrates the impedance's damping at the new velocity: the torque
            # the joints really received over the step is qfrc_actuator - kv (v+ - v).
            np.subtract(self._qvel, v_before, out=v_before)
            np.multiply(v_before, self.damping, out=v_before)
            np.subtract(self._qfrc_actuator, v_before, out=self._tau_applied)
            self._tau_sum += self._tau_applied
            self._tau_count += 1
        if not np.isfinite(d.qpos).all():
            raise SimulationError(f"the simulation diverged at t = {d.time:.3f} s")

    def step_control_period(self) -> None:
        """Advance one control period (``fri.control_period_s``)."""
        self.step(self._substeps)

    # ----------------------------------------------------------------- ground truth
    def contacts(self) -> list[ContactTruth]:
        """Every active contact between a robot link and another body, force on the robot."""
        m, d = self.model, self.data
        out = []
        f6 = np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            l1, l2 = self._geom_link.get(c.geom1), self._geom_link.get(c.geom2)
            if (l1 is None) == (l2 is None):
                continue  # not involving the robot, or robot self-contact
            mujoco.mj_contactForce(m, d, i, f6)
            frame = c.frame.reshape(3, 3)  # rows: normal, tangent1, tangent2
            f_world = frame.T @ f6[:3]  # force of geom1 on geom2
            if l2 is not None:
                link, other_geom, force = l2, c.geom1, f_world
            else:
                link, other_geom, force = str(l1), c.geom2, -f_world
            other = m.body(m.geom_bodyid[other_geom]).name or m.geom(other_geom).name
            out.append(ContactTruth(str(link), other, c.pos.copy(), force))
        return out

    def external_torque(self, contacts: Sequence[ContactTruth] | None = None) -> np.ndarray:
        """(n,) true external joint torque ``sum J_c^T F`` of all contacts on the robot [Nm].

        Args:
            contacts: :meth:`contacts` of the current state, when the caller has them already.
        """
        q = self._qpos
        tau = np.zeros(self.n)
        for c in self.contacts() if contacts is None else contacts:
            tau += self.robot.contact_jacobian(q, c.link, c.position).T @ c.force
        return tau

    def link_pose(self, link: str) -> np.ndarray:
        """(4, 4) world pose of a link frame, from the simulator [m]."""
        try:
            s = self.data.site(self.ROBOT_PREFIX + "frame/" + link)
        except KeyError:
            self.robot.frame_id(link)  # raises UnknownNameError with the list
            raise
        T = np.eye(4)
        T[:3, :3] = s.xmat.reshape(3, 3)
        T[:3, 3] = s.xpos
        return T

    def mass_matrix(self) -> np.ndarray:
        """(n, n) MuJoCo's joint-space inertia of the robot at the current state."""
        M = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, self.data, M)
        return M[self._dadr, self._dadr]  # (slices: the robot's block)

    def bias_force(self) -> np.ndarray:
        """(n,) MuJoCo's ``C(q, dq) dq + g(q)`` at the current state [Nm]."""
        return self.data.qfrc_bias[self._dadr].copy()

    def close(self) -> None:
        """Release the simulator (renderers hold GL contexts; the world itself holds memory)."""
        self.data = None  # type: ignore[assignment]
        self.model = None  # type: ignore[assignment]

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _joint_axis_and_type(pm: object, jid: int) -> tuple[np.ndarray, bool]:
    """Axis of 1-DoF joint ``jid`` in its own frame and whether it is revolute.

    Read off the joint's motion subspace (its column of the local joint Jacobian), which works
    for every 1-DoF Pinocchio joint type (RX/RY/RZ, unaligned, prismatic).
    """
    data = pm.createData()  # type: ignore[attr-defined]
    q = pin.neutral(pm)
    pin.computeJointJacobians(pm, data, q)
    J = pin.getJointJacobian(pm, data, jid, pin.ReferenceFrame.LOCAL)
    S = J[:, pm.joints[jid].idx_v]  # type: ignore[attr-defined]
    if norm(S[3:]) > 1e-9:
        return S[3:] / norm(S[3:]), True
    if norm(S[:3]) > 1e-9:
        return S[:3] / norm(S[:3]), False
    raise SimulationError(f"joint {jid} has an empty motion subspace")
