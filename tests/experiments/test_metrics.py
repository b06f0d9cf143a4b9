"""compute_metrics on a made-up log whose answers are known."""

from __future__ import annotations

import numpy as np
import pytest

from coexist.control.contact_controller import ControlState
from coexist.experiments.metrics import STATES, compute_metrics, meets_bar


def _log(states: list[tuple[float, ControlState]], task_error: np.ndarray, t: np.ndarray) -> dict:
    n = t.size
    code = np.zeros(n, int)
    for t0, s in states:
        code[t >= t0] = STATES.index(s)
    return {
        "t": t,
        "force_true": np.zeros((n, 3)),
        "detected": np.zeros(n, bool),
        "point_est": np.full((n, 3), np.nan),
        "point_error": np.full(n, np.nan),
        "link_touched": np.zeros(n, bool),
        "point_error_depth": np.full(n, np.nan),
        "link_touched_depth": np.zeros(n, bool),
        "force_est": np.zeros((n, 3)),
        "force_obs_basis": np.zeros((n, 3, 3)),
        "force_true_point": np.full((n, 3), np.nan),
        "force_true_rank": np.zeros(n, int),
        "state": code,
        "task_error": task_error,
    }


def test_task_errors_leave_out_the_resume_after_an_abort() -> None:
    t = np.arange(0.0, 10.0, 0.005)
    te = np.full(t.size, 1e-4)
    I, R, A = ControlState.IDLE, ControlState.RELAX, ControlState.ABORT
    states = [(0.0, I), (3.0, A), (5.0, I), (5.2, R), (5.8, I), (7.0, R), (8.0, I)]
    te[(t >= 3.0) & (t < 5.0)] = 0.2  # the abort leaves the path
    te[(t >= 5.0) & (t < 5.8)] = 0.02  # and blends back onto it: a relax begins meanwhile
    te[(t >= 7.0) & (t < 8.0)] = 0.001  # a relax of its own
    te[(t >= 0.0) & (t < 0.5)] = 0.05  # the start
    m = compute_metrics(_log(states, te, t), 10.0, [], [])
    assert m["task.error_m_max_relax"] == pytest.approx(0.001)
    assert m["task.error_m_max_relax_all"] == pytest.approx(0.02)
    assert m["task.error_m_max_idle"] == pytest.approx(1e-4)  # not the start, not the blend
    seq = ["idle", "abort", "idle", "relax", "idle", "relax", "idle"]
    assert [s["state"] for s in m["states"]] == seq
    assert m["detection.false_alarms"] == 0 and m["detection.missed"] == 0


def test_chatter_counts_reversals_of_the_command_only() -> None:
    from coexist.experiments.metrics import CHATTER_RAD_S, chatter_ticks

    n = 200
    smooth = np.outer(np.sin(np.linspace(0.0, 3.0, n)), np.ones(7))  # 1 rad/s over 1 s
    assert chatter_ticks(smooth) == 0
    flip = smooth.copy()
    flip[100:120:2, 3] += 2.0 * CHATTER_RAD_S  # ten periods 1 rad/s up, then back down
    # each raised period is a reversal, and so is each period between two of them
    assert chatter_ticks(flip) == 19
    small = smooth.copy()
    small[100:120:2, 3] += 0.8 * CHATTER_RAD_S  # reversals under the threshold
    assert chatter_ticks(small) == 0
    assert chatter_ticks(smooth[:2]) == 0


def test_force_error_per_touched_link() -> None:
    t = np.arange(0.0, 1.0, 0.005)
    n = t.size
    log = _log([(0.0, ControlState.RELAX)], np.zeros(n), t)
    log["detected"][:] = True
    log["point_est"][:] = 0.0
    log["force_true"][:, 1] = 10.0
    log["link_true"] = np.array(["link3"] * 120 + ["link5"] * 80)
    log["force_est"][:, 1] = np.where(log["link_true"] == "link3", 7.5, 9.8)  # 25 %, 2 %
    m = compute_metrics(log, 1.0, [], [])
    assert m["force.rel_error_median_by_link"] == pytest.approx({"link3": 0.25, "link5": 0.02})
    assert m["force.rel_error_median"] == pytest.approx(0.25)  # the run's median: link 3's


