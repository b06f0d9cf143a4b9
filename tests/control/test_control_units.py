"""Unit checks: trajectories, damped pseudoinverse, joint limiter, configuration, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coexist.control import (
    ContactController,
    ContactInput,
    ControllerConfig,
    ControlState,
    DampedPseudoinverse,
    Hexagon,
    JointLimiter,
    PointToPoint,
    Waypoints,
)
from coexist.control.damped_pseudoinverse import smallest_eigenvalue_sym3
from coexist.errors import CoexistError, ConfigError, InputError, UnknownNameError
from coexist.robot import load_robot


@pytest.fixture(scope="module")
def lwr():
    return load_robot("lwr4p")


def _samples(traj, t_end, dt=1e-3):
    x, v = np.empty(3), np.empty(3)
    X, V = [], []
    for t in np.arange(0.0, t_end, dt):
        traj.sample(t, x, v)
        X.append(x.copy())
        V.append(v.copy())
    return np.array(X), np.array(V)


def test_hexagon_is_on_the_paper_plane_at_20_cm_per_s():
    h = Hexagon()
    X, V = _samples(h, 10.0)
    assert np.abs(X[:, 0] + 0.55).max() < 1e-12
    speed = np.linalg.norm(V, axis=1)
    assert speed.max() == pytest.approx(0.2, abs=1e-9)
    assert speed[0] == 0.0  # starts at rest
    assert np.abs(np.diff(V, axis=0)).max() < 3e-3  # continuous velocity (rounded corners)
    # velocity is the derivative of the position
    num = np.gradient(X, 1e-3, axis=0)
    assert np.abs(num - V)[1:-1].max() < 1e-3
    assert np.linalg.norm(h.position(0.0) - h.start) == 0.0


def test_point_to_point_and_waypoints_rest_at_the_ends():
    p = PointToPoint([0, 0, 0], [0.1, 0.2, 0.0], 2.0)
    np.testing.assert_allclose(p.position(2.5), [0.1, 0.2, 0.0])
    assert np.abs(p.velocity(2.0)).max() == 0.0
    np.testing.assert_allclose(p.position(1.0), [0.05, 0.1, 0.0])
    w = Waypoints([[0, 0, 0], [0.2, 0, 0], [0.2, 0.2, 0]], speed=0.1)
    np.testing.assert_allclose(w.position(w.duration + 1.0), [0.2, 0.2, 0.0], atol=1e-12)
    X, V = _samples(w, w.duration + 0.1)
    assert np.linalg.norm(V, axis=1).max() == pytest.approx(0.1, abs=1e-9)
    with pytest.raises(ConfigError):
        Waypoints([[0, 0, 0]], 0.1)
    with pytest.raises(ConfigError):
        PointToPoint([0, 0], [1, 1, 1], 1.0)


def test_closed_form_eigenvalue_and_damped_pseudoinverse():
    rng = np.random.default_rng(0)
    for _ in range(50):
        A = rng.normal(size=(3, 7))
        S = A @ A.T
        assert smallest_eigenvalue_sym3(S) == pytest.approx(np.linalg.eigvalsh(S)[0], abs=1e-9)
    pinv = DampedPseudoinverse(3, 7, 0.04, 0.04)
    J = rng.normal(size=(3, 7))
    np.testing.assert_allclose(pinv.compute(J), np.linalg.pinv(J), atol=1e-12)
    assert pinv.damping == 0.0
    # rank 2 (a singular contact Jacobian): bounded, no motion along the lost direction
    Js = J.copy()
    Js[2] = 0.0
    Jp = pinv.compute(Js)
    assert pinv.damping == pytest.approx(0.04)
    assert np.isfinite(Jp).all() and np.abs(Jp[:, 2]).max() == 0.0
    assert np.abs(pinv.compute(np.zeros((3, 7)))).max() == 0.0
    # a non-finite Jacobian is refused, not turned into a NaN command
    Jn = J.copy()
    Jn[1, 4] = np.nan
    with pytest.raises(InputError, match="Jacobian must be finite"):
        pinv.compute(Jn)


def test_joint_limiter_keeps_velocity_and_position_limits(lwr):
    lim = JointLimiter(lwr, 0.005)
    rng = np.random.default_rng(1)
    out = np.empty(7)
    for _ in range(200):
        q = lwr.random_configuration(rng, margin=0.0)
        a = rng.normal(size=7) * 3.0
        b = rng.normal(size=7) * 3.0
        dq = lim.apply(q, a, b, out)
        assert np.all(np.abs(dq) <= 0.95 * lwr.dq_max + 1e-12)
        q_next = q + dq * 0.005
        inside = (q > lwr.q_min + 0.05) & (q < lwr.q_max - 0.05)
        assert np.all(q_next[inside] <= lwr.q_max[inside] - 0.05 + 1e-12)
        assert np.all(q_next[inside] >= lwr.q_min[inside] + 0.05 - 1e-12)
    # inside the limits with room: the primary part is kept, the secondary scaled first
    q = np.zeros(7)
    a = 0.5 * lwr.dq_max
    b = 0.9 * lwr.dq_max
    dq = lim.apply(q, a, b, out)
    np.testing.assert_allclose(dq, 0.95 * lwr.dq_max)
    assert lim.scale_primary == 1.0 and lim.scale_secondary == pytest.approx(0.5)


def test_joint_limiter_command_is_continuous_across_a_position_margin(lwr):
    # joint 4 sweeps across its lower margin while the primary part drives it down: it stops
    # at its guard (or is driven back past the margin) and the other joints keep their
    # command, on both sides of the margin (no stall-then-release chatter)
    lim = JointLimiter(lwr, 0.005)
    out = np.empty(7)
    a = np.array([0.3, -0.2, 0.1, -0.4, 0.2, 0.0, 0.1])
    b = np.array([0.1, 0.1, -0.1, 0.0, 0.0, 0.1, 0.0])
    margin = lwr.q_min[3] + 0.05
    others = np.arange(7) != 3
    prev = None
    for delta in np.linspace(-1e-3, 1e-3, 41):
        q = np.zeros(7)
        q[3] = margin + delta
        dq = lim.apply(q, a, b, out).copy()
        np.testing.assert_allclose(dq[others], (a + b)[others])
        if delta >= 0.0:
            assert q[3] + dq[3] * 0.005 >= margin - 1e-12  # never past the margin
        else:
            assert dq[3] > 0.0  # driven back
        if prev is not None:
            assert np.abs(dq - prev).max() < 0.05  # continuous in q (the step is 50 urad)
        prev = dq


def test_joint_limiter_gives_the_task_velocity_back_through_the_free_joints(lwr):
    # joint 4 at its lower margin and a task velocity that needs it to go further: the clip
    # alone loses the task's direction; the redistribution (SNS) keeps J dq = J (a + b) with
    # the six other joints, every bound held
    lim, plain = JointLimiter(lwr, 0.005), JointLimiter(lwr, 0.005)
    q = np.array([0.2, 0.6, -0.4, lwr.q_min[3] + 0.05, 0.3, 0.8, 0.1])
    J = lwr.ee_jacobian(q)[:3].copy()
    a = DampedPseudoinverse(3, 7, 0.04, 0.04).compute(J) @ np.array([0.05, -0.1, 0.08])
    a[3] = -0.4  # joint 4 driven towards its limit, past its guard (the guard allows 0)
    b = np.zeros(7)
    lo, hi = (x.copy() for x in lim.bounds(q))
    assert lo[3] == 0.0 and a[3] < lo[3]
    dq_plain = plain.apply(q, a, b, np.empty(7)).copy()
    dq = lim.apply(q, a, b, np.empty(7), jacobian=J).copy()
    assert lim.redistributed and not plain.redistributed
    assert np.linalg.norm(J @ (a - dq_plain)) > 0.02  # the clip alone costs the task 2 cm/s
    np.testing.assert_allclose(J @ dq, J @ a, atol=1e-9)  # given back in full
    assert lim.task_velocity_lost < 1e-9
    assert dq[3] == 0.0  # joint 4 still held at its guard
    assert np.all(dq >= lo) and np.all(dq <= hi)
    # where the free joints cannot make it all up (velocity limits at 2 %), every bound still
    # holds and what is lost is reported, less than the plain clip loses
    tight, tight_plain = (JointLimiter(lwr, 0.005, velocity_margin=0.02) for _ in range(2))
    lo_t, hi_t = (x.copy() for x in tight.bounds(q))
    dq_t = tight.apply(q, a * 0.05, b, np.empty(7), jacobian=J).copy()
    ref_t = tight_plain.apply(q, a * 0.05, b, np.empty(7))
    assert np.all(dq_t >= lo_t) and np.all(dq_t <= hi_t)
    lost = np.linalg.norm(J @ (tight.scale_primary * a * 0.05 - dq_t))
    assert tight.task_velocity_lost == pytest.approx(lost)
    assert 0.0 < lost < np.linalg.norm(J @ (tight.scale_primary * a * 0.05 - ref_t))
    # no clip, nothing to give back; a wrong Jacobian shape is a clear error
    small = np.full(7, 0.01)
    np.testing.assert_array_equal(lim.apply(np.zeros(7), small, b, np.empty(7), jacobian=J), small)
    assert not lim.redistributed
    for where in (q, np.zeros(7)):  # at a guard or not
        with pytest.raises(InputError, match="jacobian must have shape"):
            lim.apply(where, a, b, np.empty(7), jacobian=J[:2])


def test_controller_keeps_the_task_while_a_joint_is_at_its_guard(lwr):
    # the end effector held still while the posture task (the null space) pulls joint 1 past
    # its lower limit: joint 1 stops at its guard either way; with the redistribution the
    # clipped share of the null-space motion is made up by the other joints and the end
    # effector stays put (measured: 0.05 mm), without it the clip moves it (17 mm)
    q0 = np.array([lwr.q_min[0] + 0.15, 0.5, -0.6, -1.5, 0.0, 0.9, 0.0])
    x0 = lwr.ee_position(q0)
    moved: dict[bool, float] = {}
    for redistribute in (True, False):
        cfg = ControllerConfig(limit_redistribution=redistribute)
        ctl = ContactController(lwr, PointToPoint(x0, x0 + 1e-9, 1.0), cfg)
        q = q0.copy()
        ctl.step(0.0, q, None)
        ctl.q_d = q0.copy()
        ctl.q_d[0] = lwr.q_min[0] - 0.3  # the posture asks for more than the joint has
        worst = 0.0
        for k in range(1, 400):  # 2 s
            q = q + ctl.step(k * 0.005, q, None).dq * 0.005
            worst = max(worst, float(np.linalg.norm(lwr.ee_position(q) - x0)))
        assert q[0] == pytest.approx(lwr.q_min[0] + 0.05, abs=1e-9)  # held at its guard
        moved[redistribute] = worst
    assert moved[True] < 5e-4
    assert moved[False] > 0.01
    with pytest.raises(ConfigError, match="limit_redistribution"):
        ControllerConfig(limit_redistribution=1)  # type: ignore[arg-type]


def test_controller_keeps_the_task_with_two_joints_at_their_guards(lwr):
    # the end effector held still while the posture pulls joints 1 and 3 past their lower
    # limits, from 40 random configurations with both 0.05-0.3 rad inside them. Where the
    # redistribution cannot cancel the clipped joints' share of the self-motion within the
    # free joints' velocity limits, the self-motion is scaled down (step 6). Measured: the
    # end effector within 0.09 mm in all 40, no command reversal; before step 6 three moved
    # 5-13 mm, one in a 130 ms cycle (joints 5 and 6 at their velocity limits, 0.4-0.6 m/s
    # of task velocity lost, then free motion)
    from coexist.experiments.metrics import chatter_ticks

    rng = np.random.default_rng(0)
    worst, flips = [], []
    for _ in range(40):
        q0 = lwr.random_configuration(rng, 0.2)
        q0[0] = lwr.q_min[0] + rng.uniform(0.05, 0.3)
        q0[2] = lwr.q_min[2] + rng.uniform(0.05, 0.3)
        x0 = lwr.ee_position(q0)
        ctl = ContactController(lwr, PointToPoint(x0, x0 + 1e-9, 1.0), ControllerConfig())
        q = q0.copy()
        ctl.step(0.0, q, None)
        ctl.q_d = q0.copy()
        ctl.q_d[[0, 2]] = lwr.q_min[[0, 2]] - 0.3
        moved, dqs = 0.0, []
        for k in range(1, 300):  # 1.5 s
            dq = ctl.step(k * 0.005, q, None).dq
            dqs.append(dq)
            q = q + dq * 0.005
            moved = max(moved, float(np.linalg.norm(lwr.ee_position(q) - x0)))
        assert np.all(q >= lwr.q_min + 0.05 - 1e-9)  # no joint past its guard
        worst.append(moved)
        flips.append(chatter_ticks(np.array(dqs)))
    assert max(worst) < 5e-4
    assert sum(flips) == 0


def test_joint_limiter_bounds_the_change_of_the_command(lwr):
    a_max = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])  # rad/s^2
    lim = JointLimiter(lwr, 0.005, max_acceleration=a_max)
    free = JointLimiter(lwr, 0.005)
    rng = np.random.default_rng(2)
    out, ref = np.empty(7), np.empty(7)
    prev = np.zeros(7)
    q = np.zeros(7)  # far from every position limit
    seen = set()
    for k in range(200):
        # a jumping primary part; a slow one beside a jumping secondary part; both slow
        slow = k % 3 != 0
        a = rng.normal(size=7) * 0.01 + prev if slow else rng.normal(size=7) * 2.0
        b = rng.normal(size=7) * (0.01 if k % 3 == 2 else 2.0)
        target = free.apply(q, a, b, ref).copy()
        dq = lim.apply(q, a, b, out, prev).copy()
        change = dq - prev
        assert np.all(np.abs(change) <= a_max * 0.005 + 1e-12)
        assert np.all(np.abs(dq) <= 0.95 * lwr.dq_max + 1e-12)
        if 0.0 < lim.scale_change < 1.0:
            # the secondary part gave way first: the primary part is kept, at the bound
            assert np.max(np.abs(change) / (a_max * 0.005)) == pytest.approx(1.0)
        elif lim.scale_change == 0.0:
            # the primary part alone changes too fast: its change scaled as a whole
            ca = free.apply(q, a, np.zeros(7), ref) - prev
            np.testing.assert_allclose(change, ca / np.max(np.abs(ca) / (a_max * 0.005)))
        else:
            np.testing.assert_array_equal(dq, target)
        seen.add(min(math.ceil(lim.scale_change), 1) + (lim.scale_change == 1.0))
        prev = dq
    assert seen == {0, 1, 2}  # each case met
    # a small change passes untouched; no previous command: no bound
    small = prev + 0.01
    np.testing.assert_array_equal(lim.apply(q, small, np.zeros(7), out, prev), small)
    assert lim.scale_change == 1.0
    np.testing.assert_array_equal(lim.apply(q, -prev, np.zeros(7), out), -prev)
    # the position guard keeps precedence: joints past their margin are driven back at once,
    # as without the bound (not at a_max)
    q_edge = lwr.q_max - 0.04
    dq = lim.apply(q_edge, np.full(7, 0.5), np.zeros(7), out, np.full(7, 0.5))
    np.testing.assert_array_equal(dq, free.apply(q_edge, np.full(7, 0.5), np.zeros(7), ref))
    assert np.all(dq < 0.0)
    with pytest.raises(ConfigError):
        ControllerConfig(max_acceleration=0.0)


def test_joint_limiter_brakes_a_self_motion_without_leaving_the_task(lwr):
    # the previous command turned joints 1 and 3 fast against each other in the task's null
    # space (a relax push near the shoulder); the new one asks that self-motion to stop at
    # once. Scaling the secondary part cannot bound that change; scaling the whole change (the
    # limiter without the task's projector) slows the end effector too; with the projector
    # the self-motion brakes at a_max and the task keeps its velocity
    a_max = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])  # rad/s^2
    lim = JointLimiter(lwr, 0.005, max_acceleration=a_max)
    q = np.array([0.0, -0.1, 0.2, -1.5, 0.0, 1.0, 0.0])
    J = lwr.ee_jacobian(q)[:3]
    pinv = DampedPseudoinverse(3, 7, 0.04, 0.04)
    Jp = pinv.compute(J, out=np.empty((7, 3)))
    P = np.eye(7) - Jp @ J
    # the task's velocity turns by 3 degrees in one period (a path's bend): 0.15 m/s
    a_prev = Jp @ np.array([0.15, 0.0, 0.0])
    a = Jp @ (0.15 * np.array([math.cos(0.05), math.sin(0.05), 0.0]))
    self_motion = P @ np.array([-1.5, 0.0, 1.5, 0.0, 0.0, 0.0, 0.0])  # [rad/s]
    prev = a_prev + self_motion
    out = np.empty(7)
    scaled = lim.apply(q, a, np.zeros(7), out, prev).copy()
    assert math.isnan(lim.carried)
    braked = lim.apply(q, a, np.zeros(7), out, prev, projector=P).copy()
    assert 0.0 < lim.carried < 1.0
    dv = a_max * 0.005
    for dq in (scaled, braked):
        assert np.max(np.abs(dq - prev) / dv) == pytest.approx(1.0)  # at the bound
    # the whole change scaled: the end effector keeps most of its old velocity
    assert np.linalg.norm(J @ scaled - J @ a) > 0.5 * np.linalg.norm(J @ (a - a_prev))
    np.testing.assert_allclose(J @ braked, J @ a, atol=1e-9)  # the new one, exactly
    # what is kept of the self-motion keeps its direction
    kept = braked - a
    np.testing.assert_allclose(
        kept / np.linalg.norm(kept), self_motion / np.linalg.norm(self_motion), atol=1e-9
    )
    # a change the secondary scaling can bound carries nothing
    lim.apply(q, a, self_motion * 0.99, out, prev, projector=P)
    assert lim.carried == 0.0
    with pytest.raises(InputError, match="projector"):
        lim.apply(q, a, np.zeros(7), out, prev, projector=np.eye(3))
    # bad input names the argument, never a broadcasting error or a NaN command
    for args, msg in (
        ((q[:6], a, a, out), r"q must be a numpy array of shape \(7,\), got ndarray of shape"),
        ((q, list(a), a, out), r"a must be a numpy array of shape \(7,\), got list"),
        ((q, a, np.full(7, np.nan), out), "b must be finite"),
        ((q, a, a, np.empty(3)), r"out must be a numpy array of shape \(7,\)"),
    ):
        with pytest.raises(InputError, match=msg):
            lim.apply(*args)
    with pytest.raises(InputError, match="dq_prev must be finite"):
        lim.apply(q, a, a, out, np.full(7, np.inf))


def test_config_defaults_are_the_papers_and_bad_values_raise():
    c = ControllerConfig()
    assert (c.f_relax, c.f_abort, c.k_0, c.k_f, c.k_a, c.k_e, c.k_n, c.n_s, c.forgetting) == (
        5.0, 25.0, 5.0, 0.05, 0.5, 3.5, 0.6, 20, 0.8,
    )  # fmt: skip
    assert c.release_force == 5.0
    np.testing.assert_array_equal(ControllerConfig(k_0=[1, 2, 3, 4, 5, 6, 7]).gain("k_0", 7),
                                  np.arange(1.0, 8.0))  # fmt: skip
    for bad in (
        {"f_relax": 30.0},
        {"forgetting": 1.0},
        {"n_s": 0},
        {"k_p": -1.0},
        {"k_a": math.nan},
        {"velocity_margin": 1.5},
    ):
        with pytest.raises(ConfigError):
            ControllerConfig(**bad)
    with pytest.raises(ConfigError):
        ContactController(load_robot("lwr4p"), Hexagon(), ControllerConfig(k_0=(1.0, 2.0)))


def _controller(lwr):
    from coexist.control import position_ik

    h = Hexagon()
    q0 = position_ik(lwr, h.start, np.array([0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0]))
    return ContactController(lwr, h), q0


def test_bad_input_raises_coexist_errors(lwr):
    ctrl, q0 = _controller(lwr)
    ctrl.step(0.0, q0, None)
    bad_q = q0.copy()
    bad_q[2] = np.nan
    with pytest.raises(InputError):
        ctrl.step(0.005, bad_q, None)
    with pytest.raises(InputError):
        ctrl.step(0.005, q0[:6], None)
    with pytest.raises(InputError):
        ctrl.step(0.005, q0, ContactInput(np.zeros(2)))
    with pytest.raises(InputError):
        ctrl.step(0.005, q0, ContactInput(np.array([1.0, np.inf, 0.0])))
    with pytest.raises(UnknownNameError):
        ctrl.step(0.005, q0, ContactInput(np.full(3, 4.0), "link9", np.zeros(3), True, 0.005))
    with pytest.raises(InputError):
        ctrl.step(0.005, q0, ContactInput(np.full(3, 4.0), None, np.zeros(3), True, 0.005))
    with pytest.raises(InputError):
        ctrl.step(0.005, q0, ContactInput(np.full(3, 4.0), "link4", np.zeros(4), True, 0.005))
    with pytest.raises(InputError):
        ctrl.step(-1.0, q0, None)  # time going backwards
    assert issubclass(InputError, CoexistError) and issubclass(UnknownNameError, CoexistError)


def test_singular_contact_jacobians_are_handled(lwr):
    ctrl, q0 = _controller(lwr)
    ctrl.step(0.0, q0, None)
    # a point on the axis of joint 1 on link 1: J_c of rank 0 (pure rotation about z): relax
    # with a damped pseudoinverse, finite and limited command
    T1 = lwr.link_pose(q0, "link1")
    on_axis = T1[:3, 3] + [0.0, 0.0, 0.05]
    out = None
    for k in range(1, 40):
        out = ctrl.step(0.005 * k, q0, ContactInput(np.array([0.0, 10.0, 0.0]), "link1", on_axis))
        assert np.isfinite(out.dq).all() and np.all(np.abs(out.dq) <= lwr.dq_max)
    assert out is not None and out.state is ControlState.RELAX
    # abort on it: the admittance cannot move the point, nothing blows up
    out = ctrl.step(0.2, q0, ContactInput(np.array([0.0, 40.0, 0.0]), "link1", on_axis))
    assert out.state is ControlState.ABORT and np.isfinite(out.dq).all()
    # a point on the fixed base is no usable contact point: the safe stop after the timeout
    ctrl2, _ = _controller(lwr)
    states = [
        ctrl2.step(0.005 * k, q0, ContactInput(np.full(3, 10.0), "base", np.zeros(3))).state
        for k in range(30)
    ]
    assert ControlState.RELAX not in states and states[-1] is ControlState.SAFE_STOP


def _abort_commands(lwr, q0, filter_hz, forces):
    """Commands of a controller held at q0 that aborts on a point of link 4 under ``forces``."""
    # K_a small enough that the command stays within the joint velocity limits
    cfg = ControllerConfig(force_filter_hz=filter_hz, max_contact_speed=math.inf, k_a=0.004)
    ctrl = ContactController(lwr, Hexagon(), cfg)
    point = (
        lwr.link_pose(q0, "link4")[:3, :3] @ [0.06, 0.0, 0.1] + lwr.link_pose(q0, "link4")[:3, 3]
    )
    out, states = [], []
    for k, f in enumerate(forces):
        o = ctrl.step(0.005 * k, q0, ContactInput(f, "link4", point, True, 0.005 * k))
        out.append(o.dq)
        states.append(o.state)
    return np.array(out), states


def test_the_force_filter_damps_a_force_that_reverses_every_period(lwr):
    # a force alternating about 40 N every 5 ms, the 100 Hz content of a contact loop that
    # oscillates: the admittance's answer to it is cut by a first-order low-pass's gain at
    # the Nyquist frequency, alpha / (2 - alpha); the mean answer is the same, and the states
    # see the force itself (the abort starts at the first period either way)
    _, q0 = _controller(lwr)
    n = 400
    sign = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    forces = [np.array([0.0, 40.0 + 6.0 * s, 0.0]) for s in sign]
    raw, st_raw = _abort_commands(lwr, q0, None, forces)
    filt, st_filt = _abort_commands(lwr, q0, 5.0, forces)
    assert st_raw == st_filt and st_raw[0] is ControlState.ABORT
    alpha = 1.0 - math.exp(-2.0 * math.pi * 5.0 * 0.005)
    late = slice(n - 100, n)  # past the blend (N_s) and the filter's settling

    def swing(dq):  # the period-2 component of the command [rad/s]
        return np.abs(np.diff(dq[late], axis=0)).mean(axis=0) / 2.0

    ratio = swing(filt).max() / swing(raw).max()
    assert swing(raw).max() > 0.02 and np.abs(raw).max() < 0.9 * lwr.dq_max.min()
    assert ratio == pytest.approx(alpha / (2.0 - alpha), rel=0.03), ratio
    np.testing.assert_allclose(filt[late].mean(0), raw[late].mean(0), atol=0.02 * np.abs(raw).max())
    assert ControllerConfig(force_filter_hz=0).force_filter_hz is None  # off
    for bad in (-1.0, math.inf, math.nan):
        with pytest.raises(ConfigError, match="force_filter_hz"):
            ControllerConfig(force_filter_hz=bad)


def test_the_motion_answers_its_own_force_and_the_states_the_whole_one(lwr):
    # ContactInput.motion_force: the relax term and the admittance answer it, the thresholds
    # see force. A push reported as 30 N (eq. 5's 20 N plus 10 N a prior filled in) aborts
    # and moves as a 20 N push that the states see as over 25 N
    _, q0 = _controller(lwr)
    point = (
        lwr.link_pose(q0, "link4")[:3, :3] @ [0.06, 0.0, 0.1] + lwr.link_pose(q0, "link4")[:3, 3]
    )
    cfg = ControllerConfig(max_contact_speed=math.inf, k_a=0.004)
    a, b = ContactController(lwr, Hexagon(), cfg), ContactController(lwr, Hexagon(), cfg)
    eq5, whole = np.array([0.0, 20.0, 0.0]), np.array([0.0, 20.0, 22.4])  # |whole| 30 N
    for k in range(60):
        t = 0.005 * k
        oa = a.step(t, q0, ContactInput(whole, "link4", point, True, t, motion_force=eq5))
        ob = b.step(t, q0, ContactInput(np.array([0.0, 26.0, 0.0]), "link4", point, True, t))
        assert oa.state is ob.state is ControlState.ABORT
        if k == 0:
            continue
        # b answers 26 N, a 20 N along the same direction: the commands scale alike
        np.testing.assert_allclose(oa.dq * 26.0, ob.dq * 20.0, atol=1e-6)
    with pytest.raises(InputError, match="motion_force"):
        a.step(0.5, q0, ContactInput(whole, "link4", point, True, 0.5, np.full(3, np.nan)))


def _until_idle(ctl, q, inp, t_max):  # type: ignore[no-untyped-def]
    """Step ``ctl`` with ``inp`` from ``q``, integrating its command at 200 Hz, until it is
    back in IDLE (at most ``t_max`` [s]): ``(the time it resumed [s] or None, q then)``."""
    for k in range(1, int(round(t_max / 0.005))):
        out = ctl.step(k * 0.005, q, inp)
        if out.state is ControlState.IDLE:
            return k * 0.005, q
        q = q + out.dq * 0.005
    return None, q


def test_a_return_in_the_other_elbow_branch_goes_back_in_joint_space(lwr):
    # an abort at the elbow (link 4's origin, which joints 4-7 do not move), released with the
    # arm back at x_c,d but the elbow bent the other way (q4 -1.4 -> +1.4 rad: the box of
    # `paper` can fold a yielding arm so). The task's motion cannot lead that posture back to
    # q_c,d, so the arm goes back in joint space and resumes there; a flange turned 0.8 rad
    # off (over RETURN_POSTURE_RAD, but the null space turns it back) resumes at once
    from coexist.control.contact_controller import RETURN_SPEED, RETURN_TOL_RAD

    q_cd = np.array([-1.5, 0.6, -0.3, -1.4, 0.1, 0.9, 0.0])
    x = lwr.ee_position(q_cd)
    elbow = lwr.link_pose(q_cd, "link4")[:3, 3]
    push = ContactInput(np.array([0.0, 0.0, 30.0]), "link4", elbow, True, 0.0)
    elbow_flip, flange_turn = np.zeros(7), np.zeros(7)
    elbow_flip[3], flange_turn[6] = 2.8, 0.8  # [rad]
    for offset, joint_space in ((elbow_flip, True), (flange_turn, False)):
        ctl = ContactController(lwr, PointToPoint(x, x + 1e-9, 1.0), ControllerConfig())
        assert ctl.step(0.0, q_cd, push).state is ControlState.ABORT
        q = q_cd + offset
        assert np.linalg.norm(lwr.link_pose(q, "link4")[:3, 3] - elbow) < 1e-9
        resumed, q = _until_idle(ctl, q, ContactInput(np.zeros(3), None, None, False), 20.0)
        assert resumed is not None
        print(f"resumed after {resumed:.2f} s, joint-space return: {joint_space}")
        assert ctl.posture_returns == int(joint_space)
        if joint_space:  # back at q_c,d, at the return's speed
            assert np.max(np.abs(q - q_cd)) <= RETURN_TOL_RAD + 1e-9
            assert resumed >= 2.8 / RETURN_SPEED  # measured 13.6 s
        else:
            assert resumed < 1.0  # measured 0.6 s
    # the paper's link-3 abort (seed 0, 30.5 s): joint 1 turned 2.1 rad about the base, which
    # the task's motion brings back, so no joint-space return
    q_cd = np.array([0.1954, 0.3659, -0.4963, -1.3519, 0.0148, 0.8901, -0.0002])
    q = np.array([-2.0934, -0.5185, -0.0753, -1.3606, 0.0146, 0.8908, 0.0])
    ctl = ContactController(lwr, PointToPoint(x, x + 1e-9, 1.0), ControllerConfig())
    ctl.q_cd = q_cd
    assert not ctl._posture_lost(q)
    ctl._reset_return()
    ctl.q_cd = np.array([-1.5, 0.6, -0.3, -1.4, 0.1, 0.9, 0.0])
    assert ctl._posture_lost(ctl.q_cd + [0, 0, 0, 2.8, 0, 0, 0])


def test_an_admittance_held_off_by_a_force_bias_returns_in_joint_space(lwr):
    # after an abort the force estimate keeps a bias (a model mismatch: 0.15 N here), which
    # holds the admittance where K_e e equals it, 4.3 cm from x_c,d, over admittance_tolerance
    # for good. An error that stops shrinking counts as a stall from RETURN_MIN_ERROR_M (1 cm)
    # on, so the arm goes back in joint space and resumes; with the 5 cm of before it stayed
    # in abort (`paper` with mass_spread 0.05, the identification and inertia_uncertainty 0.1:
    # from 48.8 s to the end of the run)
    from coexist.control.contact_controller import RETURN_MIN_ERROR_M

    q0 = np.array([0.2, 0.6, -0.3, -1.4, 0.1, 0.9, 0.0])
    x = lwr.ee_position(q0)
    T = lwr.link_pose(q0, "link4")
    point = T[:3, :3] @ [0.06, 0.0, 0.1] + T[:3, 3]
    cfg = ControllerConfig()
    ctl = ContactController(lwr, PointToPoint(x, x + 1e-9, 1.0), cfg)
    assert ctl.step(0.0, q0, ContactInput(np.array([0.0, 30.0, 0.0]), "link4", point)).state is (
        ControlState.ABORT
    )
    bias = np.array([0.0, 0.15, 0.0])  # [N], under RETURN_MAX_FORCE_N and f_release
    held = float(np.linalg.norm(bias)) / float(np.min(cfg.k_e))  # where the admittance rests
    assert RETURN_MIN_ERROR_M < held < 0.05
    resumed, _ = _until_idle(ctl, q0, ContactInput(bias, None, None, False), 30.0)
    assert resumed is not None
    print(f"resumed after {resumed:.2f} s")
