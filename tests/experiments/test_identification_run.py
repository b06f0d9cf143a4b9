"""The runner's model identification: an excitation in the MuJoCo world of a mismatched
robot, fitted, against that world's own model (the ground truth)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from coexist.errors import ConfigError
from coexist.experiments.runner import (
    calibrate_thresholds,
    identify_model,
    make_trajectory,
    observer_model,
    start_posture,
)
from coexist.robot import RobotModel, load_description
from coexist.robot.mismatch import scale_link_masses
from coexist.sim.scenario import load_scenario


def _setup(identify_s: float, amplitude: float = 0.3):  # type: ignore[no-untyped-def]
    base = load_scenario("paper")
    sc = base.with_(
        mass_spread=0.1,
        observer=dataclasses.replace(
            base.observer, identify_s=identify_s, identify_amplitude=amplitude
        ),
    )
    desc = load_description("lwr4p")
    world_desc = scale_link_masses(desc, spread=sc.mass_spread, seed=sc.seed)
    q0 = start_posture(sc, RobotModel(desc), make_trajectory(sc))
    return sc, desc, world_desc, q0


def test_the_identified_model_is_the_mismatched_worlds_and_tightens_the_thresholds() -> None:
    sc, desc, world_desc, q0 = _setup(10.0)
    ident = identify_model(sc, desc, world_desc, q0)
    assert ident is not None
    nominal = RobotModel(desc)
    fitted = observer_model(nominal, ident)
    truth = RobotModel(world_desc)  # the simulated robot's masses
    rng = np.random.default_rng(0)
    before, after = [], []
    for _ in range(10):
        q = q0 + rng.uniform(-0.3, 0.3, 7)
        before.append(np.abs(truth.gravity(q) - nominal.gravity(q)).max())
        after.append(np.abs(truth.gravity(q) - fitted.gravity(q)).max())
    print(f"gravity error nominal {np.median(before):.3f} Nm, identified {np.median(after):.3f} Nm")
    assert np.median(before) > 0.3
    assert np.median(after) < 0.25 * np.median(before)
    # the task's contact-free residual, so the thresholds, shrink with the identified model
    plain, _ = calibrate_thresholds(sc, desc, world_desc, q0)
    tight, _ = calibrate_thresholds(sc, desc, world_desc, q0, ident)
    print(f"thresholds [Nm]: nominal {plain.round(2)}, identified {tight.round(2)}")
    assert tight[1] < 0.7 * plain[1] and tight[3] < 0.7 * plain[3]  # joints 2 and 4
    assert (
        identify_model(
            dataclasses.replace(sc, observer=load_scenario("paper").observer), desc, world_desc, q0
        )
        is None
    )  # identify_s = 0: off


def test_an_excitation_that_touches_the_table_is_refused() -> None:
    sc, desc, world_desc, _ = _setup(8.0, amplitude=0.6)
    q0 = np.array([0.0, 1.5, 0.0, -0.6, 0.0, 0.6, 0.0])  # the flange 8 cm above the table
    with pytest.raises(ConfigError, match=r"observer.identify_amplitude: .* touch 'world'"):
        identify_model(sc, desc, world_desc, q0)
