"""The contact worker: one control period behind the loop, the same results on its thread as in
the caller's, errors reported where the result is collected."""

from __future__ import annotations

import numpy as np
import pytest
from test_runner import _push, _scenario  # (pytest puts this folder on sys.path)

from coexist.depth.camera import Camera
from coexist.depth.localizer import ContactLocalizer
from coexist.errors import InputError, SimulationError
from coexist.experiments.contact_worker import ContactWorker
from coexist.experiments.runner import run_scenario
from coexist.robot import RobotModel, load_description
from coexist.sim.world import WorldConfig

Q = np.array([0.3, 0.6, 0.0, -1.0, 0.2, 0.5, 0.0])


@pytest.fixture(scope="module")
def touch():  # type: ignore[no-untyped-def]
    """A filtered frame with a small obstacle 1 cm in front of a candidate link, and the
    robot's description."""
    desc = load_description("lwr4p")
    cam: Camera = WorldConfig().default_camera()
    maker = ContactLocalizer(RobotModel(desc))
    frame = maker._synthetic_touch(Q, cam)
    assert frame is not None
    filtered, _ = maker.filter(frame, Q)
    return desc, filtered


@pytest.mark.parametrize("threaded", [True, False])
def test_a_job_is_collected_in_the_next_period(touch, threaded: bool) -> None:  # type: ignore[no-untyped-def]
    desc, filtered = touch
    direct = ContactLocalizer(RobotModel(desc))
    direct.set_filtered(filtered)
    want = direct.update(Q + 0.001)
    with ContactWorker(ContactLocalizer(RobotModel(desc)), threaded=threaded) as worker:
        assert worker.collect() is None  # nothing pending
        with pytest.raises(SimulationError, match="no filtered frame"):
            worker.submit(0.0, Q)
        worker.hand_over(filtered)
        assert worker.has_frames
        worker.submit(0.125, Q + 0.001)
        with pytest.raises(SimulationError, match="still pending"):
            worker.submit(0.13, Q)
        got = worker.collect()
        assert got is not None and got.t == 0.125
        assert worker.collect() is None
    loc = got.localization
    np.testing.assert_array_equal(loc.q, Q + 0.001)
    assert loc.status == "ok" and want.status == "ok"
    assert [p.link for p in loc.points] == [p.link for p in want.points]
    for a, b in zip(loc.points, want.points, strict=True):
        np.testing.assert_array_equal(a.position, b.position)
        np.testing.assert_array_equal(a.jacobian, b.jacobian)


@pytest.mark.parametrize("threaded", [True, False])
def test_a_failed_job_is_reported_where_it_is_collected(touch, threaded: bool) -> None:  # type: ignore[no-untyped-def]
    desc, filtered = touch
    with ContactWorker(ContactLocalizer(RobotModel(desc)), threaded=threaded) as worker:
        worker.hand_over(filtered)
        worker.submit(0.0, np.zeros(3))  # the arm has 7 joints
        with pytest.raises(SimulationError, match="contact worker failed") as err:
            worker.collect()
        assert isinstance(err.value.__cause__, InputError)
        # the worker goes on after a failed job
        worker.submit(0.005, Q)
        got = worker.collect()
        assert got is not None and got.localization.points


def test_bad_input_names_what_was_expected(touch) -> None:  # type: ignore[no-untyped-def]
    desc, _ = touch
    with pytest.raises(InputError, match="ContactLocalizer"):
        ContactWorker(desc)  # type: ignore[arg-type]
    with ContactWorker(ContactLocalizer(RobotModel(desc)), threaded=False) as worker:
        with pytest.raises(InputError, match="FilteredFrame"):
            worker.hand_over(np.zeros((424, 512)))  # type: ignore[arg-type]


def test_the_run_is_the_same_with_the_worker_on_its_thread_or_not() -> None:
    push = _push("link3", 2.5, 3.3, 12.0)
    logs = {
        threaded: run_scenario(
            _scenario([push], 3.6, localization={"threaded": threaded}), progress=False
        ).log
        for threaded in (True, False)
    }
    a, b = logs[True], logs[False]
    assert a["detected"].sum() > 20 and (a["link_est"] != "").sum() > 20
    for key in ("q", "dq_cmd", "r", "force_est", "point_est", "link_est", "min_distance"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
