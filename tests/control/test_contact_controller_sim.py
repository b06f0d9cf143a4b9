"""The contact controller closing the loop in the MuJoCo world (ground-truth force and point).

Scenarios share one reference run (idle, the paper's hexagon) and each adds a compliant pusher
(``ctl_sim.Pusher``) on link 3 or link 4.
"""

from __future__ import annotations

import numpy as np
import pytest
from ctl_sim import HEXAGON, Log, Pusher, make_world, run, start_posture, truth_contact

from coexist.control import ContactController, ContactInput, ControllerConfig, ControlState

T_C = 0.005
N_S = 20


@pytest.fixture(scope="module")
def reference() -> tuple[np.ndarray, Log]:
    world = make_world()
    q0 = start_posture(world)
    world.reset(q0)
    log = run(world, ContactController(world.robot, HEXAGON), 9.0)
    return q0, log


def _pusher_at(q: np.ndarray, link: str, z_local: float, f_max: float) -> Pusher:
    """A pusher on the horizontal line through a point of ``link`` at ``q``, pushing along -y."""
    probe = make_world()
    T = probe.robot.link_pose(q, link)
    point = T[:3, :3] @ [0.0, 0.0, z_local] + T[:3, 3]
    d = np.array([0.0, -1.0, 0.0])
    return Pusher(start=point - 0.16 * d, direction=d, f_max=f_max)


def _push_run(
    reference, link, z_local, f_max, t_push, t_release, duration=9.0, sense=None, config=None
):
    """Aim at where ``link`` is at ``t_push`` in the reference run, approach from then on."""
    q0, ref = reference
    pusher = _pusher_at(ref.q[int(round(t_push / T_C))], link, z_local, f_max)
    world = make_world(pusher)
    world.reset(q0)
    ctrl = ContactController(world.robot, HEXAGON, config)

    def schedule(t: float) -> float:  # approach at 10 cm/s, press, retract
        return min(0.1 * (t - t_push), 0.3) if t_push <= t < t_release else 0.0

    log = run(world, ctrl, duration, pusher, schedule, sense or truth_contact)
    return world, ctrl, log


def test_idle_tracks_the_hexagon_within_1mm(reference):
    q0, log = reference
    err = log.array("task_error")
    assert {o.state for o in log.out} == {ControlState.IDLE}
    assert err.max() <= 1e-3  # starts on the path: no transient to exclude
    x = log.array("x")
    assert np.abs(x[:, 0] + 0.55).max() <= 1e-3  # on the plane x = -0.55 m
    # a full lap of the 20 cm/s hexagon (0.89 m, 4.4 s + the 0.25 s start ramp) was covered
    assert np.ptp(x[:, 1]) > 0.29 and np.ptp(x[:, 2]) > 0.25
    dq = log.array("dq")
    assert np.all(np.abs(dq) <= make_world().robot.dq_max)


@pytest.fixture(scope="module")
def relax_run(reference):
    return _push_run(reference, "link4", 0.12, f_max=10.0, t_push=1.6, t_release=4.0)


def test_relax_keeps_the_path_and_moves_the_contact_point(reference, relax_run):
    _, ref = reference
    world, ctrl, log = relax_run
    fn = log.force_norm
    states = np.array(log.states)
    pushed = states == "relax"
    assert pushed.sum() * T_C > 1.5  # relax for most of the push
    assert 10.0 <= fn.max() <= 20.0 and "abort" not in states
    assert log.array("task_error").max() <= 5e-3
    # the contact point yields along the push (-y): follow the material point of the first contact
    k0 = int(np.argmax(pushed))
    c0 = log.contact[k0]
    T0 = world.robot.link_pose(log.q[k0], c0.link)
    local = T0[:3, :3].T @ (c0.point - T0[:3, 3])
    k1 = int(np.flatnonzero(pushed)[-1])
    T1 = world.robot.link_pose(log.q[k1], c0.link)
    moved = T1[:3, :3] @ local + T1[:3, 3] - c0.point
    push_dir = c0.force / np.linalg.norm(c0.force)
    assert moved @ push_dir > 0.02  # > 2 cm along the force
    # after the release the posture returns to the unperturbed one (same task instant)
    assert np.abs(log.q[-1] - ref.q[-1]).max() <= 1e-2


@pytest.fixture(scope="module")
def abort_run(reference):
    return _push_run(reference, "link3", 0.08, f_max=40.0, t_push=1.6, t_release=3.5)


