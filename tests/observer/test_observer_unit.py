"""Momentum observer, detector and force estimation on exact synthetic data; bad input."""

from __future__ import annotations

import numpy as np
import pytest

from coexist.errors import InputError
from coexist.observer import (
    CollisionDetector,
    MomentumObserver,
    complete_along_normal,
    detect_events,
    estimate_force,
)
from coexist.robot import load_robot


@pytest.fixture(scope="module")
def lwr():
    return load_robot("lwr4p")


@pytest.mark.parametrize("gain, dt", [(50.0, 0.005), (20.0, 0.005), (100.0, 0.001)])
def test_step_response_reaches_63_percent_after_one_time_constant(lwr, gain, dt):
    # The arm at rest under a constant external torque: M ddq + g = tau + tau_c, ddq = 0,
    # so the torque sensors read tau = g(q) - tau_c.
    q = np.array([0.2, 0.7, -0.4, -1.1, 0.3, 0.9, 0.1])
    dq = np.zeros(7)
    tau_c = np.array([3.0, -5.0, 2.0, 4.0, -1.0, 0.5, 0.2])
    tau = lwr.gravity(q) - tau_c
    obs = MomentumObserver(lwr, gain)
    obs.step(q, dq, tau, dt)  # the torque is there from the start, r(0) = 0
    steps = int(round(1.0 / gain / dt))
    for _ in range(steps):
        r = obs.step(q, dq, tau, dt)
    np.testing.assert_allclose(r / tau_c, 1 - np.exp(-1), rtol=0.02)
    for _ in range(20 * steps):
        r = obs.step(q, dq, tau, dt)
    np.testing.assert_allclose(r, tau_c, rtol=1e-6)


def test_residual_is_zero_on_exact_free_motion(lwr):
    # A motion with exact torques (inverse dynamics): no external torque, residual ~ 0.
    dt = 0.005
    t = np.arange(0, 4, dt)
    w = np.linspace(0.6, 1.5, 7)
    q = 0.5 * np.sin(np.outer(t, w))
    dq = 0.5 * w * np.cos(np.outer(t, w))
    ddq = -0.5 * w**2 * np.sin(np.outer(t, w))
    tau = np.array([lwr.inverse_dynamics(*s) for s in zip(q, dq, ddq, strict=True)])
    r = MomentumObserver(lwr, 50.0).run(t, q, dq, tau)
    scale = np.abs(tau - np.array([lwr.gravity(x) for x in q])).max()
    # discretisation error of the trapezoidal momentum balance only: O(dt^2)
    assert np.abs(r).max() < 2e-3 * scale


def test_detector_hysteresis_and_events():
    det = CollisionDetector(np.array([1.0, 2.0]), release_ratio=0.5, release_time_s=0.02)
    t = np.arange(0, 1, 0.005)
    r = np.zeros((t.size, 2))
    r[40:60, 1] = 2.5  # above 2 Nm
    r[60:62, 1] = 0.8  # briefly below the release level: not long enough to end
    r[62:70, 1] = 1.5  # between release (1.0) and threshold (2.0): stays detected
    r[120:125, 0] = -1.2
    events = detect_events(t, r, det)
    assert len(events) == 2
    assert events[0].start == pytest.approx(t[40])
    assert events[0].end == pytest.approx(t[70 + 3])  # 4 samples (20 ms) below the release
    assert events[1].start == pytest.approx(t[120])


def test_force_estimate_full_rank_and_stacked(lwr):
    q = np.array([0.2, 0.7, -0.4, -1.1, 0.3, 0.9, 0.1])
    p4 = lwr.link_pose(q, "link4")[:3, 3] + [0.03, 0.05, 0.02]
    p6 = lwr.link_pose(q, "link6")[:3, 3] + [0.0, 0.06, 0.0]
    J4, J6 = lwr.contact_jacobian(q, "link4", p4), lwr.contact_jacobian(q, "link6", p6)
    F4, F6 = np.array([5.0, -12.0, 3.0]), np.array([-2.0, 1.0, 7.0])
    est = estimate_force(J4, J4.T @ F4)
    assert est.rank == 3 and est.full_rank
    np.testing.assert_allclose(est.force, F4, atol=1e-9)
    assert est.residual_nm < 1e-9
    both = estimate_force([J4, J6], J4.T @ F4 + J6.T @ F6)
    assert both.rank == 6
    np.testing.assert_allclose(both.force, np.r_[F4, F6], atol=1e-8)


