"""Recorded joint logs (``.npz`` or ``.csv``): time, q, dq, ddq, tau.

Key names are recognised from common spellings (``t``/``time``/``times``, ``q``/``positions``,
``dq``/``velocities``, ``ddq``/``accelerations``, ``tau``/``torques``); others can be mapped with
``keys={"q": "my_q_name", ...}``. CSV columns for a vector signal are ``name_0 .. name_{n-1}``
(or ``name1 .. nameN``). Missing accelerations are derived from the velocities by
Savitzky-Golay differentiation.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from scipy.signal import savgol_filter

from coexist._paths import missing_file
from coexist.errors import LogError

if TYPE_CHECKING:
    from coexist.robot.model import RobotModel

#: Recognised names per signal, in order of preference.
KEY_ALIASES: dict[str, tuple[str, ...]] = {
    "t": ("t", "time", "times", "timestamp", "timestamps"),
    "q": ("q", "positions", "position", "qpos", "joint_positions"),
    "dq": ("dq", "velocities", "velocity", "qvel", "qd", "joint_velocities"),
    "ddq": ("ddq", "accelerations", "acceleration", "qacc", "qdd", "joint_accelerations"),
    "tau": ("tau", "torques", "torque", "effort", "efforts", "joint_torques"),
}
REQUIRED = ("t", "q", "dq", "tau")
#: How far a log's joint positions may leave the model's limits [rad] (encoder offsets, limits
#: that are the controller's soft ones) before :meth:`JointLog.check_joint_range` refuses it.
LIMIT_TOL_RAD = 0.1


@dataclass(frozen=True)
class JointLog:
    """A joint-space recording, N samples of an n-joint arm.

    Attributes:
        t: sample times [s], shape (N,), starting where the log starts (not shifted).
        q: joint positions [rad], (N, n).
        dq: joint velocities [rad/s], (N, n).
        ddq: joint accelerations [rad/s^2], (N, n).
        tau: measured joint torques [Nm], (N, n).
        ddq_derived: True when ``ddq`` was computed here from ``dq``.
        source: the file it was read from.
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    tau: np.ndarray
    ddq_derived: bool
    source: str

    @property
    def n_samples(self) -> int:
        return int(self.t.shape[0])

    @property
    def n_joints(self) -> int:
        return int(self.q.shape[1])

    @property
    def dt_median(self) -> float:
        """Median sample period [s]."""
        return float(np.median(np.diff(self.t)))

    def check_for(self, robot: RobotModel) -> None:
        """Raise LogError unless this log can be ``robot``'s: as many joints, positions within
        its limits (:meth:`check_joint_range`)."""
        if self.n_joints != robot.n:
            raise LogError(
                f"{self.source}: the log has {self.n_joints} joints, robot {robot.name} has "
                f"{robot.n}"
            )
        self.check_joint_range(robot.q_min, robot.q_max, robot.name)

    def check_joint_range(
        self,
        q_min: np.ndarray,
        q_max: np.ndarray,
        robot: str = "the robot",
        tol: float = LIMIT_TOL_RAD,
    ) -> None:
        """Raise LogError where the log's positions leave ``[q_min, q_max]`` [rad] by more than
        ``tol`` [rad] (infinite limits, a continuous joint, are not checked).

        A log of another arm with as many joints, or one in degrees, would otherwise run
        through every model and give numbers that mean nothing; the real logs of
        ``../shared/real`` stay 0.2 rad inside their own robot's limits and leave the other
        robot's by 1-1.8 rad.
        """
        check_joint_range(self.q, q_min, q_max, robot, self.source, "sample", tol)

    def slice(self, start: int, stop: int) -> JointLog:
        """Samples ``start:stop`` as a new log (``0 <= start``, ``stop <= n_samples``, at least
        two samples: a log of one sample has no time step).

        Raises:
            LogError: the range is out of the log or holds fewer than two samples.
        """
        n = self.n_samples
        if not (0 <= start and stop <= n and stop - start >= 2):
            raise LogError(
                f"samples {start}:{stop} of {self.source}: need 0 <= START, STOP <= {n} (its "
                f"samples) and STOP - START >= 2"
            )
        s = np.s_[start:stop]
        return JointLog(
            self.t[s],
            self.q[s],
            self.dq[s],
            self.ddq[s],
            self.tau[s],
            self.ddq_derived,
            f"{self.source}[{start}:{stop}]",
        )


