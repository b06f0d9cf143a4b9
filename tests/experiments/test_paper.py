"""`coexist run paper`: the paper's experiment end to end (82 s simulated, about 70 s here).

Its speed (``timing.realtime_factor``, 1.2-1.4 on this 2-core machine) is reported in
metrics.json and by the README, not asserted: speed is for benchmarks, not tests."""

from __future__ import annotations

import json

import numpy as np
import pytest

from coexist.cli import main
from coexist.experiments.metrics import contact_events


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    assert main(["run", "paper", "--out", str(out)]) == 0
    return out, json.loads((out / "metrics.json").read_text()), np.load(out / "log.npz")


def _episodes(states):
    """Split the state list into contact episodes: runs of non-idle states between idles."""
    eps, cur = [], []
    for s in states:
        if s["state"] == "idle":
            if cur:
                eps.append(cur)
            cur = []
        else:
            cur.append(s)
    if cur:
        eps.append(cur)
    return eps


def test_state_sequence_is_the_papers(paper):
    _, m, _ = paper
    states = m["states"]
    assert states[0]["state"] == "idle" and states[-1]["state"] == "idle"
    eps = _episodes(states)
    assert len(eps) == 5, states
    kinds = [[s["state"] for s in e if s["state"] != "safe_stop"] for e in eps]
    # 1: link 3, light: relax only (then back to idle)
    assert kinds[0] == ["relax"], states
    # 2, 3: link 6 and link 3, strong: abort (a brief relax while the push builds up is allowed)
    for k in (1, 2):
        assert kinds[k][-1] == "abort" and set(kinds[k]) <= {"relax", "abort"}, states
    # 4: the box on link 5, pressing harder and harder: relax first, then abort (the paper's
    # relax lasts a few seconds; here 0.1-1 s, depending on how the box lands)
    assert kinds[4 - 1][0] == "relax" and kinds[3][-1] == "abort", states
    # 5: the box wedged against link 3: abort until it is removed (after 78.5 s), then idle
    assert "abort" in kinds[4]
    idle_again = [s["t"] for s in states if s["state"] == "idle"][-1]
    assert idle_again > 78.5, states
    # the contact episodes start when the paper's do
    starts = [e[0]["t"] for e in eps]
    for t0, paper_t in zip(starts, (2.6, 13.0, 26.0, 46.0, 73.0), strict=True):
        assert paper_t - 1.5 < t0 < paper_t + 1.5, starts


def test_detection_and_task_metrics(paper):
    _, m, log = paper
    assert m["detection.false_alarms"] == 0
    # every true contact event is detected but taps: a metrics event spans 20 ms with gaps
    # under 0.1 s merged, so three 5 ms taps 15 ms apart are one. Measured: seed 0 has one
    # missed, the wedged box pulled away at 78.7 s tapping link 3 in three ticks of 3-7 N
    # (0.08 N s in all; the residual reaches 0.4 of its threshold). Every event in contact for
    # 20 ms in all is detected
    t, f = log["t"], np.linalg.norm(log["force_true"], axis=1)
    det = log["detected"].astype(bool)
    missed = [
        (a, b) for a, b in contact_events(t, f > 1.0) if not np.any(det & (t >= a - 0.1) & (t <= b))
    ]
    assert len(missed) == m["detection.missed"] <= 1
    for a, b in missed:
        assert np.sum(f[(t >= a) & (t <= b)] > 1.0) * 0.005 < 0.02, (a, b)
    assert m["task.error_m_max_relax"] <= 0.005
    assert m["task.error_m_max_idle"] <= 0.001
    # safe stops (vision lost for > 100 ms) are at most brief blips
    safe = log["state"] == 3
    assert safe.sum() * 0.005 < 0.5


def test_localization_meets_the_bars(paper):
    # measured (2-core Xeon, with the refiner's relink_margin 4): 0.89 cm, 97.6 % (seeds 1-4:
    # 0.97 / 97.8, 0.93 / 96.7, 1.07 / 97.9, 0.86 / 95.2); before it (2-core AMD EPYC):
    # 0.91 cm, 97.5 % (seeds 1-4: 0.97 cm / 97.8 %, 0.95 / 96.5,
    # 1.11 / 97.7, 0.88 / 94.7), with the force from [observer] force_gain = 100 and the
    # limiter's redistribution at a joint's guard (without it: 0.90 / 97.6; seeds 1-4: 0.91 /
    # 97.5, 0.85 / 96.2, 1.06 / 97.5, 0.90 / 94.6); with the
    # detection's residual (K_I = 50) for the force as well and the joint-limit guard of
    # before: 1.03 cm / 95.4 % (seeds 1-4: 1.12 / 94.9, 1.22 / 97.1, 0.98 / 97.9, 0.90 / 96.7)
    _, m, _ = paper
    assert m["localization.error_m_median"] <= 0.02
    assert m["localization.link_accuracy"] >= 0.95