def test_force_on_link_2_gives_only_what_is_observable(lwr):
    q = np.array([0.2, 0.7, -0.4, -1.1, 0.3, 0.9, 0.1])
    p = lwr.link_pose(q, "link2")[:3, 3] + np.array([0.05, 0.0, 0.1])
    J = lwr.contact_jacobian(q, "link2", p)
    F = np.array([4.0, 6.0, -3.0])
    est = estimate_force(J, J.T @ F)
    assert est.rank == 2 and not est.full_rank
    # the estimate is the observable part of F: its projection on the observable subspace
    B = est.observable
    np.testing.assert_allclose(est.force, B @ (B.T @ F), atol=1e-9)
    # and adding an unobservable force changes nothing
    null = np.linalg.svd(J.T)[2][-1]  # force direction that moves no joint
    np.testing.assert_allclose(estimate_force(J, J.T @ (F + 10 * null)).force, est.force, atol=1e-9)


def _link3_touch(lwr):
    """The paper's posture; a point 7 cm off link 3's axis, its outward normal, eq. 5's J_c."""
    q = np.array([0.0, 0.5, -0.6, -1.5, 0.0, 0.9, 0.0])
    T = lwr.link_pose(q, "link3")
    shoulder = lwr.link_pose(q, "link2")[:3, 3]
    axis = T[:3, 2]
    # square to link 3's axis, 0.07 m out, 0.27 m along it from the shoulder
    radial = np.cross(axis, [0.0, 1.0, 0.0])
    radial /= np.linalg.norm(radial)
    base = shoulder + axis * float(np.dot(T[:3, 3] - shoulder, axis))
    p = base + 0.07 * radial + 0.07 * axis
    return q, p, radial, axis, lwr.contact_jacobian(q, "link3", p)


def test_normal_prior_recovers_a_push_square_to_link_3(lwr):
    q, p, n, axis, J = _link3_touch(lwr)
    F = -12.0 * n  # pushed in, square to the surface
    est = estimate_force(J, J.T @ F)
    assert est.rank == 2  # the shoulder's axes meet: the line through them moves no joint
    eq5_err = np.linalg.norm(est.force - F) / 12.0
    assert eq5_err > 0.15  # what eq. 5 alone misses here
    done = complete_along_normal(est, n)
    np.testing.assert_allclose(done.force, F, atol=1e-9)
    np.testing.assert_allclose(J.T @ done.force, J.T @ F, atol=1e-9)  # explains r as before
    assert done.rank == 2 and done.observable is est.observable  # what was measured
    np.testing.assert_allclose(complete_along_normal(est, -3.0 * n).force, F, atol=1e-9)


@pytest.mark.parametrize("mu", [0.1, 0.3, 0.6])
def test_normal_prior_under_friction_is_bounded(lwr, mu):
    q, p, n, axis, J = _link3_touch(lwr)
    v = np.linalg.svd(J.T)[2][-1]
    c2 = float(np.dot(v, n)) ** 2
    for t in (axis, -axis):  # friction along the link, where the unobservable line runs
        F = 10.0 * (-n + mu * t)
        done = complete_along_normal(estimate_force(J, J.T @ F), n)
        # the completion's tangential part is at most the true one (10 mu), and the two
        # differ by a null-space force, whose tangential part bounds it by 1 / sqrt(1 - c^2)
        assert np.linalg.norm(done.force - F) <= 2 * 10.0 * mu / np.sqrt(1 - c2) + 1e-9
    # friction round the link moves the joints: observable, so recovered exactly
    F = 10.0 * (-n + mu * np.cross(axis, n))
    np.testing.assert_allclose(
        complete_along_normal(estimate_force(J, J.T @ F), n).force, F, atol=1e-9
    )


