"""InertiaErrorBound against a slow reference, its closed form, the detector's use of it, and
its effect in the MuJoCo world: an observer whose model's masses are 10 % off, on a contact-free
motion with abrupt velocity changes (false alarms against the fixed thresholds, none with the
bound) and a push during that motion (still detected)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coexist.errors import InputError
from coexist.observer import (
    CollisionDetector,
    InertiaErrorBound,
    MomentumObserver,
    calibrate,
    detect_events,
)
from coexist.robot import RobotModel, load_description, load_robot
from coexist.robot.mismatch import scale_link_masses
from coexist.sim.noise import JointNoise
from coexist.sim.world import World


@pytest.fixture(scope="module")
def lwr():
    return load_robot("lwr4p")


def _reference(robot, eps, K, t, q, dq):  # type: ignore[no-untyped-def]
    """The bound, one joint and one term at a time: the signed accelerations filtered, then
    their magnitudes weighted by the mass matrix's."""
    n = robot.n
    b = np.zeros((len(t), n))
    acc = np.zeros(n)
    for k in range(1, len(t)):
        dt = t[k] - t[k - 1]
        a = math.exp(-K * dt)
        for j in range(n):
            acc[j] = a * acc[j] + (1 - a) * (dq[k, j] - dq[k - 1, j]) / dt
        M = robot.mass_matrix(q[k])
        for i in range(n):
            b[k, i] = eps * sum(abs(M[i, j]) * abs(acc[j]) for j in range(n))
    return b


