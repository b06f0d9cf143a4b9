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

The random numbers are a counter-based stream (SplitMix64) keyed once per frame from the
sensor's generator: a pixel's draws depend on the key and its index only, so the compiled
kernel draws only those it uses, rows in parallel (:func:`noise_draws` is its NumPy reference).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from coexist._optional import optional_module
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

    def frame_key(self, rng: np.random.Generator) -> int:
        """The key of one frame's random stream (one 64-bit draw from ``rng``): every pixel's
        draws are a function of it and of the pixel's index (see :func:`noise_draws`)."""
        return int(rng.integers(0, 2**64, dtype=np.uint64))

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

        Per pixel, with its ``u``, ``mix``, ``n``, ``r`` of :func:`noise_draws` for the frame's
        key (:meth:`frame_key`, one draw from ``rng``; none when the noise is off): an edge
        pixel (largest jump to a 4-neighbour over ``edge_threshold``) flies when
        ``u < flying`` (value mixed towards that neighbour by ``mix``), is lost when
        ``flying <= u < flying + edge_missing``; any pixel is lost when ``r < missing``;
        Gaussian noise ``n (sigma0 + sigma2 z^2)``; quantisation; range. A numba kernel that
        draws the numbers itself when numba is installed, else :func:`apply_noise_numpy` on
        :func:`noise_draws` (the same float64 arithmetic, the same result).
        """
        d = np.ascontiguousarray(depth)
        if d.dtype != np.float32:
            d = np.ascontiguousarray(d, dtype=np.float64)
        if d.ndim != 2:
            raise InputError(f"depth must be an (H, W) image, got shape {d.shape}")
        key = self.frame_key(rng) if self.enabled else 0
        kernels = optional_module("coexist.sim._noise_kernels")
        if kernels is None:
            if self.enabled:
                u, mix, n, r = noise_draws(d.shape, key)
            else:
                u = mix = n = r = np.zeros(d.shape)
            return apply_noise_numpy(d, u, mix, n, r, self.enabled, *self._params(near, far))
        out = np.empty(d.shape, np.float32)
        kernels.apply_noise(
            d, np.uint64(key), quantile_table(), self.enabled, *self._params(near, far), out
        )
        return out


#: the SplitMix64 constants of :func:`noise_draws` (increment, and the two multipliers)
_SPLITMIX = (0x9E3779B97F4A7C15, 0xBF58476D1CE4E5B9, 0x94D049BB133111EB)
#: draws per pixel, in the stream's order: edge event, flying mix, missing, normal
_DRAWS_PER_PIXEL = 4


def _splitmix_bits(key: int, counter: np.ndarray) -> np.ndarray:
    """The top 53 bits of values ``counter`` (uint64 array) of the SplitMix64 stream seeded
    ``key``: ``mix64(key + (counter + 1) * gamma)`` (mod 2^64), as float64 integers."""
    gamma, m1, m2 = (np.uint64(c) for c in _SPLITMIX)
    z = np.uint64(key) + (counter + np.uint64(1)) * gamma
    z = (z ^ (z >> np.uint64(30))) * m1
    z = (z ^ (z >> np.uint64(27))) * m2
    z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64)


#: Acklam's rational approximation of the standard normal quantile: numerator and
#: denominator coefficients of the central part, then of the tails; below P_LOW (and above
#: 1 - P_LOW) the tail formula (relative error < 1.2e-9 everywhere)
_ACKLAM = (
    (-39.69683028665376, 220.9460984245205, -275.9285104469687, 138.3577518672690,
     -30.66479806614716, 2.506628277459239),
    (-54.47609879822406, 161.5858368580409, -155.6989798598866, 66.80131188771972,
     -13.28068155288572),
    (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e00,
     -2.549732539343734e00, 4.374664141464968e00, 2.938163982698783e00),
    (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e00,
     3.754408661907416e00),
)  # fmt: skip
_P_LOW = 0.02425


def _horner(coefs: tuple[float, ...], x: np.ndarray, last: float | None = None) -> np.ndarray:
    out = np.full_like(x, coefs[0])
    for c in coefs[1:]:
        out = out * x + c
    return out if last is None else out * x + last


def normal_quantile(p: np.ndarray) -> np.ndarray:
    """Standard normal quantile of each ``p`` in (0, 1) [-] (Acklam's approximation, the
    arithmetic of the numba kernel's; the tails' logarithm is libm's, as the kernel's)."""
    p = np.asarray(p, dtype=np.float64)
    a, b, c, d = _ACKLAM
    q = p - 0.5
    r = q * q
    out = _horner(a, r) * q / _horner(b, r, 1.0)
    log = np.frompyfunc(math.log, 1, 1)
    for tail, sign, pt in ((p < _P_LOW, 1.0, p), (p > 1.0 - _P_LOW, -1.0, 1.0 - p)):
        if tail.any():
            qt = np.sqrt(-2.0 * np.asarray(log(pt[tail]), dtype=np.float64))
            out[tail] = sign * (_horner(c, qt) / _horner(d, qt, 1.0))
    return out


#: entries of the normal quantile table between _P_LOW and 1 - _P_LOW: linear interpolation
#: in it is within 2e-5 of the quantile (the sensor noise's sigma times that: nanometres)
QUANTILE_TABLE_SIZE = 2048
_TABLE: list[np.ndarray] = []


def quantile_table() -> np.ndarray:
    """(QUANTILE_TABLE_SIZE,) float64: :func:`normal_quantile` at evenly spaced probabilities
    from ``P_LOW`` to ``1 - P_LOW`` (computed once)."""
    if not _TABLE:
        p = np.linspace(_P_LOW, 1.0 - _P_LOW, QUANTILE_TABLE_SIZE)
        _TABLE.append(np.ascontiguousarray(normal_quantile(p)))
    return _TABLE[0]


def table_normal(p: np.ndarray) -> np.ndarray:
    """Standard normal draws from uniform ``p`` in (0, 1): linear interpolation in
    :func:`quantile_table` between ``P_LOW`` and ``1 - P_LOW``, :func:`normal_quantile` in
    the tails (the numba kernel's arithmetic)."""
    p = np.asarray(p, dtype=np.float64)
    table = quantile_table()
    out = normal_quantile(p)
    mid = (p >= _P_LOW) & (p <= 1.0 - _P_LOW)
    s = (p[mid] - _P_LOW) * ((len(table) - 1) / (1.0 - 2.0 * _P_LOW))
    i = np.minimum(s.astype(np.int64), len(table) - 2)
    f = s - i
    out[mid] = table[i] + f * (table[i + 1] - table[i])
    return out


def noise_draws(
    shape: tuple[int, ...], key: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The random numbers of one noisy frame of ``shape`` (H, W) for the stream ``key``:
    ``u`` (edge events) and ``mix`` (flying values) uniform in [0, 1), ``n`` standard normal
    (:func:`table_normal` of a uniform in (0, 1)), ``r`` (missing) uniform in [0, 1); each
    (H, W) float64. Pixel ``p`` (raster index) takes values ``4 p .. 4 p + 3`` of the
    SplitMix64 stream ``key``, so its draws depend on nothing else: the NumPy reference of
    the numba kernel, which computes only those it uses."""
    h, w = shape
    c = np.arange(h * w, dtype=np.uint64).reshape(h, w) * np.uint64(_DRAWS_PER_PIXEL)
    u, mix, r, g = (_splitmix_bits(key, c + np.uint64(j)) for j in range(_DRAWS_PER_PIXEL))
    scale = 2.0**-53
    n = table_normal((g + 0.5) * scale)
    return u * scale, mix * scale, n, r * scale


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
    arrays (each (H, W), see :func:`noise_draws`); float64 arithmetic, float32 result."""
    d = np.asarray(depth, dtype=np.float64)
    out = d.copy()
    if enabled:
        for a in (u, mix, n, r):
            if np.shape(a) != d.shape:
                raise InputError(
                    f"random arrays must be {d.shape} like the image, got {np.shape(a)}"
                )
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