def test_abort_switch_recovery_and_resume(abort_run):
    world, ctrl, log = abort_run
    fn = log.force_norm
    states = log.states
    dq = log.array("dq")
    ka = int(np.argmax(fn > 25.0))
    assert fn[ka] > 25.0
    assert states[ka] == "abort"  # the period in which ||F|| crosses F_abort
    # eq. 14: the first transition period moves the command by 1/N_s of the way
    window = np.abs(dq[ka - 1 : ka + N_S + 1]).max()
    assert np.abs(dq[ka] - dq[ka - 1]).max() <= window / N_S + 1e-9
    # after the release: the admittance error decays, back to idle, the task resumes
    last_abort = max(i for i, s in enumerate(states) if s == "abort")
    ea = np.linalg.norm(log.array("admittance_error"), axis=1)
    peak = int(np.argmax(ea))
    assert ea[peak] > 0.02 and ea[last_abort] <= 0.005
    assert states[-1] == "idle"
    err = log.array("task_error")
    assert err[last_abort] > 0.02  # the end effector had left its path in abort
    assert err[last_abort + 1 :].max() <= 5e-3  # re-entry from where it is: no jump back
    assert err[-200:].max() <= 1e-3  # back on the hexagon
    assert ctrl.task_time < log.t[-1] - 1.0  # the task clock stood still while in abort
    assert np.all(np.abs(dq) <= world.robot.dq_max)
    # resuming blends the command in: no jump at the switch back to idle
    k = last_abort + 1
    assert np.abs(dq[k] - dq[k - 1]).max() <= np.abs(dq[k - 1 : k + N_S + 1]).max() / N_S + 1e-9


def test_an_acceleration_bound_holds_through_abort_and_resume(reference, abort_run):
    # the strong push of the abort run with the command's change bounded by 15 rad/s^2
    cfg = ControllerConfig(max_acceleration=15.0)
    world, ctrl, log = _push_run(reference, "link3", 0.08, 40.0, 1.6, 3.5, config=cfg)
    dq = log.array("dq")
    assert np.abs(np.diff(dq, axis=0)).max() <= 15.0 * T_C + 1e-9
    states = log.states
    assert "abort" in states and states[-1] == "idle"
    assert log.array("task_error")[-200:].max() <= 1e-3  # back on the hexagon
    # without the bound the same push commands far larger changes
    assert np.abs(np.diff(abort_run[2].array("dq"), axis=0)).max() > 2 * 15.0 * T_C


def test_a_contact_that_comes_back_is_handled_again(reference):
    q0, ref = reference

    world, ctrl, log = _push_run(reference, "link4", 0.12, f_max=10.0, t_push=1.6, t_release=2.6)
    # a second push by the same pusher after the first was released
    pusher = _pusher_at(log.q[-1], "link4", 0.12, 10.0)
    world2 = make_world(pusher)
    world2.reset(log.q[-1])
    ctrl.reset()
    log2 = run(world2, ctrl, 2.5, pusher, lambda t: min(0.1 * t, 0.3) if t < 1.5 else 0.0)
    assert "relax" in log.states and "relax" in log2.states
    assert log2.states[-1] == "idle"


def test_vision_failure_stops_smoothly_and_resumes(reference):
    t_fail = 2.5

    def camera(world, t):
        c = truth_contact(world, t)
        if c is None or not t_fail <= t < 4.5:  # the camera is back at 4.5 s
            return c
        return ContactInput(c.force, None, None, True, None)  # camera lost: no point

    world, ctrl, log = _push_run(
        reference, "link4", 0.12, f_max=10.0, t_push=1.6, t_release=4.0, sense=camera
    )
    t = np.array(log.t)
    states = np.array(log.states)
    dq = log.array("dq")
    k_stop = int(np.argmax(states == "safe_stop"))
    assert states[k_stop - 1] == "relax"
    t_last_point = max(
        ti for ti, c in zip(t[:k_stop], log.contact, strict=False) if c and c.point is not None
    )
    assert 0.1 < t[k_stop] - t_last_point <= 0.1 + T_C + 1e-6
    # linear ramp to zero in N_s periods, then still (never along a stale J_c)
    ramp = dq[k_stop - 1 : k_stop + N_S + 1]
    step = np.abs(np.diff(ramp, axis=0)).max()
    assert step <= np.abs(ramp[0]).max() / N_S + 1e-9
    k_end = k_stop + int(np.argmax(states[k_stop:] != "safe_stop"))  # end of this safe stop
    assert (k_end - k_stop) * T_C > 1.0  # held while the pusher pressed on
    assert np.abs(dq[k_stop + N_S : k_end]).max() == 0.0
    # once the pusher has gone, the task resumes
    assert states[-1] == "idle"
    assert log.array("task_error")[-200:].max() <= 1e-3