def test_bound_matches_the_slow_reference_and_its_closed_form(lwr):
    rng = np.random.default_rng(0)
    N = 60
    t = np.cumsum(rng.uniform(0.004, 0.006, N))  # uneven sampling: the filter per dt
    q = lwr.random_configuration(rng, 0.2) + np.cumsum(rng.normal(0, 0.01, (N, 7)), axis=0)
    dq = rng.normal(0, 1.0, (N, 7))
    bound = InertiaErrorBound(lwr, 0.07, 40.0)
    got = np.array(
        [bound.step(q[k], dq[k], t[k] - t[k - 1] if k else 0.0).copy() for k in range(N)]
    )
    np.testing.assert_allclose(got, _reference(lwr, 0.07, 40.0, t, q, dq), rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(bound.run(t, q, dq), got)  # run() resets, then steps
    with pytest.raises(InputError, match="run"):
        bound.run(t, q[:, :6], dq)
    # a single velocity step at rest: eps sum_j |M_ij| (1 - a) |step_j| / dt, then decays by a
    q0 = q[0]
    step = np.array([0.0, 0.5, 0.0, -1.0, 0.0, 0.0, 0.2])  # [rad/s]
    bound = InertiaErrorBound(lwr, 0.1, 50.0)
    bound.step(q0, np.zeros(7), 0.0)
    b1 = bound.step(q0, step, 0.005).copy()
    a = math.exp(-50.0 * 0.005)
    np.testing.assert_allclose(
        b1, (1 - a) * 0.1 * np.abs(lwr.mass_matrix(q0)) @ np.abs(step) / 0.005
    )
    b2 = bound.step(q0, step, 0.005)
    np.testing.assert_allclose(b2, a * b1)
    # a velocity that reverses every sample: the filtered acceleration, and the bound with it,
    # stays at about half of one reversal's (the residual sees as little), where filtering the
    # magnitudes would climb to the full one
    bound.reset()
    bound.step(q0, step, 0.0)
    for k in range(200):
        b = bound.step(q0, step if k % 2 else -step, 0.005).copy()
    one = 0.1 * np.abs(lwr.mass_matrix(q0)) @ np.abs(2 * step) / 0.005
    assert np.all(b <= 0.65 * one) and np.all(b >= 0.45 * (1 - a) * one)
    bound.reset()
    assert not bound.step(q0, step, 0.005).any()  # the first sample after a reset: 0
    assert not InertiaErrorBound(lwr, 0.0).step(q0, step, 0.005).any()


def test_bad_input(lwr):
    for eps in (-0.1, 1.0, float("nan")):
        with pytest.raises(InputError, match="inertia uncertainty"):
            InertiaErrorBound(lwr, eps)
    with pytest.raises(InputError, match="gains"):
        InertiaErrorBound(lwr, 0.1, 0.0)
    b = InertiaErrorBound(lwr, 0.1)
    b.step(np.zeros(7), np.zeros(7), 0.0)
    with pytest.raises(InputError, match="dt"):
        b.step(np.zeros(7), np.zeros(7), 0.0)
    with pytest.raises(InputError):
        b.step(np.full(7, np.nan), np.zeros(7), 0.005)
    det = CollisionDetector(np.ones(7))
    with pytest.raises(InputError, match="shape"):
        det.step(np.zeros(7), 0.005, np.zeros(6))
    with pytest.raises(InputError, match=">= 0"):
        det.step(np.zeros(7), 0.005, np.full(7, np.nan))
    with pytest.raises(InputError, match="shape"):
        detect_events(np.arange(3.0), np.zeros((3, 7)), det, np.zeros((2, 7)))


def test_detector_raises_the_onset_threshold_but_releases_against_its_own():
    det = CollisionDetector(np.full(2, 1.0), release_ratio=0.7, release_time_s=0.01)
    extra = np.array([0.5, 0.0])
    assert not det.step(np.array([1.4, 0.0]), 0.005, extra).detected  # 1.4 < 1 + 0.5
    d = det.step(np.array([1.6, 0.0]), 0.005, extra)
    assert d.detected and d.onset and d.ratio == pytest.approx(1.6 / 1.5)
    # once detected, the ratio is against the thresholds alone, whatever the extra
    d = det.step(np.array([0.9, 0.0]), 0.005, np.array([5.0, 0.0]))
    assert d.detected and d.ratio == pytest.approx(0.9)
    for _ in range(2):
        d = det.step(np.array([0.6, 0.0]), 0.005, np.array([5.0, 0.0]))
    assert not d.detected


Q0 = np.array([0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0])


def _jerky_run(desc, model_desc, eps, push=None):  # type: ignore[no-untyped-def]
    """Detection onsets [s from the start of the motion] on a contact-free motion whose joint
    velocity commands jump every 0.25 s by up to 3 rad/s (a random command, then its
    opposite, like a yielding arm and its return), 3 s, joint noise on, with thresholds
    calibrated (margin 2) on a smooth motion of the same world over the same postures and
    speeds, and the bound of ``eps`` (0: none). ``push``: (t [s],
    F (3,) [N]), a force step on link 4 from t on."""
    rng = np.random.default_rng(4)
    with World(desc, q0=Q0) as world:
        model = RobotModel(model_desc, base_pose=world.robot.base_pose)
        dt = world.config.fri.control_period_s
        body = world.model.body(
            World.ROBOT_PREFIX + world.robot.joint_names[world.robot.link_parent_joint("link4")]
        ).id
        push_at = [math.inf]

        def force(w: World) -> None:
            w.data.xfrc_applied[body] = 0.0
            if push is not None and w.data.time >= push_at[0]:
                T = w.link_pose("link4")
                p = T[:3, :3] @ np.array([0.0, 0.06, 0.1]) + T[:3, 3]
                w.data.xfrc_applied[body, :3] = push[1]
                w.data.xfrc_applied[body, 3:] = np.cross(p - w.data.xipos[body], push[1])

        world.add_step_callback(force)
        noisy = JointNoise().sampler(world.n, 5)
        slow = []
        # the calibration: a smooth motion over the same postures and speeds (up to 1.5 rad/s,
        # 0.4 rad about Q0) with accelerations under 6 rad/s^2
        for k in range(int(4.0 / dt)):
            world.command_velocity(1.5 * np.sin(2 * np.pi * 0.6 * k * dt) * np.ones(7))
            world.step_control_period()
            slow.append(noisy(world.joint_state()))
        th = calibrate(
            model,
            _log(slow),
            margin=2.0,
            torque_sampling="mean",
        ).r_low
        obs = MomentumObserver(model, torque_sampling="mean")
        bound = InertiaErrorBound(model, eps)
        det = CollisionDetector(th)
        t0 = world.data.time
        if push is not None:
            push_at[0] = t0 + push[0]
        onsets, cmd = [], np.zeros(7)
        for k in range(int(3.0 / dt)):
            if k % 50 == 0:
                cmd = rng.uniform(-1.5, 1.5, 7) if k % 100 == 0 else -cmd
            world.command_velocity(cmd)
            world.step_control_period()
            s = noisy(world.joint_state())
            r = obs.step(s.q, s.dq, s.tau, dt)
            d = det.step(r, dt, bound.step(s.q, s.dq, dt) if eps > 0 else None)
            if d.onset:
                onsets.append(s.t - t0)
    return onsets


def _log(states):  # type: ignore[no-untyped-def]
    from coexist.logs import JointLog

    t = np.array([s.t for s in states])
    dq = np.array([s.dq for s in states])
    return JointLog(
        t,
        np.array([s.q for s in states]),
        dq,
        np.gradient(dq, t, axis=0),
        np.array([s.tau for s in states]),
        True,
        "slow motion",
    )


def test_bound_removes_false_alarms_of_a_mass_mismatch_and_keeps_a_push():
    # the world's links 10 % off the observer's model at random. Measured: 10 false onsets
    # against the calibrated thresholds (at the jumps of the command), none with the bound of
    # eps = 0.1, none with it on the exact model (which alone gives one: the velocity jumps
    # inside a sample), and the 15 N push detected 5 ms after it starts
    desc = load_description("lwr4p")
    world_desc = scale_link_masses(desc, spread=0.1, seed=2)
    plain = _jerky_run(world_desc, desc, 0.0)
    bounded = _jerky_run(world_desc, desc, 0.1)
    exact = _jerky_run(desc, desc, 0.1)
    print(f"onsets: mismatch {np.round(plain, 3)}, with the bound {bounded}, exact model {exact}")
    assert len(plain) >= 3  # the mismatch does give false alarms
    assert bounded == [] and exact == []
    pushed = _jerky_run(world_desc, desc, 0.1, push=(1.12, np.array([0.0, 15.0, 0.0])))
    print(f"a 15 N push at 1.12 s: onsets {pushed}")
    assert pushed and 1.12 <= pushed[0] <= 1.12 + 0.05