def check_joint_range(
    q: np.ndarray,
    q_min: np.ndarray,
    q_max: np.ndarray,
    robot: str,
    source: str,
    what: str = "sample",
    tol: float = LIMIT_TOL_RAD,
    labels: Sequence[str] | None = None,
) -> None:
    """Raise LogError where the joint positions ``q`` (N, n) [rad] leave ``[q_min, q_max]``
    (n,) [rad] by more than ``tol`` [rad]; infinite limits (a continuous joint) are not
    checked. ``source`` names the data and ``what`` its rows in the message (e.g. a log and
    its samples, a folder and its views), ``labels`` (N,) the rows by name rather than index.
    See :meth:`JointLog.check_joint_range`."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    lo, hi = np.asarray(q_min, dtype=float), np.asarray(q_max, dtype=float)
    n = q.shape[1]
    if lo.shape != (n,) or hi.shape != (n,):
        raise LogError(f"joint limits of shape {lo.shape}, {hi.shape} for {n} joints")
    excess = np.maximum(q - hi, lo - q).max(axis=0)  # (n,) [rad]
    j = int(np.argmax(excess))
    if excess[j] > tol:
        k = int(np.argmax(np.maximum(q[:, j] - hi[j], lo[j] - q[:, j])))
        row = labels[k] if labels is not None else k
        raise LogError(
            f"{source}: joint {j + 1} reaches q = {q[k, j]:.3f} rad at {what} {row}, "
            f"{excess[j]:.3f} rad beyond {robot}'s limits [{lo[j]:.3f}, {hi[j]:.3f}] rad "
            f"(tolerance {tol} rad): is it of another robot, or in degrees?"
        )


def differentiate(
    t: np.ndarray, x: np.ndarray, window_s: float = 0.1, order: int = 3
) -> np.ndarray:
    """Time derivative of ``x`` (N, n) sampled at ``t`` (N,) [s] by Savitzky-Golay smoothing.

    The window spans about ``window_s`` [s] (odd number of samples, at least ``order + 2``); the
    default, 0.1 s at order 3, passes motion up to about 13 Hz (excitation trajectories are a few
    Hz) and keeps the torque-sensor-rate noise of differentiated velocities out of the model.
    Irregular sampling is handled with the median period (fine for a few short gaps).
    """
    dt = float(np.median(np.diff(t)))
    win = max(order + 2, int(round(window_s / dt)) | 1)
    if win % 2 == 0:
        win += 1
    if x.shape[0] < win:
        raise LogError(f"log too short to differentiate: {x.shape[0]} samples < window {win}")
    return savgol_filter(x, win, order, deriv=1, delta=dt, axis=0)


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: np.asarray(data[k]) for k in data.files}
    except Exception as exc:
        raise LogError(f"{path}: cannot read as .npz ({exc})") from exc


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    try:
        table = np.genfromtxt(path, delimiter=",", names=True, dtype=float, encoding="utf-8")
    except Exception as exc:
        raise LogError(f"{path}: cannot read as CSV with a header row ({exc})") from exc
    if table.dtype.names is None or table.size == 0:
        raise LogError(f"{path}: CSV needs a header row and at least one data row")
    columns: dict[str, list[tuple[int, np.ndarray]]] = {}
    out: dict[str, np.ndarray] = {}
    for col in table.dtype.names:
        m = re.fullmatch(r"(.*?)_?(\d+)", col)
        if m and m.group(1):
            columns.setdefault(m.group(1), []).append((int(m.group(2)), table[col]))
        else:
            out[col] = np.atleast_1d(table[col])
    for name, cols in columns.items():
        cols.sort(key=lambda c: c[0])
        out[name] = np.stack([c[1] for c in cols], axis=1)
    return out


def load_joint_log(
    path: str | Path,
    keys: Mapping[str, str] | None = None,
    n_joints: int | None = None,
) -> JointLog:
    """Read a joint log; see the module docstring for formats and key names.

    Args:
        path: a ``.npz`` or ``.csv`` file.
        keys: explicit mapping from signal (``t``, ``q``, ``dq``, ``ddq``, ``tau``) to the
            file's key, for names that are not recognised.
        n_joints: expected number of joints (checked when given).

    Raises:
        LogError: missing file, unknown format, missing signal (the message lists the keys
            the file has), inconsistent shapes, non-finite or non-increasing times.
    """
    path = Path(path)
    t, arrays = _read_signals(path, keys, n_joints, REQUIRED)
    derived = "ddq" not in arrays
    ddq = differentiate(t, arrays["dq"]) if derived else arrays["ddq"]
    return JointLog(t, arrays["q"], arrays["dq"], ddq, arrays["tau"], derived, str(path))


def load_joint_positions(
    path: str | Path,
    keys: Mapping[str, str] | None = None,
    n_joints: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``(t, q)``: the times [s] (N,) and joint positions [rad] (N, n) of a log that needs
    nothing else (e.g. to know where the robot was when a camera frame was taken); the same
    formats, key names and checks as :func:`load_joint_log`."""
    t, arrays = _read_signals(Path(path), keys, n_joints, ("t", "q"))
    return t, arrays["q"]


