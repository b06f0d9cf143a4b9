"""Trajectory: desired end-effector positions ``x_d(t)`` [m] and velocities ``xd_dot(t)`` [m/s].

Every trajectory starts and (if it ends) stops at rest, has a continuous velocity, and is sampled
with :meth:`Trajectory.sample` into caller buffers (no allocation on the 200 Hz path).

- :class:`PointToPoint`: a straight minimum-jerk (quintic) motion between two points.
- :class:`Waypoints`: a polyline through user points at a cruise speed, corners rounded by circular
  arcs of ``corner_radius`` (the velocity direction then turns continuously instead of jumping,
  which a velocity-level robot could not follow within 1 mm), smooth speed ramps at start and end;
  ``closed=True`` loops forever.
- :class:`Hexagon`: the paper's task (Sec. V): a regular hexagon on the vertical plane
  ``x = -0.55 m`` at 20 cm/s, looping. Default centre (-0.55, 0, 0.50) m, circumradius 0.15 m
  (edges 0.15 m, a lap of 0.9 m takes 4.5 s): well inside the reach of the LWR4+ standing at the
  world origin (the shoulder at z = 0.31 m is 0.55-0.65 m from every vertex, the arm reaches
  0.87 m) and above the table, with the elbow free to move in the null space. Vertices at
  y = +-0.15 m (z = 0.50) and y = +-0.075 m (z = 0.37, 0.63); the path starts at rest in the middle
  of the top edge and runs towards -y.
"""

from __future__ import annotations

import bisect
import math
from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np

from coexist.errors import ConfigError


class Trajectory(ABC):
    """A desired end-effector position trajectory (world frame)."""

    #: time at which the motion ends and the trajectory rests [s] (``math.inf`` for loops)
    duration: float = math.inf

    @abstractmethod
    def sample(self, t: float, x_out: np.ndarray, v_out: np.ndarray) -> None:
        """Write ``x_d(t)`` [m] into ``x_out`` and ``xd_dot(t)`` [m/s] into ``v_out`` ((3,) each).

        Before t = 0 the trajectory rests at its start, after ``duration`` at its end.
        """

    def position(self, t: float) -> np.ndarray:
        """``x_d(t)`` [m], shape (3,)."""
        x, v = np.empty(3), np.empty(3)
        self.sample(t, x, v)
        return x

    def velocity(self, t: float) -> np.ndarray:
        """``xd_dot(t)`` [m/s], shape (3,)."""
        x, v = np.empty(3), np.empty(3)
        self.sample(t, x, v)
        return v


def _point(name: str, p: object) -> np.ndarray:
    arr = np.asarray(p, dtype=float)
    if arr.shape != (3,) or not np.isfinite(arr).all():
        raise ConfigError(f"{name} must be a finite (3,) position [m], got {p!r}")
    return arr


def min_jerk(u: float) -> tuple[float, float]:
    """Quintic rest-to-rest profile ``s(u) = 10u^3 - 15u^4 + 6u^5`` and ``ds/du``, u in [0, 1]."""
    if u <= 0.0:
        return 0.0, 0.0
    if u >= 1.0:
        return 1.0, 0.0
    u2 = u * u
    return u2 * u * (10.0 - 15.0 * u + 6.0 * u2), 30.0 * u2 * (1.0 - u) * (1.0 - u)


class PointToPoint(Trajectory):
    """Straight line from ``start`` to ``goal`` [m] in ``duration`` [s], minimum-jerk timing."""

    def __init__(self, start: Sequence[float], goal: Sequence[float], duration: float) -> None:
        self.start = _point("start", start)
        self.goal = _point("goal", goal)
        if not duration > 0.0 or not math.isfinite(duration):
            raise ConfigError(f"duration must be a finite time > 0 [s], got {duration}")
        self.duration = float(duration)
        self._d = self.goal - self.start

    def sample(self, t: float, x_out: np.ndarray, v_out: np.ndarray) -> None:
        s, ds = min_jerk(t / self.duration)
        np.multiply(self._d, s, out=x_out)
        x_out += self.start
        np.multiply(self._d, ds / self.duration, out=v_out)


