"""Benchmarks of the observer stage (registered with :mod:`coexist.bench`)."""

from __future__ import annotations

import math

import numpy as np

from coexist.bench import Figure, register, time_call
from coexist.robot.model import RobotModel


@register("observer")
def bench_observer() -> list[Figure]:
    from coexist.observer import (
        CollisionDetector,
        InertiaErrorBound,
        MomentumObserver,
        estimate_force,
    )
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

    bound = InertiaErrorBound(robot, 0.1)

    def bound_only() -> None:
        q, dq, _ = states[next(it) % 64]
        bound.step(q, dq, 0.005)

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
        Figure(
            "observer.inertia_bound_us",
            "us",
            time_call(bound_only),
            reference="observer.residual_only_us",
            note="InertiaErrorBound.step ([observer] inertia_uncertainty > 0), 7 joints",
        ),
        *_refine_figures(robot, rng),
    ]


def _refine_figures(robot: RobotModel, rng: np.random.Generator) -> list[Figure]:
    """``observer.refine_ms``: one ContactRefiner search (a press on link 6, the camera's
    point 6 cm off), the coarse and the fine passes; ``observer.refine_one_fine_pass_ms``:
    the same with only the coarse best fine-searched (``relink_margin=inf``), timed in the
    same run."""
    from coexist.experiments.observer_validation import sample_surface_point
    from coexist.observer import ContactRefiner

    cases = []
    for _ in range(16):
        q = robot.random_configuration(rng, margin=0.3)
        sp = sample_surface_point(robot, q, "link6", rng)
        r = robot.contact_jacobian(q, "link6", sp.position).T @ (-20.0 * sp.normal)
        d = rng.normal(size=3)
        cases.append((q, r, sp.position + 0.06 * d / np.linalg.norm(d)))

    def timed(refiner: ContactRefiner) -> np.ndarray:
        it = iter(range(10**12))

        def refine() -> None:
            q, r, prior = cases[next(it) % len(cases)]
            refiner.refine(q, r, prior, "link6")

        return time_call(refine, unit="ms", repeat=100)

    note = "ContactRefiner.refine, LWR4+ links 3-7 within 0.2 m, 2 cm then 5 mm samples"
    return [
        Figure(
            "observer.refine_ms",
            "ms",
            timed(ContactRefiner(robot)),
            reference="observer.refine_one_fine_pass_ms",
            note=note + ", a fine pass round each link's best",
        ),
        Figure(
            "observer.refine_one_fine_pass_ms",
            "ms",
            timed(ContactRefiner(robot, relink_margin=math.inf)),
            note=note + ", one fine pass",
        ),
    ]
