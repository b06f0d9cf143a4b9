"""Benchmarks of depth-space contact localisation (registered with :mod:`coexist.bench`).

One localisation = virtual render at the frame's q (padded + unpadded) + robot filter +
virtual render at the current q + distances + contact point, on a noisy simulated Kinect frame
of the LWR4+ with a capsule hand touching link 4.
"""

from __future__ import annotations

import numpy as np

from coexist.bench import Figure, register, time_call
from coexist.depth.backends import Backend

_Q = np.array([0.3, 0.6, 0.0, -1.0, 0.2, 0.5, 0.0])
_Q_NOW = _Q + 0.002  # the robot moved a little since the frame


def _scene(width: int, height: int, cameras: int = 1):  # type: ignore[no-untyped-def]
    import mujoco

    from coexist.depth.camera import Camera, look_at
    from coexist.depth.frame import DepthFrame
    from coexist.robot import load_description
    from coexist.sim.sensors import SimulatedKinect
    from coexist.sim.world import OBSTACLE_CONAFFINITY, OBSTACLE_CONTYPE, World, WorldConfig

    base = WorldConfig().default_camera()
    k = base.intrinsics.scaled(width, height)
    cams = [Camera(k, base.pose, "kinect")]
    if cameras > 1:
        cams.append(Camera(k, look_at([1.6, 1.4, 1.0], [-0.2, 0.0, 0.5]), "kinect2"))

    def hand(spec: mujoco.MjSpec) -> None:
        b = spec.worldbody.add_body(name="hand", pos=[5, 5, 5], mocap=True)
        b.add_geom(
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            size=[0.04, 0.06, 0],
            contype=OBSTACLE_CONTYPE,
            conaffinity=OBSTACLE_CONAFFINITY,
        )

    world = World(load_description("lwr4p"), cameras=cams, build_extra=hand, q0=_Q)
    sensors = [SimulatedKinect(world, c.name, seed=i) for i, c in enumerate(cams)]
    backgrounds = [s.background(3) for s in sensors]
    # the hand's cap pressed on the camera-facing side of link 4
    T = world.robot.link_pose(_Q, "link4")
    side = np.cross(T[:3, 2], cams[0].pose[:3, 3] - T[:3, 3])
    side /= np.linalg.norm(side)
    world.data.mocap_pos[0] = T[:3, 3] + T[:3, :3] @ [0, 0, 0.1] + side * (0.06 + 0.1 - 0.002)
    quat = np.zeros(4)
    mujoco.mju_quatZ2Vec(quat, side)
    world.data.mocap_quat[0] = quat
    mujoco.mj_forward(world.model, world.data)
    frames = [DepthFrame(0.0, s.capture().depth, s.camera) for s in sensors]
    for s in sensors:
        s.close()
    return world, frames, backgrounds


def _localizer(world, backgrounds, backend: str | Backend):  # type: ignore[no-untyped-def]
    from coexist.depth.filter import RobotFilter
    from coexist.depth.localizer import ContactLocalizer

    return ContactLocalizer(
        world.robot, backend=backend, robot_filter=RobotFilter(backend, backgrounds=backgrounds)
    )


@register("contact")
def bench_contact() -> list[Figure]:
    from coexist.depth.backends import default_backend_name

    fast = default_backend_name()
    figures: list[Figure] = []
    world, frames, bgs = _scene(512, 424)
    loc = _localizer(world, bgs, fast)
    q_now = _Q_NOW
    res = loc.localize(q_now, frames[0], q_frames=_Q)
    note = (
        f"{fast}: render at frame q + filter + render at current q + distances + contact "
        f"point, 512x424, hand on link 4 (found {res.contact.link if res.contact else None})"
    )
    figures.append(
        Figure(
            "contact.frame_ms",
            "ms",
            time_call(lambda: loc.localize(q_now, frames[0], q_frames=_Q), "ms", 100, 1),
            reference="contact.frame_ms_numpy",
            target=3.0,
            note=note,
        )
    )
    figures.append(
        Figure(
            "contact.update_ms",
            "ms",
            time_call(lambda: loc.update(q_now), "ms", 100, 1),
            note="the multi-rate step: render at current q + distances + contact point",
        )
    )
    ref = _localizer(world, bgs, "numpy")
    figures.append(
        Figure(
            "contact.frame_ms_numpy",
            "ms",
            time_call(lambda: ref.localize(q_now, frames[0], q_frames=_Q), "ms", 3, 1),
            note="the NumPy reference backend, same frame",
        )
    )
    for w, h in ((640, 480), (1280, 720)):
        world, frames, bgs = _scene(w, h)
        big = _localizer(world, bgs, fast)
        frame = frames[0]

        def one(big=big, frame=frame) -> None:  # type: ignore[no-untyped-def]
            big.localize(q_now, frame, q_frames=_Q)

        figures.append(
            Figure(
                f"contact.frame_ms_{w}x{h}",
                "ms",
                time_call(one, "ms", 50, 1),
                note=f"{fast}, as contact.frame_ms at {w}x{h}",
            )
        )
    world, frames, bgs = _scene(512, 424, cameras=2)
    loc = _localizer(world, bgs, fast)
    qf = [_Q, _Q]
    figures.append(
        Figure(
            "contact.frame_ms_2cams",
            "ms",
            time_call(lambda: loc.localize(q_now, frames, q_frames=qf), "ms", 50, 1),
            note=f"{fast}, two 512x424 cameras, candidates fused (the second camera sees the hand "
            "tie links 5 and 6 with link 4: the tie-break's second filtering included)",
        )
    )
    return figures
