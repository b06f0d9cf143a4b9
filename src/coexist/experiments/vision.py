"""The vision process of the multi-rate system: depth frames rendered, noised and filtered on a
thread of their own, as the paper runs vision in its own process.

Determinism: a frame is captured at simulated time ``t_f`` (a copy of the simulator state and the
robot's configuration then); its filtered result is handed to the contact estimation at
``t_f + latency`` simulated time (default one frame period, about a Kinect's latency). The main
loop waits for the worker when it is late, so results never depend on the host's speed, only the
wall time does. The worker owns its GL context, its renderer and its kinematics: nothing it
touches is shared with the main loop.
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
    data: mujoco.MjData
    q: np.ndarray
    ready_at: float
    result: list[FilteredFrame] | None = None
    error: BaseException | None = None
    done: threading.Event | None = None


def _shared_team() -> AbstractContextManager[None]:
    """The numba thread team of a thread that runs kernels beside another (no numba: none)."""
    kernels = optional_module("coexist.depth._numba_kernels")
    if kernels is None:
        return nullcontext()
    return kernels._team(kernels.shared_team_size())


class VisionPipeline:
    """Depth cameras of a world on a worker thread: render, noise, robot filter.

    Args:
        model: the world's compiled ``mujoco.MjModel``.
        description: the robot (for the virtual render of the filter).
        base_pose: (4, 4) robot base pose in the world.
        cameras: the depth cameras (MuJoCo cameras of the same names exist in ``model``).
        rate_hz: frame rate [Hz].
        noise: Kinect noise model.
        seed: noise seed (one stream per camera).
        padding: virtual robot padding [m].
        background_data: a simulator state of the empty scene (robot hidden) for the
            background model, or None for no background model.
        backend: kernel backend name (None: default).
        latency_s: simulated delay from capture to availability [s] (default: 1 / rate).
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
    ) -> None:
        self.model = model
        self.cameras = list(cameras)
        self.period = 1.0 / rate_hz
        self.latency = self.period if latency_s is None else float(latency_s)
        self.noise = noise
        self._jobs: queue.Queue[_Job | None] = queue.Queue()
        self._pending: list[_Job] = []
        self._next_capture = 0.0
        self._data_pool = [mujoco.MjData(model) for _ in range(3)]
        self._pool_i = 0
        self.seconds: list[float] = []
        ready = threading.Event()
        self._init_error: BaseException | None = None

        def worker() -> None:
            import time

            from coexist.sim.render import Renderer

            try:
                rngs = [np.random.default_rng(seed + i) for i in range(len(self.cameras))]
                renderers = [
                    Renderer(model, c.intrinsics.width, c.intrinsics.height, samples=0)
                    for c in self.cameras  # depth only: no multisampling (the same depth)
                ]
                robot = RobotModel(description, base_pose=base_pose)
                virtual = VirtualRenderer(robot, padding=padding, backend=backend)
                backgrounds = []
                if background_data is not None:
                    opt = mujoco.MjvOption()
                    opt.geomgroup[1] = 0  # the robot's geoms
                    for cam, r, rng in zip(self.cameras, renderers, rngs, strict=True):
                        exact = r.depth(background_data, cam.name, opt)
                        k = cam.intrinsics
                        shots = [
                            DepthFrame(0.0, noise.apply(exact, k.near, k.far, rng), cam)
                            for _ in range(5)
                        ]
                        backgrounds.append(BackgroundModel.from_frames(shots))
                rfilter = RobotFilter(backend, backgrounds=backgrounds)
            except BaseException as exc:  # reported to the main thread
                self._init_error = exc
                ready.set()
                return
            ready.set()
            # the main thread's kernels run at the same time: a smaller numba team here
            with _shared_team():
                while True:
                    job = self._jobs.get()
                    if job is None:
                        break
                    try:
                        t0 = time.perf_counter()
                        out = []
                        for cam, r, rng in zip(self.cameras, renderers, rngs, strict=True):
                            k = cam.intrinsics
                            depth = noise.apply(r.depth(job.data, cam.name), k.near, k.far, rng)
                            frame = DepthFrame(job.t, depth, cam)
                            # padded only: d_f is the same; the labels tell robot from shadow by
                            # RobotFilter.rim_tol (an unpadded render would cost another 1 ms)
                            virt = virtual.render(job.q, cam, surface=False)
                            out.append(rfilter.apply(frame, virt))
                        job.result = out
                        self.seconds.append(time.perf_counter() - t0)
                    except BaseException as exc:
                        job.error = exc
                    finally:
                        assert job.done is not None
                        job.done.set()
            for r in renderers:
                r.close()

        self._thread = threading.Thread(target=worker, name="coexist-vision", daemon=True)
        self._thread.start()
        ready.wait()
        if self._init_error is not None:
            raise SimulationError(f"vision worker failed to start: {self._init_error}") from (
                self._init_error
            )

    def poll(self, t: float, data: mujoco.MjData, q: np.ndarray) -> list[FilteredFrame]:
        """Call every control period at simulated time ``t`` [s] with the simulator state and
        the robot's configuration: captures a frame when one is due, returns the filtered
        frames whose latency has elapsed (waiting for the worker if needed)."""
        if t + 1e-9 >= self._next_capture:
            self._next_capture += self.period * max(
                1, int(np.floor((t - self._next_capture) / self.period)) + 1
            )
            buf = self._data_pool[self._pool_i]
            self._pool_i = (self._pool_i + 1) % len(self._data_pool)
            mujoco.mj_copyData(buf, self.model, data)
            job = _Job(t, buf, np.array(q, dtype=float), t + self.latency, done=threading.Event())
            self._pending.append(job)
            self._jobs.put(job)
        out: list[FilteredFrame] = []
        while self._pending and self._pending[0].ready_at <= t + 1e-9:
            job = self._pending.pop(0)
            assert job.done is not None
            job.done.wait()
            if job.error is not None:
                raise SimulationError(f"vision worker failed: {job.error}") from job.error
            assert job.result is not None
            out.extend(job.result)
        if len(self._pending) >= len(self._data_pool):
            raise SimulationError("vision jobs outnumber the state buffers; lower the latency")
        return out

    def close(self) -> None:
        self._jobs.put(None)
        self._thread.join(timeout=10)

    def __enter__(self) -> VisionPipeline:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
