"""Thresholds calibrated on real contact-free logs give no false detection on other logs."""

from __future__ import annotations

import json

from coexist.cli import main
from conftest import real_path


def _calibrate_then_detect(tmp_path, cal_log, det_log, robot, cal_samples=None, det_samples=None):
    th = tmp_path / "th.json"
    args = ["calibrate", str(cal_log), "--robot", robot, "--json", str(th)]
    assert main(args + (["--samples", cal_samples] if cal_samples else [])) == 0
    out = tmp_path / "ev.json"
    args = ["detect", str(det_log), "--robot", robot, "--thresholds", str(th), "--json", str(out)]
    assert main(args + (["--samples", det_samples] if det_samples else [])) == 0
    return json.loads(th.read_text()), json.loads(out.read_text())


def test_lwr4p_m1_thresholds_quiet_on_m2_and_m3(tmp_path):
    m1 = real_path("lwr4plus_free_motion", "m1.npz")
    for name in ("m2", "m3"):
        th, ev = _calibrate_then_detect(
            tmp_path, m1, real_path("lwr4plus_free_motion", f"{name}.npz"), "lwr4p"
        )
        assert ev["count"] == 0 and ev["events"] == [], ev
    assert len(th["r_low_nm"]) == 7 and min(th["r_low_nm"]) > 0


def test_panda_first_half_thresholds_quiet_on_second_half(tmp_path):
    log = real_path("panda_free_motion", "panda_excitation.npz")
    th, ev = _calibrate_then_detect(tmp_path, log, log, "panda", ":10272", "10272:")
    assert ev["count"] == 0, ev


def test_detect_finds_an_injected_contact(tmp_path):
    # The same real log with a synthetic 8 Nm external torque on joint 4 for 1 s: detected once.
    import numpy as np

    src = real_path("lwr4plus_free_motion", "m2.npz")
    data = dict(np.load(src))
    t = data["times"] - data["times"][0]
    bump = (t > 10.0) & (t < 11.0)
    data["torques"] = data["torques"].copy()
    data["torques"][bump, 3] -= 8.0
    path = tmp_path / "m2_bump.npz"
    np.savez(path, **data)
    _, ev = _calibrate_then_detect(
        tmp_path, real_path("lwr4plus_free_motion", "m1.npz"), path, "lwr4p"
    )
    assert ev["count"] == 1
    assert 10.0 <= ev["events"][0]["start"] <= 10.03
    assert 11.0 <= ev["events"][0]["end"] <= 11.2
