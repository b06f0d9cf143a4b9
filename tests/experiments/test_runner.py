"""The multi-rate runner end to end on short scenarios: states, metrics, outputs, determinism."""

from __future__ import annotations

import json

import numpy as np
import pytest

from coexist.errors import CoexistError, ConfigError
from coexist.experiments.run import run
from coexist.experiments.runner import FORCE_LEVER_TOL_M, run_scenario
from coexist.observer import estimate_force
from coexist.robot import RobotModel, load_description
from coexist.sim.scenario import parse_scenario
from coexist.sim.world import WorldConfig

HAND = {
    "name": "hand",
    "shape": "capsule",
    "size": [0.045, 0.12],
    "axis": [0.0, 1.0, 0.0],
    "park": [-0.3, -1.0, 0.65],
    "mass": 0.3,
    "stiffness": 400.0,
    "damping": 40.0,
}
BASE = {
    "robot": {"name": "lwr4p", "q_guess": [0.0, 0.5, 0.0, -1.5, 0.0, 0.9, 0.0]},
    "cameras": [{"name": "kinect", "eye": [2.2, 0.0, 1.6], "target": [-0.3, 0.0, 0.45]}],
    "observer": {"calibration_s": 3.0},
}


def _scenario(pushes, duration, **extra):
    return parse_scenario(
        {
            **BASE,
            "name": "t",
            "duration": duration,
            "pushers": [{**HAND, "pushes": pushes}],
            **extra,
        }
    )


def _push(link, contact, release, force, point=(0.0, 0.0, 0.07)):
    return {
        "link": link,
        "point": list(point),
        "direction": [0.0, 1.0, 0.0],
        "start": contact - 2.0,
        "contact": contact,
        "release": release,
        "end": release + 1.5,
        "depth": 0.3,
        "max_force": force,
    }


@pytest.fixture(scope="module")
def relax_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("relax")
    sc = _scenario([_push("link3", 2.5, 5.0, 12.0)], 8.0)
    metrics = run(sc, out, progress=False)
    return out, metrics


def test_light_push_on_link_3_is_relax_then_idle(relax_run):
    out, m = relax_run
    assert [s["state"] for s in m["states"]] == ["idle", "relax", "idle"]
    assert m["detection.false_alarms"] == 0 and m["detection.missed"] == 0
    assert m["localization.link_accuracy"] >= 0.95
    # measured 2.9 cm (1.4 cm over the first second of the push; later the hand slides partly
    # behind link 3 as the arm yields, and the camera sees its nearest points 6-8 cm away)
    assert m["localization.error_m_median"] <= 0.04
    assert m["task.error_m_max_relax"] <= 0.005
    assert m["task.error_m_max_idle"] <= 0.001


def test_the_residual_against_the_true_external_torque(relax_run):
    # tau_ext_true: MuJoCo's contacts through the robot's Jacobians, what the residual
    # estimates; 0 without a contact
    out, m = relax_run
    log = np.load(out / "log.npz")
    f_true = np.linalg.norm(log["force_true"], axis=1)
    tau = log["tau_ext_true"]
    assert np.all(tau[f_true == 0] == 0.0)
    assert np.all(np.linalg.norm(tau[f_true > 2.0], axis=1) > 0.1)
    # measured 6.4 % (0.16 Nm): the joint velocity's noise, which reaches the residual
    # through K_I M unfiltered, and its 20 ms lag as the hand presses and lets go
    assert m["force.residual_rel_error_median"] < 0.12
    assert 0.02 < m["force.residual_error_nm_median"] < 0.4


