"""Benchmarks of the robot model (registered with :mod:`coexist.bench`)."""

from __future__ import annotations

import numpy as np

from coexist.bench import Figure, register, time_call


@register("model")
def bench_model() -> list[Figure]:
    from coexist.robot import load_robot

    robot = load_robot("lwr4p")
    rng = np.random.default_rng(0)
    states = [(robot.random_configuration(rng), rng.normal(size=robot.n)) for _ in range(64)]
    buf = robot.dynamics(*states[0], "link7")
    it = iter(range(10**12))

    def fused() -> None:
        q, dq = states[next(it) % 64]
        robot.dynamics(q, dq, "link7", out=buf)

    def separate() -> None:
        q, dq = states[next(it) % 64]
        robot.mass_matrix(q, out=buf.M)
        robot.coriolis_matrix(q, dq, out=buf.C)
        robot.gravity(q, out=buf.g)
        robot.link_jacobian(q, "link7", out=buf.J)

    return [
        Figure(
            "model.dynamics_us",
            "us",
            time_call(fused),
            reference="model.dynamics_separate_us",
            target=30.0,
            note="M, C, g and one link Jacobian, 7-joint LWR4+, one call",
        ),
        Figure(
            "model.dynamics_separate_us",
            "us",
            time_call(separate),
            note="the same four quantities by four public calls",
        ),
    ]
