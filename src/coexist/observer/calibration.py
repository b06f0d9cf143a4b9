"""Thresholds from data: run the observer over a contact-free log and set ``r_low``.

Rule (documented): ``r_low,k = margin * max_t |r_k(t) - mean_k| + floor``, with ``mean_k`` the mean
residual over the log: a constant sensor/model bias that would otherwise eat the margin, removed
by the torque offset ``-mean_k`` given to the observer. Defaults: ``margin = 1.5`` (50 % above
the largest contact-free residual), ``floor = 0.05`` Nm (so a joint that never moved still gets a
sensible threshold).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coexist._paths import missing_file
from coexist.errors import ConfigError
from coexist.logs import JointLog
from coexist.observer.momentum_observer import MomentumObserver
from coexist.robot.model import RobotModel


@dataclass(frozen=True)
class Thresholds:
    """Per-joint detection thresholds and what they were computed from.

    Attributes:
        r_low: thresholds [Nm], (n,).
        torque_offset: mean contact-free residual subtracted from the torque [Nm], (n,).
        gains: observer gains K_I [1/s], (n,).
        margin: multiplier applied to the largest residual [-].
        floor: added to every threshold [Nm].
        residual_max: largest |r - offset| on the calibration log [Nm], (n,).
        residual_std: standard deviation of r [Nm], (n,).
        robot: robot name; source: calibration log.
    """

    r_low: np.ndarray
    torque_offset: np.ndarray
    gains: np.ndarray
    margin: float
    floor: float
    residual_max: np.ndarray
    residual_std: np.ndarray
    robot: str
    source: str

    def as_dict(self) -> dict[str, object]:
        return {
            "robot": self.robot,
            "source": self.source,
            "r_low_nm": self.r_low.tolist(),
            "torque_offset_nm": self.torque_offset.tolist(),
            "gains_per_s": self.gains.tolist(),
            "margin": self.margin,
            "floor_nm": self.floor,
            "residual_max_nm": self.residual_max.tolist(),
            "residual_std_nm": self.residual_std.tolist(),
        }

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.as_dict(), indent=2))

    @staticmethod
    def load(path: str | Path, n_joints: int | None = None, robot: str | None = None) -> Thresholds:
        """Thresholds saved by :meth:`save` (``coexist calibrate --json``).

        Args:
            path: the JSON file.
            n_joints: the robot's joint count, checked when given.
            robot: the robot's name, checked against the one they were calibrated for when
                given: another arm's thresholds and torque offsets mean nothing for this one.

        Raises:
            ConfigError: a missing or malformed file, or thresholds of another robot.
        """
        path = Path(path)
        if not path.is_file():
            raise ConfigError(
                f"thresholds file {path} {missing_file(path)} (make it: coexist calibrate)"
            )
        try:
            d = json.loads(path.read_text())
            th = Thresholds(
                np.asarray(d["r_low_nm"], float),
                np.asarray(d["torque_offset_nm"], float),
                np.asarray(d["gains_per_s"], float),
                float(d["margin"]),
                float(d["floor_nm"]),
                np.asarray(d["residual_max_nm"], float),
                np.asarray(d["residual_std_nm"], float),
                str(d["robot"]),
                str(d["source"]),
            )
        except (KeyError, ValueError, TypeError) as exc:
            raise ConfigError(f"{path}: not a coexist thresholds file ({exc!r})") from exc
        if n_joints is not None and th.r_low.shape != (n_joints,):
            raise ConfigError(
                f"{path}: thresholds for {th.r_low.size} joints, robot has {n_joints}"
            )
        if robot is not None and th.robot != robot:
            raise ConfigError(
                f"{path}: thresholds calibrated for robot {th.robot!r}, not {robot!r}; make "
                f"this robot's with coexist calibrate LOG --robot {robot} --json FILE"
            )
        return th


def calibrate(
    robot: RobotModel,
    log: JointLog,
    gains: float | np.ndarray = 50.0,
    margin: float = 1.5,
    floor: float = 0.05,
    friction_compensation: bool = True,
    torque_sampling: str = "instant",
) -> Thresholds:
    """Thresholds from a contact-free log (see the module docstring for the rule).

    Raises:
        LogError: the log cannot be ``robot``'s (joint count, positions beyond its limits).
        ConfigError: ``margin`` not > 0 or ``floor`` not >= 0 (thresholds at or below zero
            would flag every sample).
    """
    if not (math.isfinite(margin) and margin > 0 and math.isfinite(floor) and floor >= 0):
        raise ConfigError(
            f"calibrate needs margin > 0 and floor >= 0 [Nm], got margin {margin}, floor {floor}"
        )
    log.check_for(robot)
    obs = MomentumObserver(robot, gains, friction_compensation, torque_sampling=torque_sampling)
    r = obs.run(log.t, log.q, log.dq, log.tau)
    # the first samples are the observer's start-up transient, not the robot's
    skip = min(len(r) // 10, int(np.ceil(5.0 / (obs.gains.min() * log.dt_median))))
    r = r[skip:]
    # r estimates tau_model - tau, so a torque offset of -mean(r) cancels the bias
    mean = r.mean(axis=0)
    rmax = np.abs(r - mean).max(axis=0)
    if not np.all(margin * rmax + floor > 0):
        j = int(np.argmin(margin * rmax + floor))
        raise ConfigError(
            f"{log.source}: joint {j + 1}'s residual never moves on this log, so its threshold "
            f"would be 0; give floor > 0 [Nm]"
        )
    return Thresholds(
        margin * rmax + floor,
        -mean,
        obs.gains,
        margin,
        floor,
        rmax,
        r.std(axis=0),
        robot.name,
        log.source,
    )
