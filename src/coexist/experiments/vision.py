"""The vision process of the multi-rate system: depth frames rendered, noised and filtered on
threads of their own (one per camera), as the paper runs vision in its own process.

Determinism: a frame is captured at simulated time ``t_f`` (a copy of the simulator state and the
robot's configuration then); its filtered result is handed to the contact estimation at
``t_f + latency`` simulated time (default one frame period, about a Kinect's latency). The main
loop waits for the worker when it is late, so results never depend on the host's speed, only the
wall time does. Each camera's worker owns its GL context, its renderer, its noise stream and its
kinematics: nothing it touches is shared with the main loop or the other cameras, and the
filtered frames are handed over in camera order.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Sequence
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from coexist._optional import optional_module
from coexist.depth.camera import Camera
from coexist.depth.filter import BackgroundModel, FilteredFrame, RobotFilter
from coexist.depth.frame import DepthFrame
from coexist.depth.virtual import VirtualRenderer
from coexist.errors import SimulationError
from coexist.robot.description import RobotDescription
from coexist.robot.model import RobotModel
from coexist.sim.sensors import KinectNoise


@dataclass
class _Job:
    t: float
    data: list[mujoco.MjData]  # the state at ``t``, one copy per camera's worker
    q: np.ndarray
    ready_at: float
    result: list[FilteredFrame | None]
    error: list[BaseException | None]
    done: list[threading.Event]


def _shared_team() -> AbstractContextManager[None]:
    """The numba thread team of a thread that runs kernels beside another (no numba: none)."""
    kernels = optional_module("coexist.depth._numba_kernels")
    if kernels is None:
        return nullcontext()
    return kernels._team(kernels.shared_team_size())


class VisionPipeline:
    """Depth cameras of a world on worker threads, one per camera: render, noise, robot filter.

    Args:
        model: the world's compiled ``mujoco.MjModel``.
        description: the robot (for the virtual render of the filter).
        base_pose: (4, 4) robot base pose in the world.
        cameras: the depth cameras (MuJoCo cameras of the same names exist in ``model``).
        rate_hz: frame rate [Hz].
        noise: Kinect noise model.
        seed: noise seed (camera ``i`` draws from its own stream, seeded ``seed + i``).
        padding: virtual robot padding [m].
        background_data: a simulator state of the empty scene (robot hidden) for the
            background model, or None for no background model.
        backend: kernel backend name (None: default).
        latency_s: simulated delay from capture to availability [s] (default: 1 / rate).
        warm_up_q: (n,) a configuration [rad] at which each worker runs one frame through
            every kernel before the pipeline is ready, so that a real-time loop does not wait
            for their first build (tens of seconds after installing; then loaded from numba's
            cache in well under a second); None: no warm-up.

    ``seconds``: wall time [s] of each camera frame's render, noise and filter;
    ``warm_up_seconds``: wall time [s] of each camera's warm-up (0 without one).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        description: RobotDescription,
        base_pose: np.ndarray,
        cameras: Sequence[Camera],
        rate_hz: float,
        noise: KinectNoise,
        seed: int,
        padding: float,
        background_data: mujoco.MjData | None,
        backend: str | None = None,
        latency_s: float | None = None,
        warm_up_q: np.ndarray | None = None,
    ) -> None:
        self.model = model
        self.cameras = list(cameras)
        self.period = 1.0 / rate_hz
        self.latency = self.period if latency_s is None else float(latency_s)
        self.noise = noise
        self._pending: list[_Job] = []
        self._next_capture = 0.0
        # the states handed to the workers: each camera's worker reads its own copy
        self._data_pool = [[mujoco.MjData(model) for _ in self.cameras] for _ in range(3)]
        self._pool_i = 0
        self.seconds: list[float] = []
        self.warm_up_q = None if warm_up_q is None else np.array(warm_up_q, dtype=float)
        self.warm_up_seconds = [0.0] * len(self.cameras)
        self._queues: list[queue.Queue[_Job | None]] = []
        self._threads: list[threading.Thread] = []
        errors: list[BaseException] = []
        for i, cam in enumerate(self.cameras):
            jobs: queue.Queue[_Job | None] = queue.Queue()
            ready = threading.Event()
            args = (i, cam, jobs, ready, errors, description, base_pose, seed + i, padding)
            th = threading.Thread(
                target=self._worker,
                args=(*args, background_data, backend),
                name=f"coexist-vision-{cam.name}",
                daemon=True,
            )
            th.start()
            ready.wait()
            self._queues.append(jobs)
            self._threads.append(th)
        if errors:
            self.close()
            raise SimulationError(f"vision worker failed to start: {errors[0]}") from errors[0]

    def _worker(
        self,
        i: int,
        cam: Camera,
        jobs: queue.Queue[_Job | None],
        ready: threading.Event,
        errors: list[BaseException],
        description: RobotDescription,
        base_pose: np.ndarray,
        seed: int,
        padding: float,
        background_data: mujoco.MjData | None,
        backend: str | None,
    ) -> None:
        """Camera ``i``'s thread: it owns its GL context, renderer, noise stream, kinematics
        and filter; nothing it touches is shared with the main loop or the other cameras."""
        import time

        from coexist.sim.render import Renderer

        noise, k = self.noise, cam.intrinsics
        renderer: Renderer | None = None
        # the main thread's kernels run at the same time: a smaller numba team here
        with _shared_team():
            try:
                rng = np.random.default_rng(seed)
                # depth only: no multisampling (the same depth)
                renderer = Renderer(self.model, k.width, k.height, samples=0)
                virtual = VirtualRenderer(
                    RobotModel(description, base_pose=base_pose), padding=padding, backend=backend
                )
                backgrounds = []
                if background_data is not None:
                    opt = mujoco.MjvOption()
                    opt.geomgroup[1] = 0  # the robot's geoms
                    exact = renderer.depth(background_data, cam.name, opt)
                    shots = [
                        DepthFrame(0.0, noise.apply(exact, k.near, k.far, rng), cam)
                        for _ in range(5)
                    ]
                    backgrounds.append(BackgroundModel.from_frames(shots))
                rfilter = RobotFilter(backend, backgrounds=backgrounds)
                if self.warm_up_q is not None:
                    t0 = time.perf_counter()
                    # one frame of the initial state through every kernel, so that they are
                    # built (or loaded from numba's cache) before the loop; its own noise
                    # stream: the frames' noise is the same with or without it
                    data = mujoco.MjData(self.model)
                    mujoco.mj_forward(self.model, data)
                    scratch = np.random.default_rng(0)
                    depth = noise.apply(renderer.depth(data, cam.name), k.near, k.far, scratch)
                    virt = virtual.render(self.warm_up_q, cam, surface=False)
                    rfilter.apply(DepthFrame(0.0, depth, cam), virt)
                    self.warm_up_seconds[i] = time.perf_counter() - t0
            except BaseException as exc:  # reported to the main thread
                errors.append(exc)
                ready.set()
                if renderer is not None:
                    renderer.close()
                return
            ready.set()
            while True:
                job = jobs.get()
                if job is None:
                    break
                try:
                    t0 = time.perf_counter()
                    depth = noise.apply(renderer.depth(job.data[i], cam.name), k.near, k.far, rng)
                    frame = DepthFrame(job.t, depth, cam)
                    # padded only: d_f is the same; the labels tell robot from shadow by
                    # RobotFilter.rim_tol (an unpadded render would cost another 1 ms)
                    virt = virtual.render(job.q, cam, surface=False)
                    job.result[i] = rfilter.apply(frame, virt)
                    self.seconds.append(time.perf_counter() - t0)
                except BaseException as exc:
                    job.error[i] = exc
                finally:
                    job.done[i].set()
        renderer.close()

    def poll(self, t: float, data: mujoco.MjData, q: np.ndarray) -> list[FilteredFrame]:
        """Call every control period at simulated time ``t`` [s] with the simulator state and
        the robot's configuration: captures a frame when one is due, returns the filtered
        frames whose latency has elapsed (waiting for the worker if needed)."""
        if t + 1e-9 >= self._next_capture:
            self._next_capture += self.period * max(
                1, int(np.floor((t - self._next_capture) / self.period)) + 1
            )
            bufs = self._data_pool[self._pool_i]
            self._pool_i = (self._pool_i + 1) % len(self._data_pool)
            for buf in bufs:
                mujoco.mj_copyData(buf, self.model, data)
            n = len(self.cameras)
            job = _Job(
                t,
                bufs,
                np.array(q, dtype=float),
                t + self.latency,
                [None] * n,
                [None] * n,
                [threading.Event() for _ in range(n)],
            )
            self._pending.append(job)
            for jobs in self._queues:
                jobs.put(job)
        out: list[FilteredFrame] = []
        while self._pending and self._pending[0].ready_at <= t + 1e-9:
            job = self._pending.pop(0)
            for i, done in enumerate(job.done):  # in camera order: the same fusion
                done.wait()
                err = job.error[i]
                if err is not None:
                    raise SimulationError(f"vision worker failed: {err}") from err
                res = job.result[i]
                assert res is not None
                out.append(res)
        if len(self._pending) >= len(self._data_pool):
            raise SimulationError("vision jobs outnumber the state buffers; lower the latency")
        return out

    def close(self) -> None:
        for jobs in self._queues:
            jobs.put(None)
        for th in self._threads:
            th.join(timeout=10)

    def __enter__(self) -> VisionPipeline:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