class Waypoints(Trajectory):
    """Through ``points`` [m] at ``speed`` [m/s]; corners rounded with ``corner_radius`` [m].

    Args:
        points: (k, 3) waypoints, k >= 2 (k >= 3 when closed); consecutive points distinct.
        speed: cruise speed along the path [m/s].
        corner_radius: radius of the arcs that replace the corners [m]; shrunk where an edge is
            too short for it (an arc never uses more than half of an edge).
        ramp_time: duration of the smooth speed ramps from rest and to rest [s]; the path length
            covered by a ramp is ``speed * ramp_time / 2``.
        closed: loop back to the first point and repeat forever (starts in the middle of the
            first edge so that the path begins on a straight piece).
    """

    def __init__(
        self,
        points: Sequence[Sequence[float]] | np.ndarray,
        speed: float,
        corner_radius: float = 0.02,
        ramp_time: float = 0.5,
        closed: bool = False,
    ) -> None:
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3 or not np.isfinite(pts).all():
            raise ConfigError(f"points must be a finite (k, 3) array [m], got shape {pts.shape}")
        if pts.shape[0] < (3 if closed else 2):
            raise ConfigError(f"need at least {3 if closed else 2} points, got {pts.shape[0]}")
        if not (speed > 0.0 and math.isfinite(speed)):
            raise ConfigError(f"speed must be > 0 [m/s], got {speed}")
        if corner_radius < 0.0 or ramp_time <= 0.0:
            raise ConfigError(
                f"corner_radius must be >= 0 and ramp_time > 0, got {corner_radius}, {ramp_time}"
            )
        if closed:
            mid = 0.5 * (pts[0] + pts[1])
            pts = np.vstack([mid, pts[1:], pts[:1], mid[None]])
        edges = np.diff(pts, axis=0)
        lengths = np.linalg.norm(edges, axis=1)
        if (lengths < 1e-9).any():
            raise ConfigError("consecutive waypoints must be distinct")
        self.closed = closed
        self.speed = float(speed)
        self.ramp_time = float(ramp_time)
        # segments: ("line", p0, direction, length) or ("arc", centre, u, w, radius, angle)
        self._segs: list[tuple[str, np.ndarray, np.ndarray, np.ndarray, float, float]] = []
        dirs = edges / lengths[:, None]
        used_before = 0.0  # length of the current edge taken by the previous arc
        for i in range(len(edges)):
            end_trim = 0.0
            arc = None
            if i + 1 < len(edges):
                d1, d2 = dirs[i], dirs[i + 1]
                cosang = float(np.clip(d1 @ d2, -1.0, 1.0))
                phi = math.acos(cosang)  # turning angle
                if phi > 1e-9 and corner_radius > 0.0:
                    if phi > math.pi - 1e-6:
                        raise ConfigError(f"the path reverses at waypoint {i + 1}")
                    tan_half = math.tan(phi / 2.0)
                    trim = min(corner_radius * tan_half, 0.5 * lengths[i], 0.5 * lengths[i + 1])
                    radius = trim / tan_half
                    end_trim = trim
                    b = pts[i + 1]
                    p1 = b - trim * d1
                    nrm = d2 - cosang * d1
                    nrm /= np.linalg.norm(nrm)
                    centre = p1 + radius * nrm
                    arc = ("arc", centre, -nrm, d1.copy(), radius, phi)
            seg_len = lengths[i] - used_before - end_trim
            p0 = pts[i] + used_before * dirs[i]
            if seg_len > 1e-12:
                self._segs.append(("line", p0, dirs[i].copy(), dirs[i].copy(), seg_len, 0.0))
            if arc is not None:
                self._segs.append(arc)
                used_before = end_trim
            else:
                used_before = 0.0
        seg_lengths = [s[4] * s[5] if s[0] == "arc" else s[4] for s in self._segs]
        self._cum = np.concatenate([[0.0], np.cumsum(seg_lengths)]).tolist()
        self.length = float(self._cum[-1])
        if closed:
            self.duration = math.inf
            self._v = self.speed
        else:
            # a ramp up and a ramp down cover speed * ramp_time together
            self._v = min(self.speed, self.length / self.ramp_time)
            self.duration = self.length / self._v + self.ramp_time
        self.start = self._eval(0.0, np.empty(3), np.empty(3))

    # ------------------------------------------------------------------ geometry
    def _eval(self, s: float, x_out: np.ndarray, tan_out: np.ndarray) -> np.ndarray:
        """Position at arc length ``s`` and the unit tangent there."""
        k = bisect.bisect_right(self._cum, s) - 1
        k = min(max(k, 0), len(self._segs) - 1)
        kind, a, b, c, r, phi = self._segs[k]
        ds = s - self._cum[k]
        if kind == "line":
            np.multiply(b, ds, out=x_out)
            x_out += a
            tan_out[...] = b
        else:
            th = min(max(ds / r, 0.0), phi)
            ct, st = math.cos(th), math.sin(th)
            # a: centre, b: u (centre -> arc start), c: w (tangent at the arc start)
            np.multiply(b, r * ct, out=x_out)
            x_out += a
            x_out += (r * st) * c
            np.multiply(b, -st, out=tan_out)
            tan_out += ct * c
        return x_out

    def _arc_length(self, t: float) -> tuple[float, float]:
        """Arc length ``s(t)`` [m] and path speed ``ds/dt`` [m/s]."""
        T, v = self.ramp_time, self._v
        if t <= 0.0:
            return 0.0, 0.0
        if t < T:  # smoothstep speed ramp: v(t) = V (3u^2 - 2u^3), s = V T (u^3 - u^4 / 2)
            u = t / T
            return v * T * u**3 * (1.0 - 0.5 * u), v * u * u * (3.0 - 2.0 * u)
        s = v * (t - 0.5 * T)
        if self.closed:
            return s % self.length, v
        t_stop = self.duration - T
        if t <= t_stop:
            return s, v
        if t >= self.duration:
            return self.length, 0.0
        u = (self.duration - t) / T
        return self.length - v * T * u**3 * (1.0 - 0.5 * u), v * u * u * (3.0 - 2.0 * u)

    def sample(self, t: float, x_out: np.ndarray, v_out: np.ndarray) -> None:
        s, sd = self._arc_length(t)
        self._eval(s, x_out, v_out)
        v_out *= sd


class Hexagon(Waypoints):
    """The paper's hexagonal path (Sec. V) on the vertical plane ``x = center[0]``, looping.

    Args:
        center: centre of the hexagon [m] (default on the paper's plane x = -0.55 m).
        radius: circumradius = edge length [m].
        speed: cruise speed [m/s] (paper: 20 cm/s).
        corner_radius: radius of the rounded corners [m].
        ramp_time: speed ramp from rest at the start [s].
    """

    def __init__(
        self,
        center: Sequence[float] = (-0.55, 0.0, 0.50),
        radius: float = 0.15,
        speed: float = 0.20,
        corner_radius: float = 0.02,
        ramp_time: float = 0.5,
    ) -> None:
        c = _point("center", center)
        if not radius > 0.0:
            raise ConfigError(f"radius must be > 0 [m], got {radius}")
        ang = np.deg2rad(60.0 + 60.0 * np.arange(6))  # top edge first, running towards -y
        pts = c + radius * np.stack([np.zeros(6), np.cos(ang), np.sin(ang)], axis=1)
        self.center = c
        self.radius = float(radius)
        super().__init__(pts, speed, corner_radius, ramp_time, closed=True)
