"""A short simulated run of a robot in the world: joint motion, the Kinect's view, one picture."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from coexist._paths import output_dir
from coexist.errors import InputError
from coexist.robot import load_description
from coexist.sim.render import Renderer
from coexist.sim.world import World

#: A posture with the arm bent towards the -x workspace [rad] (LWR4+ joint order).
READY_POSTURE = np.array([0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0])


def run_demo(
    out_dir: Path,
    robot: str = "lwr4p",
    duration_s: float = 3.0,
    package_dirs: Sequence[str | Path] = (),
) -> list[Path]:
    """Move the arm with smooth joint-velocity commands for ``duration_s`` [s] and draw it.

    ``robot``: a built-in name or a URDF/MJCF path, its ``package://`` meshes looked up in
    ``package_dirs``.

    Writes ``demo.png`` (joint positions, measured minus gravity torque, and the Kinect's colour
    and depth images at the end) and ``demo.npz`` (the joint signals) into ``out_dir``.
    """
    from coexist._plotting import pyplot

    plt = pyplot()

    duration_s = float(duration_s)
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise InputError(f"duration_s: must be a finite time > 0 [s], got {duration_s}")
    output_dir(out_dir)
    desc = load_description(robot, package_dirs=package_dirs)
    with World(desc) as world:
        q0 = world.robot.posture(READY_POSTURE)  # any joints past the arm's (a gripper's) mid-range
        world.reset(q0)
        steps = int(round(duration_s / world.config.fri.control_period_s))
        rng = np.random.default_rng(0)
        amp = rng.uniform(0.1, 0.3, world.n)
        freq = rng.uniform(0.2, 0.6, world.n)
        log_t, log_q, log_tau, log_g = [], [], [], []
        for k in range(steps):
            t = k * world.config.fri.control_period_s
            world.command_velocity(amp * 2 * np.pi * freq * np.cos(2 * np.pi * freq * t) * 0.3)
            world.step_control_period()
            s = world.joint_state()
            log_t.append(s.t)
            log_q.append(s.q)
            log_tau.append(s.tau)
            log_g.append(world.robot.gravity(s.q))
        cam = world.cameras[0]
        intr = cam.intrinsics
        with Renderer(world.model, intr.width, intr.height) as r:
            rgb = r.rgb(world.data, cam.name)
            depth = r.depth(world.data, cam.name)
    t_arr, q_arr = np.array(log_t), np.array(log_q)
    tau_arr, g_arr = np.array(log_tau), np.array(log_g)
    fig, ax = plt.subplots(2, 2, figsize=(12, 8))
    ax[0, 0].plot(t_arr, q_arr)
    ax[0, 0].set(xlabel="t [s]", ylabel="q [rad]", title=f"{robot}: joint positions")
    ax[0, 1].plot(t_arr, tau_arr - g_arr)
    ax[0, 1].set(xlabel="t [s]", ylabel="tau - g(q) [Nm]", title="measured torque minus gravity")
    ax[1, 0].imshow(rgb)
    ax[1, 0].set(title=f"camera '{cam.name}' ({intr.width}x{intr.height})")
    ax[1, 0].axis("off")
    im = ax[1, 1].imshow(np.where(depth < intr.far, depth, np.nan), cmap="viridis")
    fig.colorbar(im, ax=ax[1, 1], label="depth [m]")
    ax[1, 1].set(title="depth")
    ax[1, 1].axis("off")
    fig.tight_layout()
    png = out_dir / "demo.png"
    fig.savefig(png, dpi=90)
    plt.close(fig)
    npz = out_dir / "demo.npz"
    np.savez(npz, t=t_arr, q=q_arr, tau=tau_arr, g=g_arr)
    return [png, npz]
