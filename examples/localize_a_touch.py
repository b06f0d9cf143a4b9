"""Where a hand touches the arm, from one simulated Kinect V2 frame (SPEC section 3).

A capsule "hand" is pressed on link 4 of the LWR4+ in the MuJoCo world; the simulated Kinect
(noise on) gives a depth frame; the ContactLocalizer removes the robot from it and finds the
contact point, its link and its contact Jacobian. MuJoCo's own contact is printed beside it.

    python examples/localize_a_touch.py
"""

# ruff: noqa: I001  (coexist is imported before mujoco: it picks the offscreen GL backend)
from __future__ import annotations

import coexist  # noqa: F401
import mujoco
import numpy as np

from coexist.depth.localizer import ContactLocalizer, ContactPoint
from coexist.robot import load_description
from coexist.sim.sensors import SimulatedKinect
from coexist.sim.world import OBSTACLE_CONAFFINITY, OBSTACLE_CONTYPE, World, ContactTruth

Q = np.array([0.3, 0.6, 0.0, -1.0, 0.2, 0.5, 0.0])  # [rad]


def add_hand(spec: mujoco.MjSpec) -> None:
    body = spec.worldbody.add_body(name="hand", pos=[5, 5, 5], mocap=True)
    body.add_geom(
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        size=[0.04, 0.06, 0],  # radius, half-length [m]
        contype=OBSTACLE_CONTYPE,
        conaffinity=OBSTACLE_CONAFFINITY,
    )


def localize_touch() -> tuple[ContactPoint | None, list[ContactTruth], float]:
    """The estimate, MuJoCo's contacts of the hand, and the localisation time [s]."""
    world = World(load_description("lwr4p"), build_extra=add_hand, q0=Q)
    try:
        with SimulatedKinect(world, seed=0) as kinect:
            background = kinect.background()  # the empty scene: the table is no obstacle
            # press the hand's cap 2 mm into the camera-facing side of link 4
            T = world.robot.link_pose(Q, "link4")
            side = np.cross(T[:3, 2], kinect.camera.pose[:3, 3] - T[:3, 3])
            side /= np.linalg.norm(side)
            cap = T[:3, 3] + T[:3, :3] @ [0, 0, 0.1]
            world.data.mocap_pos[0] = cap + side * (0.06 + 0.1 - 0.002)
            quat = np.zeros(4)
            mujoco.mju_quatZ2Vec(quat, side)
            world.data.mocap_quat[0] = quat
            mujoco.mj_forward(world.model, world.data)
            frame = kinect.capture()
        loc = ContactLocalizer(world.robot)
        loc.filter_.set_background(background)
        # build the compiled kernels first (as a real-time loop must: after installing, that
        # takes tens of seconds, later runs load them from numba's cache)
        loc.warm_up(Q, [frame.camera])
        res = loc.localize(Q, frame)
        return res.contact, world.contacts(), res.timings.total
    finally:
        world.close()


def main() -> None:
    c, truth, seconds = localize_touch()
    if c is None:
        print("no contact point found")
        return
    print(
        f"estimated: {c.link} at {np.round(c.position, 3)} m, depth-space distance "
        f"{c.distance * 100:.1f} cm, J_c {c.jacobian.shape} ({seconds * 1e3:.0f} ms)"
    )
    for t in truth:
        err = np.linalg.norm(c.position - t.position) * 100
        print(
            f"MuJoCo:    {t.link} at {np.round(t.position, 3)} m ({err:.1f} cm from the estimate)"
        )


if __name__ == "__main__":
    main()
