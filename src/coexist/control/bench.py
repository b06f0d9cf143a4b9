"""Benchmarks of the contact controller (registered with :mod:`coexist.bench`)."""

from __future__ import annotations

import numpy as np

from coexist.bench import Figure, register, time_call


@register("control")
def bench_control() -> list[Figure]:
    from coexist.control import ContactController, ContactInput, Hexagon, position_ik
    from coexist.robot import load_robot

    robot = load_robot("lwr4p")
    h = Hexagon()
    q0 = position_ik(robot, h.start, np.array([0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0]))
    T4 = robot.link_pose(q0, "link4")
    point = T4[:3, :3] @ [0.0, 0.06, 0.12] + T4[:3, 3]
    push = ContactInput(np.array([2.0, -10.0, 1.0]), "link4", point, True, None)

    def stepper(contact: ContactInput | None):
        """A controller stepped on a kinematic robot (q integrates the command), warmed up."""
        ctrl = ContactController(robot, h)
        k = [0]
        q = q0.copy()

        def step() -> None:
            k[0] += 1
            out = ctrl.step(0.005 * k[0], q, contact)
            q[:] += 0.005 * out.dq

        for _ in range(100):
            step()
        return ctrl, step

    relax_ctrl, relax = stepper(push)
    assert relax_ctrl.state.value == "relax"
    _, idle = stepper(None)

    # reference: the relax law (eq. 13) written plainly with numpy.linalg.pinv
    k_p, k_0, k_f, lam = 20.0, 5.0, 0.05, 0.8
    x_d, v_d = np.empty(3), np.empty(3)
    dq_prev = np.zeros(robot.n)
    J = np.empty((3, robot.n))

    def plain() -> None:
        h.sample(1.0, x_d, v_d)
        robot.ee_jacobian(q0, out=J)
        x = robot.ee_position(q0)
        Jp = np.linalg.pinv(J)
        P = np.eye(robot.n) - Jp @ J
        Jc = robot.contact_jacobian(q0, "link4", point)
        q0dot = k_0 * (q0 - q0) + np.linalg.pinv(Jc) @ (k_f * push.force)
        dq = Jp @ (v_d + k_p * (x_d - x)) + P @ q0dot
        dq += lam * P @ dq_prev
        np.clip(dq, -robot.dq_max, robot.dq_max, out=dq)

    # the abort's posture test (once per return from a posture far from q_c,d): an elbow
    # bent the other way, which the task's motion cannot lead back
    q_cd = np.array([-1.5, 0.6, -0.3, -1.4, 0.1, 0.9, 0.0])
    flipped = q_cd.copy()
    flipped[3] = 1.4
    tester = ContactController(robot, h)
    tester.q_cd = q_cd

    def posture_test() -> None:
        tester._posture_checked = False
        tester._posture_lost(flipped)

    return [
        Figure(
            "control.posture_test_ms",
            "ms",
            time_call(posture_test, unit="ms", repeat=20),
            note="the abort's posture test: a 3 s kinematic flow (150 steps), once per return",
        ),
        Figure(
            "control.step_us",
            "us",
            time_call(relax, repeat=300),
            reference="control.step_plain_us",
            target=100.0,
            note="one ContactController.step in relax (link-4 contact), LWR4+, observer excluded",
        ),
        Figure(
            "control.step_idle_us",
            "us",
            time_call(idle, repeat=300),
            note="one ContactController.step in idle (no contact)",
        ),
        Figure(
            "control.step_plain_us",
            "us",
            time_call(plain, repeat=300),
            note="the relax law with numpy.linalg.pinv and the public RobotModel calls",
        ),
    ]
