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

import math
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

    def draws(
        self, depth: np.ndarray, near: float, far: float, rng: np.random.Generator
    ) -> tuple[np.ndarray, ...]:
        """The random arrays one :meth:`apply` of the exact image ``depth`` [m] uses, drawn from
        ``rng`` in this order: ``u`` (edge events), ``mix`` (flying values) uniform in [0, 1),
        ``n`` standard normal, ``r`` (random missing) uniform; each (M,) float64 with one value
        per pixel inside ``[near, far]`` [m], in raster order (a pixel out of range reads 0
        whatever its noise, so it draws none: at 2.2 m from a Kinect most of the image is
        beyond its range)."""
        d = np.asarray(depth)
        m = int(np.count_nonzero((d >= near) & (d <= far)))
        u = rng.random(m)
        mix = rng.random(m)
        n = rng.standard_normal(m)
        r = rng.random(m)
        return u, mix, n, r

    def _params(self, near: float, far: float) -> tuple[float, ...]:
        return (
            float(near),
            float(far),
            float(self.sigma0),
            float(self.sigma2),
            float(self.missing),
            float(self.edge_threshold),
            float(self.edge_missing),
            float(self.flying),
            float(self.quantization),
        )

    def apply(
        self, depth: np.ndarray, near: float, far: float, rng: np.random.Generator
    ) -> np.ndarray:
        """(H, W) float32 noisy copy of an exact depth image [m] (0 = no data).

        Per pixel, with ``u``, ``mix``, ``n``, ``r`` of :meth:`draws`: an edge pixel (largest
        jump to a 4-neighbour over ``edge_threshold``) flies when ``u < flying`` (value mixed
        towards that neighbour by ``mix``), is lost when ``flying <= u < flying + edge_missing``;
        any pixel is lost when ``r < missing``; Gaussian noise ``n (sigma0 + sigma2 z^2)``;
        quantisation; range. A numba kernel when numba is installed, else
        :func:`apply_noise_numpy` (the same float64 arithmetic, the same result).
        """
        d = np.ascontiguousarray(depth)
        if d.dtype != np.float32:
            d = np.ascontiguousarray(d, dtype=np.float64)
        if d.ndim != 2:
            raise InputError(f"depth must be an (H, W) image, got shape {d.shape}")
        if self.enabled:
            u, mix, n, r = self.draws(d, near, far, rng)
        else:
            u = mix = n = r = np.zeros(0)
        kernel = _noise_kernel()
        if kernel is None:
            return apply_noise_numpy(d, u, mix, n, r, self.enabled, *self._params(near, far))
        out = np.empty(d.shape, np.float32)
        kernel(d, u, mix, n, r, self.enabled, *self._params(near, far), out)
        return out


def apply_noise_numpy(
    depth: np.ndarray,
    u: np.ndarray,
    mix: np.ndarray,
    n: np.ndarray,
    r: np.ndarray,
    enabled: bool,
    near: float,
    far: float,
    sigma0: float,
    sigma2: float,
    missing: float,
    edge_threshold: float,
    edge_missing: float,
    flying: float,
    quantization: float,
) -> np.ndarray:
    """NumPy reference of the Kinect noise (see :meth:`KinectNoise.apply`) for given random
    arrays (one value per in-range pixel, see :meth:`KinectNoise.draws`); float64 arithmetic,
    float32 result."""
    d = np.asarray(depth, dtype=np.float64)
    out = d.copy()
    if enabled:
        valid = (d >= near) & (d <= far)
        if valid.sum() != len(u):
            raise InputError(f"{valid.sum()} pixels in range but {len(u)} random values")
        # the draws spread over the image (out-of-range pixels get zeros, and read 0 anyway)
        u, mix, n, r = (_spread(a, valid) for a in (u, mix, n, r))
        # largest jump to a 4-neighbour (first of up, down, left, right), that neighbour's depth
        pad = np.pad(d, 1, mode="edge")
        nbrs = np.stack([pad[:-2, 1:-1], pad[2:, 1:-1], pad[1:-1, :-2], pad[1:-1, 2:]])
        jump = np.abs(nbrs - d)
        k = np.argmax(jump, axis=0)
        edge = np.take_along_axis(jump, k[None], 0)[0] > edge_threshold
        other = np.take_along_axis(nbrs, k[None], 0)[0]
        fly = edge & (u < flying)
        out = np.where(fly, d + mix * (other - d), out)
        out = out + n * (sigma0 + sigma2 * out * out)
        lost = (r < missing) | (edge & ~fly & (u < flying + edge_missing))
        out[lost] = 0.0
        if quantization > 0:
            out = np.rint(out / quantization) * quantization
    out[~((d >= near) & (d <= far)) | ~((out >= near) & (out <= far))] = 0.0
    return out.astype(np.float32)


def _spread(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    out = np.zeros(mask.shape)
    out[mask] = values
    return out


_KERNEL: list[object] = []


def _noise_kernel():  # type: ignore[no-untyped-def]
    """The numba kernel of :func:`apply_noise_numpy` (compiled once), None without numba."""
    if _KERNEL:
        return _KERNEL[0]
    try:
        import numba as nb
    except ImportError:
        _KERNEL.append(None)
        return None

    @nb.njit(cache=True, nogil=True, error_model="numpy")
    def kernel(d, u, mix, n, r, enabled, near, far, s0, s2, miss, thr, emiss, flying, qz, out):  # type: ignore[no-untyped-def]
        h, w = d.shape
        lim = flying + emiss
        i = -1  # index of the pixel's draws: the in-range pixels in raster order
        for y in range(h):
            ya, yb = max(y - 1, 0), min(y + 1, h - 1)
            for x in range(w):
                z = float(d[y, x])
                if not (z >= near and z <= far):
                    out[y, x] = 0.0
                    continue
                i += 1
                o = z
                if enabled:
                    # the largest jump to a neighbour, first of up, down, left, right (NaN
                    # counts as the largest, as np.argmax has it: then no edge, NaN > thr
                    # being false)
                    n0, n1 = float(d[ya, x]), float(d[yb, x])
                    n2, n3 = float(d[y, max(x - 1, 0)]), float(d[y, min(x + 1, w - 1)])
                    a0, a1, a2, a3 = abs(n0 - z), abs(n1 - z), abs(n2 - z), abs(n3 - z)
                    best = max(max(a0, a1), max(a2, a3))
                    edge = best > thr and not (
                        math.isnan(a0) or math.isnan(a1) or math.isnan(a2) or math.isnan(a3)
                    )
                    other = z
                    if edge:  # the first neighbour with the largest jump
                        if a0 == best:
                            other = n0
                        elif a1 == best:
                            other = n1
                        elif a2 == best:
                            other = n2
                        else:
                            other = n3
                    uu = u[i]
                    fly = edge and uu < flying
                    if fly:
                        o = z + mix[i] * (other - z)
                    o = o + n[i] * (s0 + s2 * o * o)
                    if r[i] < miss or (edge and not fly and uu < lim):
                        o = 0.0
                    if qz > 0:
                        o = np.rint(o / qz) * qz
                if not (o >= near and o <= far):
                    o = 0.0
                out[y, x] = o

    _KERNEL.append(kernel)
    return kernel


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
        self._renderer = Renderer(world.model, k.width, k.height, samples=0)  # depth only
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
