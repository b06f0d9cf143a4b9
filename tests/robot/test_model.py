"""RobotModel: dynamics identities, Jacobians against finite differences, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from coexist.errors import CoexistError, InputError, UnknownNameError
from coexist.robot import load_robot


def _states(robot, n=100, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield robot.random_configuration(rng), rng.uniform(-1.5, 1.5, robot.n)


def test_mass_matrix_symmetric_positive_definite(robot):
    for q, _ in _states(robot, 20):
        M = robot.mass_matrix(q)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0


def test_mdot_minus_2c_is_skew(robot):
    eps = 1e-5
    for q, dq in _states(robot, 100):
        Mdot = (robot.mass_matrix(q + eps * dq) - robot.mass_matrix(q - eps * dq)) / (2 * eps)
        N = Mdot - 2 * robot.coriolis_matrix(q, dq)
        assert np.abs(N + N.T).max() < 1e-8


def test_coriolis_matrix_gives_nonlinear_effects(robot):
    for q, dq in _states(robot, 20):
        h = robot.coriolis_matrix(q, dq) @ dq + robot.gravity(q)
        np.testing.assert_allclose(h, robot.nonlinear_effects(q, dq), atol=1e-10)


def test_inverse_dynamics_consistent_with_matrices(robot):
    rng = np.random.default_rng(1)
    for q, dq in _states(robot, 20):
        ddq = rng.normal(size=robot.n)
        tau = robot.inverse_dynamics(q, dq, ddq, with_friction=False)
        expect = robot.mass_matrix(q) @ ddq + robot.nonlinear_effects(q, dq)
        np.testing.assert_allclose(tau, expect, atol=1e-9)
        np.testing.assert_allclose(robot.forward_dynamics(q, dq, tau), ddq, atol=1e-8)


def test_contact_jacobian_matches_finite_differences(robot):
    rng = np.random.default_rng(2)
    eps = 1e-6
    for q, _ in _states(robot, 30):
        link = robot.description.contact_links[rng.integers(len(robot.description.contact_links))]
        T = robot.link_pose(q, link)
        local = rng.uniform(-0.1, 0.1, 3)
        point = T[:3, :3] @ local + T[:3, 3]
        J = robot.contact_jacobian(q, link, point)
        Jfd = np.empty_like(J)
        for j in range(robot.n):
            dq = np.zeros(robot.n)
            dq[j] = eps
            Tp, Tm = robot.link_pose(q + dq, link), robot.link_pose(q - dq, link)
            Jfd[:, j] = ((Tp[:3, :3] - Tm[:3, :3]) @ local + Tp[:3, 3] - Tm[:3, 3]) / (2 * eps)
        np.testing.assert_allclose(J, Jfd, atol=1e-6)
        # columns of joints after the link's joint are zero (eq. 10)
        k = robot.link_parent_joint(link)
        assert np.all(J[:, k + 1 :] == 0)


def test_fused_dynamics_equals_separate_calls(robot):
    for q, dq in _states(robot, 10):
        d = robot.dynamics(q, dq, robot.ee_frame)
        np.testing.assert_allclose(d.M, robot.mass_matrix(q), atol=1e-12)
        np.testing.assert_allclose(d.C, robot.coriolis_matrix(q, dq), atol=1e-12)
        np.testing.assert_allclose(d.g, robot.gravity(q), atol=1e-12)
        np.testing.assert_allclose(d.J, robot.link_jacobian(q, robot.ee_frame), atol=1e-12)


def test_out_buffers_are_filled_in_place(robot):
    q, dq = next(_states(robot, 1))
    M = np.empty((robot.n, robot.n))
    g = np.empty(robot.n)
    assert robot.mass_matrix(q, out=M) is M
    assert robot.gravity(q, out=g) is g
    np.testing.assert_allclose(g, robot.gravity(q))


def test_momentum_is_mass_times_velocity(robot):
    q, dq = next(_states(robot, 1))
    np.testing.assert_allclose(robot.momentum(q, dq), robot.mass_matrix(q) @ dq)


def test_base_pose_moves_links_but_not_joint_dynamics():
    base = np.eye(4)
    base[:3, 3] = [0.3, -0.2, 0.1]
    a, b = load_robot("lwr4p"), load_robot("lwr4p", base_pose=base)
    q = np.array([0.1, 0.5, -0.3, -1.0, 0.2, 0.8, 0.0])
    np.testing.assert_allclose(b.ee_position(q), a.ee_position(q) + base[:3, 3], atol=1e-12)
    np.testing.assert_allclose(b.mass_matrix(q), a.mass_matrix(q), atol=1e-12)
    np.testing.assert_allclose(b.gravity(q), a.gravity(q), atol=1e-12)


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros(6), r"shape \(7,\)"),
        (np.array([0, 0, np.nan, 0, 0, 0, 0.0]), "non-finite"),
        (np.array([0, 0, 0, np.inf, 0, 0, 0.0]), "non-finite"),
        (np.zeros((7, 1)), r"shape \(7,\)"),
    ],
)
def test_bad_q_raises_clear_error(bad, match):
    robot = load_robot("lwr4p")
    with pytest.raises(InputError, match=match):
        robot.mass_matrix(bad)
    with pytest.raises(CoexistError, match=match):
        robot.link_pose(bad, "link3")


def test_unknown_link_lists_the_valid_ones():
    robot = load_robot("lwr4p")
    with pytest.raises(UnknownNameError, match="available links: base, link1") as info:
        robot.link_jacobian(np.zeros(7), "link9")
    assert "link7" in info.value.available


def test_unknown_robot_lists_builtins():
    with pytest.raises(UnknownNameError, match="lwr4p, panda, panda_hand"):
        load_robot("ur5")
