"""Inertial-parameter identification: against a known mismatched model, on the real LWR4+
logs, the excitation, and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from coexist.errors import InputError
from coexist.logs import differentiate, load_joint_log
from coexist.robot import RobotModel, ViscousCoulombFriction, load_description, load_robot
from coexist.robot.identification import (
    ExcitationTrajectory,
    identify_inertial_parameters,
    inertial_parameters,
    torque_regressor,
)
from coexist.robot.mismatch import scale_link_masses
from conftest import real_path

Q0 = np.array([0.0, 0.5, -0.6, -1.5, 0.0, 0.9, 0.0])  # the `paper` start posture guess [rad]


def _excite(model: RobotModel, seconds: float = 20.0, amplitude: float = 0.4):  # type: ignore[no-untyped-def]
    ex = ExcitationTrajectory(Q0, seconds, amplitude, model.q_min, model.q_max, seed=1)
    t = np.arange(0.0, seconds, 0.005)
    q, dq = (np.array(x) for x in zip(*(ex(tk) for tk in t), strict=True))
    return t, q, dq, differentiate(t, dq, 0.05)


def test_regressor_times_parameters_is_inverse_dynamics(robot) -> None:
    rng = np.random.default_rng(0)
    q = robot.random_configuration(rng)
    dq, ddq = rng.normal(0, 0.5, robot.n), rng.normal(0, 1.0, robot.n)
    tau = torque_regressor(robot, q, dq, ddq) @ inertial_parameters(robot)
    np.testing.assert_allclose(
        tau, robot.inverse_dynamics(q, dq, ddq, with_friction=False), atol=1e-9
    )
    # and a model built from its own parameters is the same model
    same = robot.with_inertial_parameters(inertial_parameters(robot))
    np.testing.assert_allclose(same.gravity(q), robot.gravity(q), atol=1e-9)
    np.testing.assert_allclose(same.mass_matrix(q), robot.mass_matrix(q), atol=1e-9)


def test_identification_recovers_a_mismatched_model_away_from_the_excitation() -> None:
    desc = load_description("lwr4p")
    model = RobotModel(desc)
    # the "real" robot: every link's mass 10 % off at random, and viscous friction
    true = RobotModel(scale_link_masses(desc, spread=0.1, seed=3))
    fv = np.array([0.3, 0.5, 0.2, 0.2, 0.1, 0.05, 0.05])  # [Nm s/rad]
    t, q, dq, ddq = _excite(model)
    rng = np.random.default_rng(0)
    tau = np.array([true.inverse_dynamics(q[k], dq[k], ddq[k]) for k in range(len(t))])
    tau += fv * dq + rng.normal(0.0, 0.05, q.shape) + 0.2  # friction, sensor noise and bias
    ident = identify_inertial_parameters(model, q, dq, ddq, tau, every=4)
    fitted = ident.apply(model)
    assert np.all(ident.rms_after_nm < 0.07)  # down to the sensor noise (0.05 Nm)
    assert np.max(ident.rms_before_nm) > 0.5
    np.testing.assert_allclose(ident.torque_offset, 0.2, atol=0.05)
    assert ident.friction is not None
    np.testing.assert_allclose(ident.friction.viscous, fv, atol=0.05)
    # postures up to 0.8 rad from the excitation's centre, most never visited (it swings
    # about 0.3 rad): the gravity the observer would get wrong
    before, after = [], []
    for _ in range(20):
        qk = Q0 + rng.uniform(-0.8, 0.8, 7)
        before.append(np.abs(true.gravity(qk) - model.gravity(qk)).max())
        after.append(np.abs(true.gravity(qk) - fitted.gravity(qk)).max())
    print(
        f"gravity error: nominal {np.median(before):.3f} Nm, identified {np.median(after):.3f} Nm"
    )
    assert np.median(before) > 0.3
    assert np.max(after) < 0.15 and np.median(after) < 0.25 * np.median(before)
    _check_save_and_load(ident, model, q, dq, ddq)


def _check_save_and_load(ident, model, q, dq, ddq) -> None:
    # the JSON file of coexist identify gives back the same corrected model
    import json
    import tempfile
    from pathlib import Path

    from coexist.errors import ConfigError
    from coexist.robot import Identification, load_robot

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "fit.json"
        ident.save(path, robot=model.name, source="test")
        back = Identification.load(path, model)
        a, b = ident.apply(model), back.apply(model)
        for k in range(0, len(q), 97):
            np.testing.assert_allclose(
                b.inverse_dynamics(q[k], dq[k], ddq[k]) + b.friction_torque(dq[k]),
                a.inverse_dynamics(q[k], dq[k], ddq[k]) + a.friction_torque(dq[k]),
                atol=1e-9,
            )
        np.testing.assert_array_equal(back.torque_offset, ident.torque_offset)
        with pytest.raises(ConfigError, match="not 'panda'"):
            Identification.load(path, load_robot("panda"))
        d2 = json.loads(path.read_text())
        d2["parameters"] = d2["parameters"][:-10]  # one body short
        path.write_text(json.dumps(d2))
        with pytest.raises(ConfigError, match="60 parameters and 7 joints.*has 70 and 7"):
            Identification.load(path, model)
        del d2["parameters"]
        path.write_text(json.dumps(d2))
        with pytest.raises(ConfigError, match="not a coexist identification file"):
            Identification.load(path)
        with pytest.raises(ConfigError, match="does not exist.*coexist identify"):
            Identification.load(Path(d) / "none.json")


def test_identification_on_the_real_lwr4p_predicts_another_trajectory() -> None:
    # fitted on m1, tested on m3 (another, faster trajectory, not seen by the fit); measured
    # (every 2nd sample): RMS per joint nominal [1.10 2.07 0.30 2.62 0.87 0.76 0.29] Nm,
    # identified [0.71 0.41 0.29 0.38 0.29 0.32 0.22] Nm; without the friction terms joint 3
    # got worse (0.71 Nm), traded for joints 2 and 4
    logs = {k: load_joint_log(real_path("lwr4plus_free_motion", f"{k}.npz")) for k in ("m1", "m3")}
    model = load_robot("lwr4p")
    m1 = logs["m1"]
    ident = identify_inertial_parameters(model, m1.q, m1.dq, m1.ddq, m1.tau, every=2)
    fitted = ident.apply(model)
    m3 = logs["m3"]

    def rms(mod: RobotModel, offset: np.ndarray | float) -> np.ndarray:
        e = [
            m3.tau[k] - offset - mod.inverse_dynamics(m3.q[k], m3.dq[k], m3.ddq[k])
            for k in range(0, m3.n_samples, 2)
        ]
        return np.sqrt(np.mean(np.square(e), axis=0))

    nominal, identified = rms(model, 0.0), rms(fitted, ident.torque_offset)
    print(f"m3 RMS nominal {nominal.round(2)} Nm, identified {identified.round(2)} Nm")
    assert np.all(identified <= nominal + 0.02)  # no joint traded for another
    assert np.all(identified[[1, 3]] < 0.3 * nominal[[1, 3]])  # joints 2 and 4
    assert np.sqrt(np.mean(identified**2)) < 0.5 * np.sqrt(np.mean(nominal**2))


def test_excitation_starts_and_ends_at_rest_within_its_amplitude() -> None:
    model = load_robot("lwr4p")
    q0 = Q0.copy()
    q0[1] = model.q_max[1] - 0.2  # joint 2 near its limit: its swing is cut
    ex = ExcitationTrajectory(q0, 10.0, 0.5, model.q_min, model.q_max, seed=4)
    for t in (0.0, 10.0, -1.0, 12.0):
        q, dq = ex(t)
        np.testing.assert_allclose(q, q0, atol=1e-12)
        np.testing.assert_allclose(dq, 0.0, atol=1e-12)
    ts = np.linspace(0, 10, 4001)
    qs, dqs = (np.array(x) for x in zip(*(ex(t) for t in ts), strict=True))
    swing = np.abs(qs - q0).max(axis=0)
    # each joint swings its amplitude or up to 0.1 rad from its nearer limit: joint 2 0.1 rad
    # (0.2 rad from it), joint 4 (at -1.5 rad, its limit -2.09 rad) 0.49 rad
    room = np.minimum(q0 - model.q_min, model.q_max - q0) - 0.1
    np.testing.assert_allclose(swing, np.minimum(0.5, room), rtol=2e-3)
    assert swing[1] == pytest.approx(0.1, rel=2e-3) and swing[3] < 0.5
    np.testing.assert_allclose(np.gradient(qs, ts, axis=0)[5:-5], dqs[5:-5], atol=2e-3)


def test_identification_and_inertial_parameters_refuse_bad_input() -> None:
    model = load_robot("lwr4p")
    t, q, dq, ddq = _excite(model, 2.0)
    tau = np.zeros_like(q)
    with pytest.raises(InputError, match=r"tau must be \(N, 7\)"):
        identify_inertial_parameters(model, q, dq, ddq, tau[:, :6])
    bad = dq.copy()
    bad[3, 2] = np.nan
    with pytest.raises(InputError, match="dq has non-finite values"):
        identify_inertial_parameters(model, q, bad, ddq, tau)
    with pytest.raises(InputError, match="too few"):
        identify_inertial_parameters(model, q[:10], dq[:10], ddq[:10], tau[:10])
    with pytest.raises(InputError, match="prior_rel"):
        identify_inertial_parameters(model, q, dq, ddq, tau, prior_rel=0.0)
    pi = inertial_parameters(model)
    with pytest.raises(InputError, match=r"10 finite values per body, \(70,\)"):
        model.with_inertial_parameters(pi[:-1])
    neg = pi.copy()
    neg[50] = -0.1
    with pytest.raises(InputError, match="mass must be > 0"):
        model.with_inertial_parameters(neg)
    with pytest.raises(InputError, match="friction must be"):
        model.with_inertial_parameters(pi, friction="default")
    with pytest.raises(InputError, match="amplitude"):
        ExcitationTrajectory(Q0, 5.0, -0.1, model.q_min, model.q_max)
    with pytest.raises(InputError, match="duration"):
        ExcitationTrajectory(Q0, 0.0, 0.1, model.q_min, model.q_max)
    # a friction the model keeps
    fr = ViscousCoulombFriction((0.1,) * 7, (0.0,) * 7)
    assert model.with_inertial_parameters(pi, friction=fr).friction is fr
