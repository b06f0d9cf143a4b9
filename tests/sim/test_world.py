"""The MuJoCo world agrees with the Pinocchio model; the FRI emulation tracks; ground truth."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from coexist.robot import load_description
from coexist.sim.world import OBSTACLE_CONAFFINITY, OBSTACLE_CONTYPE, World


@pytest.fixture(scope="module", params=["lwr4p", "panda"])
def world(request):
    with World(load_description(request.param)) as w:
        yield w


def test_world_agrees_with_model_on_100_random_states(world):
    robot = world.robot
    rng = np.random.default_rng(0)
    for _ in range(100):
        q = robot.random_configuration(rng)
        dq = rng.uniform(-2, 2, robot.n)
        world.set_qpos(q, dq)
        M = robot.mass_matrix(q)
        np.testing.assert_allclose(world.mass_matrix(), M, rtol=1e-6, atol=1e-6 * np.abs(M).max())
        h = robot.nonlinear_effects(q, dq)
        np.testing.assert_allclose(world.bias_force(), h, rtol=1e-6, atol=1e-6 * np.abs(h).max())
        for link in robot.link_names:
            T = robot.link_pose(q, link)
            Tw = world.link_pose(link)
            assert np.abs(Tw[:3, 3] - T[:3, 3]).max() < 1e-9
            assert np.abs(Tw[:3, :3] - T[:3, :3]).max() < 1e-9
        world.set_qpos(q)
        g = robot.gravity(q)
        np.testing.assert_allclose(world.bias_force(), g, rtol=1e-6, atol=1e-6 * np.abs(g).max())


def test_holds_posture_and_measures_gravity_torque(world):
    robot = world.robot
    q0 = np.clip(np.array([0.2, 0.4, -0.3, -1.2, 0.3, 1.0, 0.5]), robot.q_min, robot.q_max)
    world.reset(q0)
    for _ in range(100):
        world.step_control_period()
    s = world.joint_state()
    np.testing.assert_allclose(s.q, q0, atol=1e-6)
    np.testing.assert_allclose(s.tau, robot.gravity(s.q), atol=1e-3)


def test_velocity_command_is_tracked(world):
    robot = world.robot
    q0 = np.clip(np.array([0.2, 0.4, -0.3, -1.2, 0.3, 1.0, 0.5]), robot.q_min, robot.q_max)
    world.reset(q0)
    dq_cmd = np.array([0.2, -0.1, 0.15, 0.1, -0.2, 0.2, 0.3])
    world.command_velocity(dq_cmd)
    for _ in range(100):  # 0.5 s
        world.step_control_period()
    s = world.joint_state()
    np.testing.assert_allclose(s.dq, dq_cmd, atol=2e-3)
    np.testing.assert_allclose(s.q, q0 + dq_cmd * world.time, atol=5e-3)


def test_commands_are_clamped_to_velocity_limits(world):
    robot = world.robot
    q0 = (robot.q_min + robot.q_max) / 2
    world.reset(q0)
    world.command_velocity(10 * robot.dq_max)
    world.step(50)
    # the reference moved at the limit speed, not at the commanded 10x
    moved = world.joint_state().q - q0
    assert np.all(moved <= robot.dq_max * world.time * 1.05)
    assert np.all(moved >= robot.dq_max * world.time * 0.8)


def _ball(pos, radius=0.04):
    def build(spec: mujoco.MjSpec) -> None:
        body = spec.worldbody.add_body(name="ball", pos=pos)
        # a vertical slide: the ball cannot roll off the round link
        body.add_joint(type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1])
        body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[radius, 0, 0],
            mass=0.5,
            contype=OBSTACLE_CONTYPE,
            conaffinity=OBSTACLE_CONAFFINITY,
        )

    return build


def test_ground_truth_contact_force_explains_the_constraint_torque():
    # A ball pressed on link 4 by an applied force: the contact force reported, mapped through
    # J_c^T, must equal the torque MuJoCo's constraint solver put on the robot's joints.
    desc = load_description("lwr4p")
    q0 = np.array([0.0, 0.6, 0.0, -1.0, 0.0, 0.5, 0.0])
    probe = World(desc, q0=q0)
    T4 = probe.robot.link_pose(q0, "link4")
    start = T4[:3, 3] + T4[:3, :3] @ [0.0, 0.0, 0.1] + np.array([0.0, 0.0, -0.15])  # below it
    with World(desc, build_extra=_ball(start), q0=q0) as w:
        bid = w.model.body("ball").id
        for _ in range(400):
            w.data.xfrc_applied[bid, :3] = [0.0, 0.0, 20.0 + 0.5 * 9.81]
            w.step()
        contacts = w.contacts()
        assert contacts, "the ball should touch the robot"
        assert {c.link for c in contacts} <= {"link4", "link5", "link3"}
        total = sum(c.force for c in contacts)
        # the ball pushes up with about the applied 20 N (quasi-static)
        assert total[2] == pytest.approx(20.0, rel=0.05)
        tau_c = w.external_torque()
        dadr = w._dadr
        np.testing.assert_allclose(tau_c, w.data.qfrc_constraint[dadr], atol=1e-6)


def test_index_or_slice_reads_the_same_entries() -> None:
    from coexist.sim.world import index_or_slice

    a = np.arange(20.0) * 1.5
    evenly = ([3, 4, 5, 6], [7], [1, 3, 5, 7])  # a stride is a slice too (a view)
    for idx in (*evenly, [2, 4, 5], [5, 4, 3], [0, 1, 1], [2, 2]):
        got = index_or_slice(np.array(idx))
        assert isinstance(got, slice) == (idx in evenly)
        np.testing.assert_array_equal(a[got], a[np.array(idx)])


@pytest.mark.parametrize(
    ("given", "want"), [(None, "egl"), ("", "egl"), (" ", "egl"), ("osmesa", "osmesa")]
)
def test_offscreen_gl_backend_without_a_display(given: str | None, want: str) -> None:
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY")}
    if given is not None:
        env["MUJOCO_GL"] = given
    out = subprocess.run(
        [sys.executable, "-c", "import os, coexist; print(os.environ['MUJOCO_GL'])"],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.strip() == want
