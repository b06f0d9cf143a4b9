"""Benchmarks of the simulation (registered with :mod:`coexist.bench`).

``sensor``: one frame of the LWR4+ world from the default Kinect V2 (512x424): MuJoCo's depth
render with the static scene rendered once (against the whole scene each frame), and the Kinect
noise (numba, drawing its numbers in the kernel, against the NumPy reference with its arrays).
``world``: one 1 kHz physics step of the LWR4+ world (FRI emulation and torque bookkeeping
around MuJoCo's step), against ``mj_step`` alone.
"""

from __future__ import annotations

import numpy as np

from coexist.bench import Figure, register, time_call

_Q = np.array([0.3, 0.6, 0.0, -1.0, 0.2, 0.5, 0.0])


@register("sensor")
def bench_sensor() -> list[Figure]:
    from coexist._optional import optional_module
    from coexist.robot import load_description
    from coexist.sim.render import Renderer
    from coexist.sim.sensors import KinectNoise, apply_noise_numpy, noise_draws
    from coexist.sim.world import World

    figures: list[Figure] = []
    with World(load_description("lwr4p"), q0=_Q) as world:
        cam = world.cameras[0]
        k = cam.intrinsics
        with (
            Renderer(world.model, k.width, k.height, samples=0) as fast,
            Renderer(world.model, k.width, k.height, samples=0, cache_static=False) as whole,
        ):
            for name, renderer, ref, note in (
                ("sensor.depth_ms", fast, "sensor.depth_whole_ms", "the static scene once"),
                ("sensor.depth_whole_ms", whole, None, "the whole scene each frame"),
            ):

                def one(r: Renderer = renderer) -> None:
                    r.depth(world.data, cam.name)

                samples = time_call(one, "ms", 60, 1)
                note = f"MuJoCo depth render, 512x424, {note}"
                figures.append(Figure(name, "ms", samples, reference=ref, note=note))
            exact = fast.depth(world.data, cam.name)
    noise = KinectNoise()
    rng = np.random.default_rng(0)
    compiled = optional_module("coexist.sim._noise_kernels") is not None
    figures.append(
        Figure(
            "sensor.noise_ms",
            "ms",
            time_call(lambda: noise.apply(exact, k.near, k.far, rng), "ms", 60, 1),
            reference="sensor.noise_numpy_ms",
            note=("numba" if compiled else "NumPy (numba not installed)")
            + f": Kinect noise on one 512x424 frame "
            f"({np.mean((exact >= k.near) & (exact <= k.far)) * 100:.0f} % in range)",
        )
    )

    def reference() -> None:
        key = noise.frame_key(rng)
        draws = noise_draws(exact.shape, key)
        apply_noise_numpy(exact, *draws, True, *noise._params(k.near, k.far))

    figures.append(
        Figure(
            "sensor.noise_numpy_ms",
            "ms",
            time_call(reference, "ms", 5, 1),
            note="the NumPy reference: noise_draws + apply_noise_numpy",
        )
    )
    return figures


@register("world")
def bench_world() -> list[Figure]:
    import mujoco

    from coexist.robot import load_description
    from coexist.sim.world import World

    with World(load_description("lwr4p"), q0=_Q) as world:
        world.command_velocity(np.full(world.n, 0.05))  # the arm moving, as in a run
        steps = time_call(lambda: world.step(5), "us", 300, 1) / 5.0
        m, d = world.model, world.data
        alone = time_call(lambda: mujoco.mj_step(m, d), "us", 300, 5)
    return [
        Figure(
            "world.step_us",
            "us",
            steps,
            reference="world.mj_step_us",
            note="World.step per 1 kHz physics step (5 per control period): the velocity "
            "reference, the dynamics feedforward, mj_step and the measured torque",
        ),
        Figure("world.mj_step_us", "us", alone, note="mujoco.mj_step alone, same world"),
    ]