def test_outputs_are_written(relax_run):
    out, m = relax_run
    saved = json.loads((out / "metrics.json").read_text())
    for key in (
        "detection.delay_ms_median",
        "detection.false_alarms",
        "detection.missed",
        "localization.error_m_median",
        "localization.error_m_p95",
        "localization.link_accuracy",
        "force.error_n_median",
        "force.rel_error_median",
        "force.rel_error_true_point_median",
        "force.rel_error_full_rank_median",
        "force.residual_rel_error_median",
        "task.error_m_max_idle",
        "task.error_m_max_relax",
        "states",
        "timing.contact_ms_median",
        "timing.control_ms_median",
        "timing.realtime_factor",
    ):
        assert key in saved, key
    # a touch of link 3 alone: every counted tick is on a candidate link
    assert saved["localization.non_candidate_fraction"] == 0.0
    assert saved["localization.link_accuracy_candidates"] == saved["localization.link_accuracy"]
    log = np.load(out / "log.npz")
    n = log["t"].size
    assert n == 1600  # 8 s at 200 Hz
    for key, shape in (
        ("q", (n, 7)),
        ("dq", (n, 7)),
        ("dq_cmd", (n, 7)),
        ("tau", (n, 7)),
        ("r", (n, 7)),
        ("r_force", (n, 7)),
        ("force_est", (n, 3)),
        ("force_true", (n, 3)),
        ("force_true_point", (n, 3)),
        ("force_true_rank", (n,)),
        ("tau_ext_true", (n, 7)),
        ("point_est", (n, 3)),
        ("point_true", (n, 3)),
        ("x", (n, 3)),
        ("x_d", (n, 3)),
        ("admittance_error", (n, 3)),
        ("state", (n,)),
        ("link_est", (n,)),
        ("link_true", (n,)),
        ("pusher_pos", (n, 1, 3)),
    ):
        assert log[key].shape == shape, key
    # the hand waits at its parking place, then comes within reach of link 3
    np.testing.assert_allclose(log["pusher_pos"][0, 0], HAND["park"], atol=1e-3)
    assert np.linalg.norm(log["pusher_pos"][-1, 0] - log["pusher_pos"][0, 0]) > 0.1 or np.any(
        np.linalg.norm(log["pusher_pos"][:, 0] - HAND["park"], axis=1) > 0.5
    )
    assert (out / "fig5.png").stat().st_size > 20_000
    assert (out / "snapshots.png").stat().st_size > 20_000
    assert [s["state"] for s in saved["snapshots"]] == ["relax", "relax", "idle"]


def _observable_error(log, model, on):
    """Median over the ticks ``on`` of eq. 5 at the true point against the truth's part that
    eq. 5 can see there (on link 3, all but the component along the line from the shoulder's
    meeting axes, link 2's origin, to the contact), relative to the true force."""
    seen = []
    for k in np.flatnonzero(on):
        u = log["point_true"][k] - model.link_pose(log["q"][k], "link2")[:3, 3]
        u /= np.linalg.norm(u)
        f, f_tp = log["force_true"][k], log["force_true_point"][k]
        seen.append(np.linalg.norm(f - (f @ u) * u - f_tp) / np.linalg.norm(f))
    return float(np.median(seen))


def _on_link3(log):
    on3 = log["detected"] & (log["link_true"] == "link3")
    return on3 & (np.linalg.norm(log["force_true"], axis=1) > 5.0)


def test_force_at_the_true_contact(relax_run):
    # eq. 5 at the true point: on the LWR4+'s link 3 the three shoulder axes meet in one
    # point (link 2's origin), so J_c^T has rank 2 there: a force along the line from that
    # point to the contact moves no joint. The estimate is the truth less that component, up
    # to the observer's lag and noise
    out, m = relax_run
    log = np.load(out / "log.npz")
    model = RobotModel(load_description("lwr4p"), WorldConfig().base_pose())
    on3 = _on_link3(log)
    assert on3.sum() > 100
    assert np.all(log["force_true_rank"][on3] == 2)
    along = []
    for k in np.flatnonzero(on3):
        u = log["point_true"][k] - model.link_pose(log["q"][k], "link2")[:3, 3]
        f_tp = log["force_true_point"][k]
        along.append(abs(f_tp @ u) / np.linalg.norm(u) / np.linalg.norm(f_tp))
    assert max(along) < 1e-6
    # measured 8.9 %: r lags the force by 1/K_I (20 ms) as the hand presses and lets go
    assert _observable_error(log, model, on3) < 0.15
    assert m["force.rel_error_true_point_median"] > 0.05  # what the line of action hides
    assert m["force.full_rank_fraction"] == 0.0  # every touch of this run is on link 3
    # the force prior by default: the part eq. 5 cannot see is filled in from the surface
    # normal where the camera saw the touch (97 % of these ticks), and eq. 5's estimate is
    # kept elsewhere. Not a gain in this run: 13.9 % against eq. 5's 9.9 % at the same points
    # (the point right to 0.8 cm), the push's force being further from the normal than eq. 5's
    # minimum-norm force is from the truth; over the 33 runs measured the prior gains
    # (docs/scenarios.md, [observer] force_prior)
    completed = np.any(log["force_est"] != log["force_est_eq5"], axis=1)
    assert 0.5 < completed[on3].mean() <= 1.0, completed[on3].mean()
    assert m["force.rel_error_eq5_median"] < 0.12 and m["force.rel_error_median"] < 0.17
    assert m["force.rel_error_full_rank_median"] is None
    # no force_gain by default: the force comes from the detection's residual
    np.testing.assert_array_equal(log["r_force"], log["r"])