def test_link_accuracy_over_the_candidate_links() -> None:
    t = np.arange(0.0, 1.0, 0.005)
    n = t.size  # 200 ticks in contact, detected, with a point
    log = _log([(0.0, ControlState.ABORT)], np.zeros(n), t)
    log["detected"][:] = True
    log["point_est"][:] = 0.0
    log["point_error"][:] = 0.01
    log["force_true"][:, 1] = 10.0
    # 20 ticks mostly on link 2 (not a candidate: never reported), 180 on link 3, 9 of them
    # put on the wrong link
    log["link_true"] = np.array(["link2"] * 20 + ["link3"] * 180)
    log["link_touched"] = np.array([False] * 20 + [True] * 171 + [False] * 9)
    m = compute_metrics(log, 1.0, [], [], candidate_links=("link3", "link4"))
    assert m["localization.link_accuracy"] == pytest.approx(171 / 200)
    assert m["localization.link_accuracy_candidates"] == pytest.approx(171 / 180)
    assert m["localization.non_candidate_fraction"] == pytest.approx(0.1)
    # the bar is the candidates' (the localisation issue's touches of links 3-7): 95 % here,
    # 85.5 % over every tick
    assert meets_bar(m, "localization.link_accuracy_candidates")
    m = compute_metrics(log, 1.0, [], [])  # unknown candidates
    assert m["localization.link_accuracy_candidates"] is None
    assert m["localization.non_candidate_fraction"] is None


def test_touches_give_each_contact_event_its_own_figures() -> None:
    t = np.arange(0.0, 6.0, 0.005)
    n = t.size
    I, R, A = ControlState.IDLE, ControlState.RELAX, ControlState.ABORT
    log = _log([(0.0, I), (1.05, R), (2.0, I), (3.1, A), (5.0, I)], np.zeros(n), t)
    first, second = (t >= 1.0) & (t < 2.0), (t >= 3.0) & (t < 4.0)
    log["force_true"][first, 1] = 10.0
    log["force_true"][second, 2] = 30.0
    log["link_true"] = np.where(first, "link3", np.where(second, "link6", ""))
    log["link_true"][np.flatnonzero(second)[:50]] = "link7"  # the second starts on link 7
    # the first is detected with a point 1 cm off on the right link and 20 % force error; the
    # second is never detected
    log["detected"][first] = True
    log["point_est"][first] = 0.0
    log["point_error"][first] = 0.01
    log["link_touched"][first] = True
    log["force_est"][first, 1] = 8.0
    log["force_est_eq5"] = log["force_est"].copy()
    log["force_est_eq5"][first, 1] = 7.0
    # the camera sees the first touch in its first 150 ticks of 200, then loses it
    log["loc_status"] = np.where(first, "no obstacle near the candidate links", "")
    log["loc_status"][np.flatnonzero(first)[:150]] = "ok"
    m = compute_metrics(log, 6.0, [], [])
    first_t, second_t = m["touches"]
    assert (first_t["t_start_s"], second_t["t_start_s"]) == (1.0, 3.0)
    assert first_t["links"] == {"link3": 200}
    assert second_t["links"] == {"link7": 50, "link6": 150}
    assert first_t["states"] == ["idle", "relax"] and second_t["states"] == ["idle", "abort"]
    assert first_t["detected"] and not second_t["detected"]
    assert first_t["force_n_median"] == pytest.approx(10.0)
    assert second_t["force_n_median"] == pytest.approx(30.0)
    assert first_t["localization.error_m_median"] == pytest.approx(0.01)
    assert first_t["localization.link_accuracy"] == 1.0
    assert first_t["localization.camera_fraction"] == pytest.approx(0.75)
    assert second_t["localization.camera_fraction"] is None  # never detected
    assert first_t["force.rel_error_median"] == pytest.approx(0.2)
    assert first_t["force.rel_error_eq5_median"] == pytest.approx(0.3)
    # no ticks to measure in the missed one; signals the log lacks: null
    assert second_t["localization.error_m_median"] is None
    assert second_t["force.rel_error_median"] is None
    assert first_t["force.residual_rel_error_median"] is None  # no tau_ext_true in this log
    assert first_t["force.rel_error_true_point_median"] is None  # force_true_point all NaN
    # the run's figures are those of its one measured touch here
    assert m["force.rel_error_median"] == pytest.approx(first_t["force.rel_error_median"])
    assert m["detection.missed"] == 1
