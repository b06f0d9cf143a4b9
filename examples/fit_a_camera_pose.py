"""Calibrate a depth camera's pose against the robot (the localisation needs it: SPEC eq. 8).

The LWR4+ is shown to the simulated Kinect V2 (noise on) in four postures; the pose we start
from is the true one moved by about 2 degrees and 3 cm, as a tape measure would give it. The fit
renders the robot at each posture and moves the pose until its depth agrees with the frames.

    python examples/fit_a_camera_pose.py
"""

# ruff: noqa: I001  (coexist is imported before mujoco: it picks the offscreen GL backend)
from __future__ import annotations

import coexist  # noqa: F401
import numpy as np

from coexist.depth.camera import Camera
from coexist.depth.camera_pose_fit import CameraPoseFit, fit_camera_pose, perturb_pose
from coexist.robot import load_description
from coexist.sim.sensors import SimulatedKinect
from coexist.sim.world import World

# the rough pose's error, in the camera frame: rotation vector [rad], shift [m]
ERROR = np.array([0.02, -0.025, 0.01, 0.02, 0.0, -0.02])


def fit() -> tuple[CameraPoseFit, Camera, Camera]:
    """The fit, the true camera and the rough one it started from."""
    with World(load_description("lwr4p")) as world:
        true = world.cameras[0]
        rng = np.random.default_rng(0)
        qs, frames = [], []
        with SimulatedKinect(world, seed=1) as kinect:
            for _ in range(4):
                q = world.robot.random_configuration(rng, 0.3)
                world.set_qpos(q)
                qs.append(q)
                frames.append(kinect.capture())
        rough = Camera(true.intrinsics, perturb_pose(true.pose, ERROR), true.name)
        return fit_camera_pose(world.robot, frames, qs, rough), true, rough


if __name__ == "__main__":
    result, true, rough = fit()
    d, a = result.shift_from(true.pose)
    print(
        f"rough pose: {np.linalg.norm(ERROR[3:]) * 100:.1f} cm, "
        f"{np.degrees(np.linalg.norm(ERROR[:3])):.2f} deg off"
    )
    print(
        f"fitted in {result.seconds:.1f} s ({result.evaluations} evaluations, each rendering the "
        f"4 views), "
        f"cost {result.initial_cost:.3f} -> {result.cost:.3f}"
    )
    print(f"fitted pose: {d * 1000:.2f} mm, {np.degrees(a):.3f} deg off the true one")
    print(f"depth RMS on the robot [mm]: {np.round(result.depth_rms * 1000, 1)} (the noise)")
    print("camera-to-world pose:")
    print(np.array2string(result.pose, precision=5, suppress_small=True))
