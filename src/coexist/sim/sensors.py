"""Simulated depth sensors: a Kinect V2 on MuJoCo's depth rendering, with a Kinect-like noise.

:class:`SimulatedKinect` renders the world (robot, table, obstacles) from one of the World's
cameras with :class:`coexist.sim.render.Renderer` and returns timestamped
:class:`~coexist.depth.frame.DepthFrame` values at its frame rate (30 Hz), through a seedable
noise model (:class:`KinectNoise`):

- Gaussian depth noise of standard deviation ``sigma0 + sigma2 z^2`` [m] (the Kinect V2's error
  grows with distance: about 1.5 mm plus 1.5 mm/m^2 z^2 here);
- missing pixels: a random fraction, and more at depth edges;
- flying pixels at depth edges: values between the two sides of the edge;
- quantisation to 1 mm (the sensor's uint16 millimetres);
- values outside ``[near, far]`` read 0 ("no data"), as the sensor reports them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coexist.depth.camera import Camera
from coexist.depth.filter import BackgroundModel
from coexist.depth.frame import DepthFrame
from coexist.errors import InputError, UnknownNameError
from coexist.sim.render import Renderer
from coexist.sim.world import World


@dataclass(frozen=True)
class KinectNoise:
    """Noise of a simulated Kinect V2. Lengths [m], probabilities [-].

    Attributes:
        enabled: False gives the exact rendered depth (still range-limited).
        sigma0, sigma2: depth noise standard deviation ``sigma0 + sigma2 z^2``.
        missing: probability that any pixel reads 0.
        edge_threshold: a depth jump to a 4-neighbour larger than this makes an edge pixel.
        edge_missing: probability that an edge pixel reads 0.
        flying: probability that an edge pixel reads a value between its depth and its
            neighbour's across the edge (uniformly mixed).
        quantization: depth step (1 mm: the sensor's uint16 millimetres); 0: none.
    """

    enabled: bool = True
    sigma0: float = 0.0015
    sigma2: float = 0.0015
    missing: float = 0.002
    edge_threshold: float = 0.05
    edge_missing: float = 0.15
    flying: float = 0.3
    quantization: float = 0.001

    @classmethod
    def off(cls) -> KinectNoise:
        """No noise: the rendered depth, with only the range limits applied."""
        return cls(enabled=False)

    def apply(
        self, depth: np.ndarray, near: float, far: float, rng: np.random.Generator
    ) -> np.ndarray:
        """(H, W) float32 noisy copy of an exact depth image [m] (0 = no data)."""
        d = np.asarray(depth, dtype=np.float64)
        out = d.copy()
        if self.enabled:
            h, w = d.shape
            # largest jump to a 4-neighbour, and that neighbour's depth
            pad = np.pad(d, 1, mode="edge")
            nbrs = np.stack(
                [pad[:-2, 1:-1], pad[2:, 1:-1], pad[1:-1, :-2], pad[1:-1, 2:]]
            )  # (4, H, W)
            jump = np.abs(nbrs - d)
            k = np.argmax(jump, axis=0)
            edge = np.take_along_axis(jump, k[None], 0)[0] > self.edge_threshold
            other = np.take_along_axis(nbrs, k[None], 0)[0]
            u = rng.random((h, w))
            fly = edge & (u < self.flying)
            mix = rng.random((h, w))
            out = np.where(fly, d + mix * (other - d), out)
            out = out + rng.standard_normal((h, w)) * (self.sigma0 + self.sigma2 * out * out)
            lost = (rng.random((h, w)) < self.missing) | (
                edge & ~fly & (u < self.flying + self.edge_missing)
            )
            out[lost] = 0.0
            if self.quantization > 0:
                out = np.rint(out / self.quantization) * self.quantization
        out[~((d >= near) & (d <= far)) | ~((out >= near) & (out <= far))] = 0.0
        return out.astype(np.float32)


class SimulatedKinect:
    """A depth camera of a :class:`World`, rendered by MuJoCo. Close it (or use ``with``).

    Args:
        world: the simulated world (its cameras are MuJoCo cameras of the same name).
        camera: which of ``world.cameras`` (name or Camera; default: the first).
        rate_hz: frame rate [Hz] used by :meth:`poll` (the Kinect V2: 30 Hz).
        noise: the noise model (:meth:`KinectNoise.off` for exact depth).
        seed: seed of the noise.
    """

    def __init__(
        self,
        world: World,
        camera: str | Camera | None = None,
        rate_hz: float = 30.0,
        noise: KinectNoise | None = None,
        seed: int | None = 0,
    ) -> None:
        cams = {c.name: c for c in world.cameras}
        if camera is None:
            cam = world.cameras[0]
        else:
            name = camera.name if isinstance(camera, Camera) else str(camera)
            if name not in cams:
                raise UnknownNameError("camera", name, cams)
            cam = cams[name]
        if not rate_hz > 0:
            raise InputError(f"rate_hz must be positive, got {rate_hz}")
        self.world = world
        self.camera = cam
        self.period = 1.0 / float(rate_hz)
        self.noise = noise if noise is not None else KinectNoise()
        self.rng = np.random.default_rng(seed)
        k = cam.intrinsics
        self._renderer = Renderer(world.model, k.width, k.height)
        self._next = float(world.time)

    def exact_depth(self, hide_robot: bool = False) -> np.ndarray:
        """(H, W) float32 noise-free rendered depth [m] of the current state (no range limit).

        ``hide_robot`` leaves out the robot's geoms (MuJoCo geom group 1).
        """
        opt = None
        if hide_robot:
            import mujoco

            opt = mujoco.MjvOption()
            opt.geomgroup[1] = 0
        return self._renderer.depth(self.world.data, self.camera.name, opt)

    def capture(self) -> DepthFrame:
        """A frame of the current state, stamped with the simulation time [s]."""
        k = self.camera.intrinsics
        depth = self.noise.apply(self.exact_depth(), k.near, k.far, self.rng)
        return DepthFrame(self.world.time, depth, self.camera)

    def poll(self) -> DepthFrame | None:
        """A frame when one is due at the frame rate (else None); call it every control step."""
        t = self.world.time
        if t + 1e-9 < self._next:
            return None
        self._next += self.period * max(1, int(np.floor((t - self._next) / self.period)) + 1)
        return self.capture()

    def background(self, frames: int = 5) -> BackgroundModel:
        """A static background model from ``frames`` noisy renders with the robot hidden."""
        k = self.camera.intrinsics
        exact = self.exact_depth(hide_robot=True)
        shots = [
            DepthFrame(
                self.world.time, self.noise.apply(exact, k.near, k.far, self.rng), self.camera
            )
            for _ in range(max(1, frames))
        ]
        return BackgroundModel.from_frames(shots)

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> SimulatedKinect:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