def test_force_gain_estimates_eq5_from_a_faster_residual():
    # [observer] force_gain: a second observer's residual (10 ms instead of 20 ms) gives eq. 5
    # at the point the camera and the first residual found
    sc = _scenario(
        [_push("link3", 2.5, 5.0, 12.0)],
        8.0,
        observer={**BASE["observer"], "force_gain": 100.0},
    )
    log = run_scenario(sc, progress=False).log
    model = RobotModel(load_description("lwr4p"), WorldConfig().base_pose())
    on = log["detected"] & (log["link_est"] != "")
    assert on.sum() > 100
    assert np.abs(log["r_force"][on] - log["r"][on]).max() > 0.05
    for k in np.flatnonzero(on)[::7]:  # eq. 5's force, before the force prior
        J = model.contact_jacobian(log["q"][k], str(log["link_est"][k]), log["point_est"][k])
        f = estimate_force(J, log["r_force"][k], atol=FORCE_LEVER_TOL_M).force
        np.testing.assert_allclose(log["force_est_eq5"][k], f, rtol=0, atol=1e-9)
    # both residuals against the true external torque J^T F along the same run: the faster
    # one follows the touch's onset closer (its lag is 10 ms, not 20) and is noisier where the
    # push is steady and before it. Measured: onset 0.30 / 0.41 Nm, steady 0.20 / 0.16 Nm,
    # contact-free spread 0.061 / 0.035 Nm (force_gain / gain)
    t, ft = log["t"], np.linalg.norm(log["force_true"], axis=1)
    tau = np.zeros_like(log["r"])
    for k in np.flatnonzero(ft > 0):
        J = model.contact_jacobian(log["q"][k], str(log["link_true"][k]), log["point_true"][k])
        tau[k] = J.T @ log["force_true"][k]
    k0 = int(np.flatnonzero(ft > 0)[0])
    steady, free = (t > 3.5) & (t < 4.5), (t > 1.0) & (t < 2.0)
    err = {n: np.linalg.norm(log[n] - tau, axis=1) for n in ("r", "r_force")}
    assert err["r_force"][k0 : k0 + 20].mean() < 0.85 * err["r"][k0 : k0 + 20].mean()
    assert np.median(err["r_force"][steady]) > np.median(err["r"][steady])
    assert log["r_force"][free].std(axis=0).mean() > 1.3 * log["r"][free].std(axis=0).mean()
    with pytest.raises(ConfigError, match="force_gain"):
        _scenario([], 1.0, observer={"force_gain": 0.0})


def test_strong_push_aborts_and_resumes():
    # on link 4 (J_c of full rank). The same push on link 3 at this posture relaxes only: its
    # true force stays at 18-20 N (p95) while the relax term yields, and its peak of 32 N reads
    # as 24 N (eq. 5 cannot see the part along the line through the shoulder; 23 N with the
    # force prior, the peak coming where the camera did not see the touch). Before the
    # controller's force filter (force_filter_hz) the command's 100 Hz cycle shook the hand
    # into 43 N spikes, read as 32 N, which aborted
    sc = _scenario([_push("link4", 2.5, 4.5, 35.0)], 9.0)
    res = run_scenario(sc, progress=False)
    states = res.log["state"]
    names = ["idle", "relax", "abort", "safe_stop"]
    seq = [names[s] for i, s in enumerate(states) if i == 0 or s != states[i - 1]]
    assert "abort" in seq and seq[-1] == "idle", seq
    assert "safe_stop" not in seq, seq
    # the task resumed: the end effector tracks again at the end
    assert res.log["task_error"][-50:].max() < 0.002