def test_force_meets_the_bar(paper):
    # measured 8.0 % (seeds 1-4: 7.3, 9.4, 9.4, 8.2 %), with the part of the force eq. 5
    # cannot observe filled in from the refined point's surface normal where the camera saw
    # the touch ([observer] force_prior = "normal", force_prior_gap = 0.03 m), for the
    # thresholds and the metrics; the arm's motion answers eq. 5's part. Eq. 5 alone at the
    # same points 13.1 % (13.7-16.3 %). The median lies between the box's ticks on link 5
    # (about 3 %) and the touches of link 3 (18-21 % with the prior, 26-27 % without: its J_c
    # has rank 2, the shoulder's three axes meeting in one point), so it moves with the share
    # of each (docs/scenarios.md, [observer]). Before the controller's force filter, without
    # the prior: 9.2 %, the chattering arm having bounced the push on link 3
    _, m, _ = paper
    assert m["force.rel_error_median"] <= 0.10


def test_force_per_link(paper):
    # the run's median mixes its contacts by their ticks; per touched link (seed 0): link 3
    # 18.7 %, link 5 2.9 %, link 6 3.9 % (seeds 1-4: link 3 17.6-20.9 %, links 5-6 2.8-5.8 %);
    # without the force prior link 3 26.4 % (26.6-27.1 %), links 5-6 the same
    _, m, _ = paper
    by_link = m["force.rel_error_median_by_link"]
    assert by_link["link5"] <= 0.10 and by_link["link6"] <= 0.10, by_link
    # link 3: the part eq. 5 cannot observe is filled in only where the camera saw the touch
    assert 0.10 < by_link["link3"] < 0.30, by_link
    assert m["force.rel_error_observable_median"] <= 0.10
    # the prior helps: eq. 5 alone at the same points errs more
    assert m["force.rel_error_median"] < m["force.rel_error_eq5_median"] - 0.02


def test_touches_follow_the_script(paper):
    # metrics.json's touches, one per true contact event: the script's pushes in order, each on
    # its link; measured (seed 0) link 3's light push 11.8 % (eq. 5 26.9 %, 26.3 % at the true
    # contact: the force along the shoulder line, which no joint torque sees), link 6 4.9 %,
    # link 3's strong push 23.9 %, the box on links 5-6 3.1 %, the wedged box 31.2 / 15.7 %
    _, m, _ = paper
    touches = m["touches"]
    assert len(touches) == m["detection.true_events"]
    assert sum(not e["detected"] for e in touches) == m["detection.missed"]

    def main_link(e):
        return max(e["links"], key=e["links"].get)

    long = [e for e in touches if e["t_end_s"] - e["t_start_s"] > 1.0]  # not the grazes
    assert [main_link(e) for e in long][:4] == ["link3", "link6", "link3", "link5"], long
    assert main_link(long[-1]) == "link3" and long[-1]["t_start_s"] > 70.0
    # the camera sees each scripted push from the camera's side of the arm (measured 89.8-99.9 %
    # of the detected ticks; seed 5's box at rest behind link 3 at the wedge's end is a touch
    # the camera does not see, and the controller stops there)
    assert all(e["localization.camera_fraction"] >= 0.85 for e in long), long
    assert "relax" in long[0]["states"] and "abort" not in long[0]["states"]
    assert all("abort" in e["states"] for e in long[1:4])
    # the box on links 5-6 (full-rank J_c) against link 3's light push: what eq. 5 cannot see
    # on link 3 is most of that touch's error
    box, light = long[3], long[0]
    assert box["force.rel_error_median"] < 0.1 < light["force.rel_error_eq5_median"]
    assert light["force.rel_error_true_point_median"] > 2 * light["force.residual_rel_error_median"]


def test_the_command_does_not_chatter(paper):
    # periods in which a joint's command reverses by over 0.5 rad/s each way: seed 0 0 (seeds
    # 1-4: 20, 21, 16, 5, isolated ones in the wedge's abort: as the contact fades to 1-2 N the
    # admittance, at its 0.25 m/s cap from 0.5 N on (K_a = 0.5), follows that estimate's
    # wandering direction through link 3's nearly singular J_c, the upper arm upright); 359
    # without the force filter (166-334 over seeds 1-4), the command flipping every 5 ms through
    # the first push and both aborts on link 3
    _, m, _ = paper
    assert m["control.chatter_ticks"] <= 40


def test_force_on_full_rank_contacts(paper):
    # the observer's bar where J_c has full rank (links 5-6 here), in the closed loop:
    # measured 3.2 % over 54 % of the force ticks (seeds 1-4: 3.0-3.4 % over 50-56 %)
    _, m, _ = paper
    assert m["force.rel_error_full_rank_median"] <= 0.10
    assert 0.2 < m["force.full_rank_fraction"] < 0.8


def test_the_residual_is_at_its_noise_floor(paper):
    # the force's residual against MuJoCo's true contact torque (tau_ext_true): measured 0.20
    # Nm / 4.5 % (seeds 0-4: 3.8-4.5 %), the joint velocity's noise through K_I M, the same
    # 0.17-0.19 Nm in every touch (docs/measurements.md, 2026-12-25)
    _, m, _ = paper
    assert m["force.residual_error_nm_median"] < 0.3
    assert m["force.residual_rel_error_median"] < 0.08


def test_refinement_beats_the_cameras_point(paper):
    # the residual refinement against the depth-space point alone, on the same ticks
    _, m, _ = paper
    assert m["localization.error_m_median"] < 0.75 * m["localization.depth_only_error_m_median"]
    assert m["localization.link_accuracy"] > m["localization.depth_only_link_accuracy"] + 0.1


def test_figures_written(paper):
    out, _, _ = paper
    assert (out / "fig5.png").stat().st_size > 50_000
    assert (out / "snapshots.png").stat().st_size > 50_000
