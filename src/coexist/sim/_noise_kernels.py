"""The numba kernel of :meth:`coexist.sim.sensors.KinectNoise.apply`.

The random numbers are drawn inside the kernel from a counter-based generator (SplitMix64:
value ``c`` of the stream ``key`` is ``mix64(key + (c + 1) * gamma)``), so each pixel's draws
depend on the frame's key and the pixel's index only: no arrays of draws, none for the pixels
that do not use them (the edge events for the few edge pixels), and rows in parallel with the
same result on any number of threads. :func:`coexist.sim.sensors.noise_draws` is the NumPy
reference of the same draws, :func:`coexist.sim.sensors.apply_noise_numpy` of the noise.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

# the constants of the NumPy reference, which defines the stream and the quantile
from coexist.sim.sensors import _ACKLAM, _DRAWS_PER_PIXEL, _P_LOW, _SPLITMIX

DRAWS_PER_PIXEL = _DRAWS_PER_PIXEL
_GAMMA, _M1, _M2 = (np.uint64(c) for c in _SPLITMIX)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_ONE = np.uint64(1)
_INV53 = 1.0 / 9007199254740992.0  # 2^-53


@nb.njit(cache=True, nogil=True, inline="always")
def _bits(key, c):  # type: ignore[no-untyped-def]
    # the top 53 bits of value c of the SplitMix64 stream key, as a double (an integer)
    z = key + (c + _ONE) * _GAMMA
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    z = z ^ (z >> _S31)
    return float(np.int64(z >> _S11))


@nb.njit(cache=True, nogil=True, inline="always")
def _uniform(key, c):  # type: ignore[no-untyped-def]
    # value c of the stream as a double in [0, 1)
    return _bits(key, c) * _INV53


@nb.njit(cache=True, nogil=True, inline="always")
def _open_uniform(key, c):  # type: ignore[no-untyped-def]
    # value c of the stream as a double in (0, 1): (top 53 bits + 1/2) 2^-53
    return (_bits(key, c) + 0.5) * _INV53


# Acklam's rational approximation of the standard normal quantile (relative error < 1.2e-9)
_A, _B, _C, _D = _ACKLAM
P_LOW = _P_LOW


@nb.njit(cache=True, nogil=True, inline="always")
def _tail(q):  # type: ignore[no-untyped-def]
    c, d = _C, _D
    num = ((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]
    return num / ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1.0)


@nb.njit(cache=True, nogil=True)
def normal_quantile(p):  # type: ignore[no-untyped-def]
    """The standard normal quantile of ``p`` in (0, 1) (Acklam's approximation): a standard
    normal draw from a uniform one, with a logarithm only in the tails (5 % of draws)."""
    if p < P_LOW:
        return _tail(math.sqrt(-2.0 * math.log(p)))
    if p > 1.0 - P_LOW:
        return -_tail(math.sqrt(-2.0 * math.log(1.0 - p)))
    a, b = _A, _B
    q = p - 0.5
    r = q * q
    num = (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q
    return num / (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1.0)


@nb.njit(cache=True, nogil=True, inline="always")
def table_normal(p, table, scale):  # type: ignore[no-untyped-def]
    """The standard normal quantile of ``p`` in (0, 1): linear interpolation in ``table``
    (:func:`coexist.sim.sensors.quantile_table`, ``scale`` = its entries per unit of
    probability) between ``P_LOW`` and ``1 - P_LOW``, the quantile itself in the tails."""
    if p < P_LOW or p > 1.0 - P_LOW:
        return normal_quantile(p)
    s = (p - P_LOW) * scale
    i = min(int(s), table.shape[0] - 2)
    f = s - i
    return table[i] + f * (table[i + 1] - table[i])


@nb.njit(cache=True, nogil=True, error_model="numpy", parallel=True)
def apply_noise(d, key, table, enabled, near, far, s0, s2, miss, thr, emiss, flying, qz, out):  # type: ignore[no-untyped-def]
    """``out`` (H, W) float32: the noisy ``d`` (H, W) for the frame's stream ``key`` (uint64)
    and the normal quantile ``table``; see :func:`coexist.sim.sensors.apply_noise_numpy`."""
    h, w = d.shape
    lim = flying + emiss
    scale = (table.shape[0] - 1) / (1.0 - 2.0 * P_LOW)
    per = np.uint64(DRAWS_PER_PIXEL)
    for y in nb.prange(h):
        ya, yb = max(y - 1, 0), min(y + 1, h - 1)
        for x in range(w):
            z = float(d[y, x])
            if not (z >= near and z <= far):
                out[y, x] = 0.0
                continue
            o = z
            if enabled:
                c = np.uint64(y * w + x) * per
                # the largest jump to a neighbour, first of up, down, left, right (NaN counts
                # as the largest, as np.argmax has it: then no edge, NaN > thr being false)
                n0, n1 = float(d[ya, x]), float(d[yb, x])
                n2, n3 = float(d[y, max(x - 1, 0)]), float(d[y, min(x + 1, w - 1)])
                a0, a1, a2, a3 = abs(n0 - z), abs(n1 - z), abs(n2 - z), abs(n3 - z)
                best = max(max(a0, a1), max(a2, a3))
                edge = best > thr and not (
                    math.isnan(a0) or math.isnan(a1) or math.isnan(a2) or math.isnan(a3)
                )
                fly = False
                lost = False
                if edge:
                    other = n3
                    if a0 == best:  # the first neighbour with the largest jump
                        other = n0
                    elif a1 == best:
                        other = n1
                    elif a2 == best:
                        other = n2
                    uu = _uniform(key, c)
                    fly = uu < flying
                    if fly:
                        o = z + _uniform(key, c + np.uint64(1)) * (other - z)
                    else:
                        lost = uu < lim
                n = table_normal(_open_uniform(key, c + np.uint64(3)), table, scale)
                o = o + n * (s0 + s2 * o * o)
                if lost or _uniform(key, c + np.uint64(2)) < miss:
                    o = 0.0
                if qz > 0:
                    o = np.rint(o / qz) * qz
            if not (o >= near and o <= far):
                o = 0.0
            out[y, x] = o