def _read_signals(
    path: Path,
    keys: Mapping[str, str] | None,
    n_joints: int | None,
    required: tuple[str, ...],
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The log's times and its joint signals found (``required`` ones at least), checked."""
    if not path.is_file():
        raise LogError(f"log file {path} {missing_file(path)}")
    suffix = path.suffix.lower()
    if suffix == ".npz":
        raw = _read_npz(path)
    elif suffix == ".csv":
        raw = _read_csv(path)
    else:
        raise LogError(f"{path}: unknown log format {suffix!r}; use .npz or .csv")
    keys = dict(keys or {})
    unknown = set(keys) - set(KEY_ALIASES)
    if unknown:
        raise LogError(f"keys= has unknown signals {sorted(unknown)}; signals: {list(KEY_ALIASES)}")
    found: dict[str, np.ndarray] = {}
    for signal, aliases in KEY_ALIASES.items():
        if signal in keys:
            if keys[signal] not in raw:
                raise LogError(
                    f"{path}: key {keys[signal]!r} (for {signal}) not in the log; "
                    f"keys: {sorted(raw)}"
                )
            found[signal] = raw[keys[signal]]
            continue
        for alias in aliases:
            if alias in raw:
                found[signal] = raw[alias]
                break
    missing = [s for s in required if s not in found]
    if missing:
        raise LogError(
            f"{path}: no {', '.join(missing)} signal; the log has keys {sorted(raw)}. Map them "
            f"with keys={{'signal': 'key'}} (CLI: --key signal=key); recognised names: "
            + "; ".join(f"{s}: {'/'.join(a)}" for s, a in KEY_ALIASES.items())
        )
    t = np.asarray(found["t"], dtype=float).reshape(-1)
    N = t.shape[0]
    arrays: dict[str, np.ndarray] = {}
    for s in ("q", "dq", "ddq", "tau"):
        if s not in found:
            continue
        a = np.asarray(found[s], dtype=float)
        if a.ndim != 2 or a.shape[0] != N:
            raise LogError(f"{path}: {s} has shape {a.shape}, expected ({N}, n) like t ({N},)")
        arrays[s] = a
    n = arrays["q"].shape[1]
    for s, a in arrays.items():
        if a.shape[1] != n:
            raise LogError(f"{path}: {s} has {a.shape[1]} joints, q has {n}")
        if not np.isfinite(a).all():
            rows = np.flatnonzero(~np.isfinite(a).all(axis=1))
            raise LogError(
                f"{path}: {s} has non-finite values in {rows.size} rows (first {rows[0]})"
            )
    if n_joints is not None and n != n_joints:
        raise LogError(f"{path}: the log has {n} joints, the robot has {n_joints}")
    if not np.isfinite(t).all() or np.any(np.diff(t) <= 0):
        raise LogError(f"{path}: times must be finite and strictly increasing")
    return t, arrays