def test_same_seed_same_run():
    sc = _scenario([_push("link3", 1.0, 1.6, 12.0)], 1.8)
    a = run_scenario(sc, progress=False).log
    b = run_scenario(sc, progress=False).log
    for key in ("q", "tau", "r", "force_est", "point_est", "state"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_localizing_only_during_a_contact_changes_nothing_the_system_uses():
    push = _push("link3", 2.5, 3.5, 12.0)
    logs = {
        when: run_scenario(_scenario([push], 4.0, localization={"when": when}), progress=False).log
        for when in ("contact", "always")
    }
    a, b = logs["contact"], logs["always"]
    det = a["detected"].astype(bool)
    assert det.sum() > 20 and not det.all()
    for key in ("q", "dq_cmd", "r", "force_est", "state", "task_error"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    for key in ("point_est", "link_est", "cand_point"):  # what a detected contact gets
        np.testing.assert_array_equal(a[key][det], b[key][det], err_msg=key)
    # "always" also estimates before the touch (the robot-obstacle distance), "contact" not:
    # its last job, of the last detected period, is collected one period after it
    assert np.isfinite(b["min_distance"][~det]).any()
    after = np.r_[False, det[:-1]] & ~det
    assert after.any() and np.isnan(a["min_distance"][~det & ~after]).all()


def test_refinement_starts_from_every_near_candidate():
    """The camera's candidates are priors of their own: a touch the isolated candidate is far
    from is found from another one near it; the cheapest refinement wins."""
    from coexist.experiments.observer_validation import sample_surface_point
    from coexist.experiments.runner import refine_from_candidates
    from coexist.observer import ContactRefiner
    from coexist.robot import RobotModel, load_description

    model = RobotModel(load_description("lwr4p"))
    refiner = ContactRefiner(model, residual_std_nm=0.08)
    q = np.array([0.3, 0.6, -0.4, -1.3, 0.5, 0.9, 0.2])
    sp = sample_surface_point(model, q, "link5", np.random.default_rng(2))
    F = -15.0 * sp.normal + 3.0 * np.cross(sp.normal, [0.0, 0.0, 1.0])
    r = model.contact_jacobian(q, "link5", sp.position).T @ F
    far = model.link_pose(q, "link3")[:3, 3]  # the isolated candidate: on link 3, far away
    near = sp.position + np.array([0.02, -0.01, 0.0])
    ref, spent = refine_from_candidates(refiner, q, r, [far, near], ["link3", "link5"], 0)
    assert ref is not None and ref.link == "link5" and spent > 0
    assert np.linalg.norm(ref.position - sp.position) < 0.015
    alone = refiner.refine(q, r, far, "link3")
    assert alone is None or np.linalg.norm(alone.position - sp.position) > 0.05
    # two candidates on the touched link: the cheaper refinement (from the nearer one) is kept
    other = sp.position + np.array([0.0, 0.03, 0.02])
    ref2, _ = refine_from_candidates(refiner, q, r, [other, near], ["link5", "link5"], 1)
    direct = refiner.refine(q, r, near, "link5")
    assert ref2 is not None and direct is not None
    np.testing.assert_allclose(ref2.position, direct.position)
    # the same contact on link 3 a tick ago, and leaving link 3 made dear: it stays there
    sticky = ContactRefiner(model, residual_std_nm=0.08, switch_cost=1e4)
    ref3, _ = refine_from_candidates(sticky, q, r, [far, near], ["link3", "link5"], 0)
    assert ref3 is not None and ref3.link == "link5"
    kept, _ = refine_from_candidates(
        sticky, q, r, [far, near], ["link3", "link5"], 0, stay_on="link3"
    )
    assert kept is not None and kept.link == "link3"


def test_per_joint_residual_noise_of_the_wrong_length_names_the_key():
    from coexist.errors import ConfigError

    data = {
        **BASE,
        "observer": {"thresholds": [0.5] * 7},
        "localization": {"refine_residual_std": [0.1, 0.1]},
        "duration": 0.5,
    }
    with pytest.raises(ConfigError, match=r"localization.refine_residual_std: one value or 7"):
        run_scenario(parse_scenario(data), progress=False)
    # a per-joint controller gain: its length is known once the robot is loaded
    data = {**BASE, "observer": {"thresholds": [0.5] * 7}, "duration": 0.5}
    data["controller"] = {"max_acceleration": [1.0, 2.0]}
    with pytest.raises(
        ConfigError, match=r"^controller: ControllerConfig.max_acceleration must be a float or 7"
    ):
        run_scenario(parse_scenario(data), progress=False)


def test_replaying_the_refinement_on_the_log(relax_run):
    """The refinement replayed on a run's log: the run's sigma_r is in metrics.json; the
    refined point is no worse than the camera's; a refiner deaf to the residual keeps the
    camera's point; bad logs are refused."""
    from coexist.errors import InputError
    from coexist.experiments.replay import replay_refinement, scenario_refiner
    from coexist.experiments.runner import make_switch_test
    from coexist.observer import LinkSwitchTest

    out, m = relax_run
    sigma = np.array(m["refine_residual_std_nm"])
    assert sigma.shape == (7,) and 0.01 <= sigma.min() <= sigma.max() < 0.2
    log = dict(np.load(out / "log.npz"))
    sc = _scenario([_push("link3", 2.5, 5.0, 12.0)], 8.0)
    res = replay_refinement(log, scenario_refiner(sc, residual_std_nm=sigma), step=4)
    assert res.samples > 50
    assert res.link_accuracy >= 0.9
    assert res.error_m_median <= res.depth_error_m_median + 0.005
    deaf = replay_refinement(log, scenario_refiner(sc, residual_std_nm=1e6), step=4)
    # a refiner deaf to the residual keeps the camera's point, up to its 5 mm fine samples
    offsets = np.linalg.norm(deaf.points - log["point_depth"][deaf.ticks], axis=1)
    assert np.median(offsets) < 0.005, np.median(offsets)
    assert abs(deaf.error_m_median - deaf.depth_error_m_median) < 0.01
    assert deaf.depth_error_m_median == res.depth_error_m_median
    # the log holds the priors the run refined from: replayed in order with the run's
    # settings (its link test included), they give the run's points at every refined tick
    refiner = scenario_refiner(sc, residual_std_nm=sigma)
    cand = log["cand_point"]
    assert cand.shape == (log["t"].size, 3, 3) and log["cand_link"].shape == (log["t"].size, 3)
    ticks = np.flatnonzero(log["detected"] & ~np.isnan(cand[:, 0, 0]))
    assert ticks.size > 50
    np.testing.assert_array_equal(cand[ticks, 0], log["point_depth"][ticks])  # isolated first
    assert log["cand_distance"].shape == (log["t"].size, 3, 2)
    again = replay_refinement(
        log,
        refiner,
        min_force_n=-1.0,
        switch_test=make_switch_test(sc),
        camera_std_m=sc.localization.refine_camera_std,
        prior_gap_scale=sc.localization.refine_prior_gap_scale,
    )
    np.testing.assert_array_equal(again.ticks, ticks)
    assert again.links == tuple(str(x) for x in log["link_est"][ticks])
    np.testing.assert_allclose(again.points, log["point_est"][ticks], atol=1e-9)
    # an older log, without them: the isolated candidate alone
    old = {k: v for k, v in log.items() if k not in ("cand_point", "cand_link")}
    assert replay_refinement(old, refiner, step=4).samples == res.samples
    with pytest.raises(InputError, match="log lacks r"):
        replay_refinement({k: v for k, v in log.items() if k != "r"}, scenario_refiner(sc))
    with pytest.raises(InputError, match="step"):
        replay_refinement(log, scenario_refiner(sc), step=0)
    with pytest.raises(InputError, match="step must be 1"):
        replay_refinement(log, refiner, step=2, switch_test=LinkSwitchTest(4.0))


def test_normal_force_prior_fills_only_the_unobservable_part():
    # on link 3 the prior adds to eq. 5 a force along the line through the shoulder's axes,
    # which changes nothing of what the force explains of the residual (how much closer it
    # comes to the truth depends on the friction: docs/scenarios.md)
    data = {
        **BASE,
        "name": "t",
        "duration": 4.5,
        "observer": {**BASE["observer"], "force_prior": "normal"},
        "pushers": [{**HAND, "friction": 0.1, "pushes": [_push("link3", 2.5, 4.0, 12.0)]}],
    }
    log = run_scenario(parse_scenario(data), progress=False).log
    model = RobotModel(load_description("lwr4p"), WorldConfig().base_pose())
    f_true = np.linalg.norm(log["force_true"], axis=1)
    on = log["detected"] & (log["link_est"] == "link3") & (f_true > 3.0)
    assert on.sum() > 50
    added = log["force_est"][on] - log["force_est_eq5"][on]
    assert np.median(np.linalg.norm(added, axis=1) / f_true[on]) > 0.05
    for k, a in zip(np.flatnonzero(on), added, strict=True):
        Jc = model.contact_jacobian(log["q"][k], "link3", log["point_est"][k])
        assert np.linalg.norm(Jc.T @ a) < 1e-9 * max(1.0, np.linalg.norm(a))


class _StopAfter:
    """A stop signal that is set from its ``n + 1``-th question on (one per control tick)."""

    def __init__(self, n: int) -> None:
        self.n, self.asked = n, 0

    def is_set(self) -> bool:
        self.asked += 1
        return self.asked > self.n


def test_a_stopped_run_keeps_every_tick_it_simulated(tmp_path):
    import signal

    sc = _scenario([_push("link3", 1.0, 1.6, 12.0)], 1.8)
    before = signal.getsignal(signal.SIGINT)
    whole = run_scenario(sc, progress=False)
    assert whole.stopped_at_s is None
    assert signal.getsignal(signal.SIGINT) is before  # Ctrl-C's handler given back
    # asked before every tick but the first: 150 "no", then "yes" before tick 152
    stopped = run_scenario(sc, progress=False, stop=_StopAfter(150))
    t = stopped.log["t"]
    assert len(t) == 151 and stopped.stopped_at_s == pytest.approx(t[-1])
    for key, v in stopped.log.items():  # whole rows, the same as the full run's first ones
        assert len(v) == 151, key
        if key in ("q", "tau", "r", "force_est", "state"):
            np.testing.assert_array_equal(v, whole.log[key][:151], err_msg=key)
    metrics = run(sc, tmp_path, progress=False, stop=_StopAfter(150))
    assert metrics["stopped_at_s"] == pytest.approx(t[-1])
    assert "stopped_at_s" in json.loads((tmp_path / "metrics.json").read_text())
    assert len(np.load(tmp_path / "log.npz")["t"]) == 151


def test_ctrl_c_stops_a_run_and_writes_what_it_simulated(tmp_path):
    import os
    import select
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "coexist", "run", "paper", "--out", str(out), "--progress"],
        stderr=subprocess.PIPE,
        stdout=subprocess.PIPE,
        # Ctrl-C's default in the child even where the tests run with SIGINT ignored (a
        # shell's background job, which the run would rightly leave ignored)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    assert proc.stderr is not None
    seen, t0 = b"", time.monotonic()
    # the progress bar shows the loop has begun (Ctrl-C during the set-up quits at once)
    while b"t=  1." not in seen and time.monotonic() - t0 < 120 and proc.poll() is None:
        if select.select([proc.stderr], [], [], 1.0)[0]:
            seen += os.read(proc.stderr.fileno(), 4096)
    assert b"t=  1." in seen, seen[-500:]
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr[-2000:]
    assert b"Traceback" not in stderr and b"stopped (Ctrl-C) at t =" in stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert 1.0 <= metrics["stopped_at_s"] < 80.0
    log = np.load(out / "log.npz")
    assert log["t"][-1] == pytest.approx(metrics["stopped_at_s"])
    assert (out / "fig5.png").stat().st_size > 10_000


def test_a_pusher_parked_in_the_arm_is_refused():
    sc = parse_scenario(
        {
            **BASE,
            "name": "t",
            "duration": 1.0,
            "pushers": [
                {**HAND, "park": [0.0, 0.0, 0.5], "pushes": [_push("link3", 2.5, 2.8, 5.0)]}
            ],
        }
    )
    with pytest.raises(ConfigError, match=r"pushers\[0\].park: .* touches the robot's .*link3"):
        run_scenario(sc, progress=False)


def test_a_task_or_start_posture_out_of_range_or_of_reach_names_the_key():
    with pytest.raises(ConfigError, match=r"task \(hexagon\): speed must be > 0"):
        run_scenario(parse_scenario({**BASE, "task": {"speed": 0.0}}), progress=False)
    bent = {**BASE["robot"], "q0": [0.0, 0.0, 0.0, 5.0, 0.0, 0.0, 0.0]}  # joint 4 beyond 2.09
    with pytest.raises(ConfigError, match=r"robot.q0: joint 4 \(joint4\) = 5.000 rad is outside"):
        run_scenario(parse_scenario({**BASE, "robot": bent}), progress=False)
    far = parse_scenario({**BASE, "task": {"center": [3.0, 0.0, 0.5]}})
    with pytest.raises(ConfigError, match=r"task: the path starts at \[3.0, 0.0, 0.63\] .* reach"):
        run_scenario(far, progress=False)
    # a guess of the wrong length is said as such (it read "the path ... does not reach")
    short = {**BASE["robot"], "q_guess": [0.0, 0.5, 0.0, -1.5, 0.0, 0.9]}
    with pytest.raises(CoexistError, match=r"robot.q_guess must have shape \(7,\)"):
        run_scenario(parse_scenario({**BASE, "robot": short}), progress=False)


def test_the_default_start_guess_fits_a_robot_with_more_joints() -> None:
    # the Panda's URDF as a user gives it: 7 arm joints and 2 finger joints (0-0.04 m)
    from coexist.experiments.runner import make_trajectory, start_posture
    from coexist.robot import load_description
    from coexist.robot.model import RobotModel
    from coexist.robot.panda import example_robot_data_dir

    share = example_robot_data_dir()
    urdf = share / "robots" / "panda_description" / "urdf" / "panda.urdf"
    robot = {"name": str(urdf), "package_dirs": [str(share.parent)]}
    sc = parse_scenario({**BASE, "robot": robot, "task": {"center": [0.5, 0.0, 0.45]}})
    model = RobotModel(load_description(sc.robot.name, package_dirs=sc.robot.package_dirs))
    assert model.n == 9
    q0 = start_posture(sc, model, make_trajectory(sc))
    assert np.all((q0 >= model.q_min) & (q0 <= model.q_max))
    x0 = make_trajectory(sc).position(0.0)
    np.testing.assert_allclose(model.ee_position(q0), x0, atol=1e-4)


def test_an_abort_shoved_into_the_joint_guards_returns_and_resumes():
    # a drawn scenario (examples/random_scenarios.py, Panda, seed 13): after the shove the
    # admittance's clipped motion drove the anchor further away (0.7 -> 1.2 m) and the arm never
    # left abort. Released and stalled for 1 s, the arm now goes back to q_c,d in joint space
    # (ContactController, RETURN_*) and the task resumes; measured: idle at 18.6 s, and since
    # the limiter brakes self-motions in the null space (JointLimiter, projector) at 21.6 s: the
    # run diverged from 3.2 s on and the straight return met the withdrawing hand at 17.6 s
    # (5 N on link 6: detected, safe stop, abort again, yielded, back)
    from pathlib import Path

    from coexist.experiments.metrics import state_changes
    from coexist.sim.scenario import load_scenario

    sc = load_scenario(Path(__file__).with_name("panda_shoved_into_guards.toml"))
    log = run_scenario(sc, progress=False).log
    states = state_changes(log["t"], log["state"])
    aborts = [s["t"] for s in states if s["state"] == "abort"]
    assert aborts and aborts[0] < 8.0, states  # the abort that got stuck before
    # the abort is left for idle once the hands are gone (after 14.5 s)
    back = [s["t"] for s in states if s["state"] == "idle" and s["t"] > 14.5]
    assert back and back[0] < sc.duration - 1.5, states
    t, e = log["t"], np.linalg.norm(log["admittance_error"], axis=1)
    # the error the shove left (0.7 m and more) is undone
    assert e[(t > 12.0) & (t < 13.5)].max() > 0.5
    assert e[(t > back[0] - 0.1) & (t < back[0])].max() < 0.01
    # with the force filter (ControllerConfig.force_filter_hz) the resumed arm's link 6 meets
    # the first hand, parked at (0.08, 0.70, 0.58) m, 0.14-0.18 s after the return (before it,
    # the arm came back 40 ms sooner, passed, and tracked its task within 1 mm): a real contact
    # the camera does not see at first, so a safe stop that holds while the hand rests there,
    # then an abort once a contact point comes (with the force prior: at 24.2 s), as designed
    later = [s for s in states if s["t"] > back[0]]
    for s in later:
        assert s["state"] in ("safe_stop", "abort"), states
        near = (t > s["t"] - 0.1) & (t <= s["t"])
        assert np.linalg.norm(log["force_true"][near], axis=1).max() > 0.5, s  # not a false alarm
    if not later:
        assert log["task_error"][t > back[0] + 0.5].max() < 1e-3
    model = RobotModel(load_description("panda"))
    q = log["q"]
    assert np.all(q >= model.q_min - 1e-3) and np.all(q <= model.q_max + 1e-3)


def test_a_relax_push_near_the_shoulder_keeps_the_panda_on_its_task():
    # a drawn scenario (examples/random_scenarios.py, Panda, seed 26): the light push on link
    # 4 near the elbow turns joints 1 and 3 against each other at up to 1.8 rad/s (the relax
    # term through a nearly singular J_c), and Franka's max_acceleration would not let that
    # self-motion stop in one period; scaling the whole change of the command put the task
    # 6.2 mm off. The limiter now brakes the self-motion in the null space: 0.14 mm measured
    from pathlib import Path

    from coexist.experiments.metrics import compute_metrics
    from coexist.sim.scenario import load_scenario

    sc = load_scenario(Path(__file__).with_name("panda_relax_near_the_shoulder.toml"))
    assert sc.controller.get("max_acceleration") is not None  # Franka's limits
    res = run_scenario(sc, progress=False)
    m = compute_metrics(res.log, res.wall_s, res.contact_ms, res.control_ms)
    assert [s["state"] for s in m["states"]][:3] == ["idle", "relax", "idle"]
    assert m["task.error_m_max_relax"] <= 1e-3  # the bar: 5 mm
    assert m["detection.false_alarms"] == 0


def test_the_normal_prior_waits_for_the_camera_to_see_the_touch():

    from coexist.experiments.runner import camera_saw_touch

    point = np.array([0.3, 0.0, 0.5])
    cands = [point + [0.0, 0.02, 0.0], point + [0.0, 0.0, 0.10]]
    assert camera_saw_touch(point, cands, [0.005, 0.0], 0.03)  # 2 cm from a reached candidate
    assert not camera_saw_touch(point, cands, [0.005, 0.0], 0.015)  # the near one is 2 cm away
    # the camera's nearest obstacle 8 cm off the arm at the near candidate: a hidden touch
    assert not camera_saw_touch(point, cands, [0.08, 0.0], 0.03)
    assert camera_saw_touch(point, cands, [0.08, 0.0], 0.0)  # 0: the prior everywhere
    assert not camera_saw_touch(point, [], [], 0.03)


def test_every_cameras_candidates_count_for_the_prior():
    # two cameras see one touch of link 4: the fused candidate is the second camera's, 4 cm
    # off the refined point, the first camera's (fused into it) 1 cm off: the camera saw it
    from types import SimpleNamespace

    from coexist.experiments.runner import _to_link, camera_saw_touch, seen_candidates
    from coexist.robot import load_robot

    lwr_model = load_robot("lwr4p")
    q = np.array([0.0, 0.5, 0.0, -1.5, 0.0, 0.9, 0.0])
    touch = lwr_model.link_pose(q, "link4")[:3, 3] + [0.0, 0.05, 0.0]
    near, far = touch + [0.01, 0.0, 0.0], touch + [0.0, 0.0, 0.04]
    first = SimpleNamespace(link="link4", position=near, distance=0.0, fused=())
    kept = SimpleNamespace(link="link4", position=far, distance=0.0, fused=(first,))
    fused_local = [[_to_link(lwr_model, q, "link4", near)]]
    positions, distances = seen_candidates(lwr_model, q, [kept], [far], fused_local)
    np.testing.assert_allclose(positions[1], near, atol=1e-12)
    assert distances == [0.0, 0.0]
    assert camera_saw_touch(touch, positions, distances, 0.03)
    assert not camera_saw_touch(touch, [far], [0.0], 0.03)  # the fused candidate alone


def test_prepare_run_makes_what_a_run_starts_from() -> None:
    from coexist.experiments.runner import prepare_run

    sc = _scenario([_push("link3", 2.5, 5.0, 12.0)], 8.0, mass_spread=0.1)
    a, b = prepare_run(sc), prepare_run(sc)
    # the simulated robot's link masses are off the model's; its kinematics are the model's
    model, world = RobotModel(a.description), RobotModel(a.world_description)
    masses = np.array([i.mass for i in model.model.inertias])
    off = np.array([i.mass for i in world.model.inertias])
    assert np.max(np.abs(off / np.maximum(masses, 1e-9) - 1)[masses > 0]) > 0.01
    np.testing.assert_allclose(model.link_pose(a.q0, "link7"), world.link_pose(a.q0, "link7"))
    assert a.identification is None  # identify_s 0
    assert a.residual_std is not None and np.all(a.residual_std > 0)
    assert np.all(a.thresholds > a.residual_std)
    assert [c.name for c in a.cameras] == [c.name for c in a.known_cameras] == ["kinect"]
    np.testing.assert_array_equal(a.cameras[0].pose, a.known_cameras[0].pose)  # no pose error
    # seeded: the same twice
    np.testing.assert_array_equal(a.thresholds, b.thresholds)
    np.testing.assert_array_equal(a.q0, b.q0)
