"""Benchmarks of the observer stage (registered with :mod:`coexist.bench`)."""

from __future__ import annotations

import numpy as np

from coexist.bench import Figure, register, time_call


@register("observer")
def bench_observer() -> list[Figure]:
    from coexist.observer import CollisionDetector, MomentumObserver, estimate_force
    from coexist.robot import load_robot

    robot = load_robot("lwr4p")
    obs = MomentumObserver(robot)
    det = CollisionDetector(np.full(robot.n, 2.0))
    rng = np.random.default_rng(0)
    states = [
        (robot.random_configuration(rng), rng.normal(size=robot.n), rng.normal(size=robot.n))
        for _ in range(64)
    ]
    Jc = np.empty((3, robot.n))
    it = iter(range(10**12))
    point = np.array([0.05, 0.0, 0.6])

    def step() -> None:
        q, dq, tau = states[next(it) % 64]
        r = obs.step(q, dq, tau, 0.005)
        det.step(r, 0.005)
        robot.contact_jacobian(q, "link4", point, out=Jc)
        estimate_force(Jc, r)

    def observer_only() -> None:
        q, dq, tau = states[next(it) % 64]
        obs.step(q, dq, tau, 0.005)

    return [
        Figure(
            "observer.step_us",
            "us",
            time_call(step),
            reference="observer.residual_only_us",
            target=50.0,
            note="residual + detection + contact Jacobian + force estimate, 7 joints",
        ),
        Figure("observer.residual_only_us", "us", time_call(observer_only)),
    ]
