"""The observer in the MuJoCo world: pushes with known forces, noise, model mismatch, delay."""

from __future__ import annotations

import numpy as np
import pytest

from coexist.experiments.observer_validation import (
    detection_delay,
    run_push_trials,
    simulate_free_motion,
)
from coexist.observer import MomentumObserver, calibrate
from coexist.robot import RobotModel, load_description
from coexist.sim.noise import NO_NOISE

LINKS = ["link4", "link5", "link6", "link7"]
Q_MOVE = np.array([0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0])


@pytest.fixture(scope="module")
def lwr():
    return load_description("lwr4p")


def test_static_pushes_noise_on_exact_model(lwr):
    trials = run_push_trials(lwr, 30, LINKS, force_range=(2.0, 40.0), seed=11)
    assert len(trials) == 30
    rel = np.array([t.rel_error for t in trials])
    assert np.median(rel) <= 0.05, rel
    assert np.percentile(rel, 95) <= 0.15, rel
    assert {t.link for t in trials} == set(LINKS)


def test_slowly_varying_pushes(lwr):
    trials = run_push_trials(lwr, 12, LINKS, force_range=(5.0, 40.0), seed=5, varying=True)
    rel = np.array([t.rel_error for t in trials])
    assert np.median(rel) <= 0.05 and np.percentile(rel, 95) <= 0.15, rel


def test_pushes_with_five_percent_mass_mismatch(lwr):
    trials = run_push_trials(lwr, 16, LINKS, force_range=(2.0, 40.0), seed=3, mass_spread=0.05)
    for t in trials:
        assert t.error_n <= 2.0 + 0.1 * np.linalg.norm(t.force_true), (t.link, t.error_n)


def test_residual_is_quiet_on_simulated_free_motion(lwr):
    log = simulate_free_motion(lwr, 5.0, noise=NO_NOISE, q0=Q_MOVE, seed=1)
    r = MomentumObserver(RobotModel(lwr), torque_sampling="mean").run(log.t, log.q, log.dq, log.tau)
    assert np.abs(r).max() < 0.05  # [Nm], against motion torques of tens of Nm


def test_detection_delay_of_a_10_n_step(lwr):
    log = simulate_free_motion(lwr, 20.0, q0=Q_MOVE, seed=1)
    th = calibrate(RobotModel(lwr), log, torque_sampling="mean")
    for i, F in enumerate(([0, 10.0, 0], [0, 0, -10.0], [10.0, 0, 0])):
        delay, false_alarms = detection_delay(lwr, th.r_low, np.array(F), q0=Q_MOVE, seed=2 + i)
        assert false_alarms == 0
        assert delay is not None and delay <= 0.025, (F, delay)


def test_thresholds_from_real_log_detect_a_simulated_push(lwr, tmp_path):
    from coexist.logs import load_joint_log
    from conftest import real_path

    log = load_joint_log(real_path("lwr4plus_free_motion", "m1.npz"))
    th = calibrate(RobotModel(lwr), log)
    # the real robot's torque offsets are its own; the thresholds carry over
    delay, false_alarms = detection_delay(lwr, th.r_low, np.array([0, 10.0, 0]), q0=Q_MOVE)
    assert false_alarms == 0 and delay is not None and delay <= 0.1