def test_normal_prior_leaves_full_rank_and_caps_an_unobservable_normal(lwr):
    q = np.array([0.2, 0.7, -0.4, -1.1, 0.3, 0.9, 0.1])
    p4 = lwr.link_pose(q, "link4")[:3, 3] + [0.03, 0.05, 0.02]
    J4 = lwr.contact_jacobian(q, "link4", p4)
    est = estimate_force(J4, J4.T @ np.array([5.0, -12.0, 3.0]))
    assert complete_along_normal(est, np.array([0.0, 0.0, 1.0])) is est
    # a normal nearly along the unobservable line: the push's size is not inferred
    q, p, n, axis, J = _link3_touch(lwr)
    v = np.linalg.svd(J.T)[2][-1]
    tilted = v + 0.05 * n
    F = -10.0 * tilted / np.linalg.norm(tilted)
    est = estimate_force(J, J.T @ F)
    for gain in (0.5, 2.0):
        added = complete_along_normal(est, tilted, max_gain=gain).force - est.force
        nf0 = abs(float(np.dot(tilted, est.force))) / np.linalg.norm(tilted)
        assert 0 < np.linalg.norm(added) <= gain * nf0 + 1e-12
    with pytest.raises(InputError, match="normal must be a finite nonzero"):
        complete_along_normal(est, np.zeros(3))
    with pytest.raises(InputError, match="normal must be a finite nonzero"):
        complete_along_normal(est, np.array([np.nan, 0.0, 1.0]))
    with pytest.raises(InputError, match="max_gain"):
        complete_along_normal(est, n, max_gain=0.0)
    both = estimate_force([J, J4], np.zeros(7))
    with pytest.raises(InputError, match=r"one contact's force \(3,\)"):
        complete_along_normal(both, n)


def test_wrench_option(lwr):
    q = np.array([0.2, 0.7, -0.4, -1.1, 0.3, 0.9, 0.1])
    p = lwr.link_pose(q, "link6")[:3, 3] + [0.0, 0.04, 0.02]
    Jw = np.vstack([lwr.contact_jacobian(q, "link6", p), lwr.link_jacobian(q, "link6")[3:]])
    w = np.array([3.0, -4.0, 5.0, 0.2, -0.1, 0.3])
    est = estimate_force(Jw, Jw.T @ w)
    assert est.rank == 6
    np.testing.assert_allclose(est.force, w, atol=1e-8)


def test_bad_input(lwr):
    obs = MomentumObserver(lwr)
    q = np.zeros(7)
    obs.step(q, q, q, 0.005)
    with pytest.raises(InputError, match="tau has non-finite"):
        obs.step(q, q, np.full(7, np.nan), 0.005)
    with pytest.raises(InputError, match=r"dq must have shape \(7,\)"):
        obs.step(q, np.zeros(6), q, 0.005)
    with pytest.raises(InputError, match="dt must be a finite time step > 0"):
        obs.step(q, q, q, 0.0)
    with pytest.raises(InputError, match="dt must be"):
        obs.step(q, q, q, -0.005)
    with pytest.raises(InputError, match="gains K_I must be finite and > 0"):
        MomentumObserver(lwr, np.array([50.0] * 6 + [0.0]))
    with pytest.raises(InputError, match="thresholds r_low"):
        CollisionDetector(np.array([1.0, -1.0]))
    with pytest.raises(InputError, match="shape"):
        CollisionDetector(np.ones(7)).step(np.ones(6), 0.005)
    with pytest.raises(InputError, match="non-finite"):
        CollisionDetector(np.ones(7)).step(np.full(7, np.nan), 0.005)
    with pytest.raises(InputError, match=r"dt must be a finite time step >= 0"):
        CollisionDetector(np.ones(7)).step(np.zeros(7), -0.005)
    with pytest.raises(InputError, match="contact Jacobian must be"):
        estimate_force(np.ones((3, 6)), np.ones(7))
    with pytest.raises(InputError, match="finite"):
        estimate_force(np.full((3, 7), np.nan), np.ones(7))
    from coexist.errors import UnknownNameError

    with pytest.raises(UnknownNameError, match="available links"):
        lwr.contact_jacobian(q, "link8", np.zeros(3))


def test_thresholds_file_errors(tmp_path):
    from coexist.errors import ConfigError
    from coexist.observer import Thresholds

    ones = np.ones(7)
    th = Thresholds(ones, 0 * ones, 50 * ones, 1.5, 0.05, ones, ones, "lwr4p", "m1.npz")
    path = tmp_path / "th.json"
    th.save(path)
    back = Thresholds.load(path, n_joints=7, robot="lwr4p")
    np.testing.assert_array_equal(back.r_low, th.r_low)
    with pytest.raises(ConfigError, match="nope.json does not exist .make it: coexist calibrate"):
        Thresholds.load(tmp_path / "nope.json")
    with pytest.raises(ConfigError, match="is a folder, not a file"):
        Thresholds.load(tmp_path)
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ConfigError, match="not a coexist thresholds file"):
        Thresholds.load(tmp_path / "bad.json")
    with pytest.raises(ConfigError, match="thresholds for 7 joints, robot has 9"):
        Thresholds.load(path, n_joints=9)
    with pytest.raises(ConfigError, match="calibrated for robot 'lwr4p', not 'panda'"):
        Thresholds.load(path, robot="panda")
