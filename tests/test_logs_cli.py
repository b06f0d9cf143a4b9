"""Log loading, check-model and bench through the CLI, on real logs where available."""

from __future__ import annotations

import json

import numpy as np
import pytest

from coexist.cli import main
from coexist.errors import LogError
from coexist.logs import load_joint_log
from conftest import real_path

LWR_BAR = [1.6, 4.6, 1.7, 2.9, 1.2, 0.9, 0.35]
PANDA_BAR = [1.0, 1.6, 1.0, 1.0, 0.25, 0.25, 0.12]


@pytest.mark.parametrize("name", ["m1", "m3"])
def test_check_model_lwr4p_on_real_logs(tmp_path, name):
    log = real_path("lwr4plus_free_motion", f"{name}.npz")
    out = tmp_path / "r.json"
    assert main(["check-model", str(log), "--robot", "lwr4p", "--json", str(out)]) == 0
    rms = json.loads(out.read_text())["rms_nm"]
    assert len(rms) == 7
    assert np.all(np.array(rms) <= LWR_BAR), rms


def test_check_model_panda_on_real_log(tmp_path):
    log = real_path("panda_free_motion", "panda_excitation.npz")
    out = tmp_path / "r.json"
    assert main(["check-model", str(log), "--robot", "panda", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["friction"] is True and res["ddq_derived"] is True
    assert np.all(np.array(res["rms_nm"]) <= PANDA_BAR), res["rms_nm"]
    # the friction model matters: without it the wrist joints are clearly worse
    out2 = tmp_path / "nf.json"
    main(["check-model", str(log), "--robot", "panda", "--no-friction", "--json", str(out2)])
    nf = json.loads(out2.read_text())["rms_nm"]
    assert nf[6] > 2 * res["rms_nm"][6]


def test_a_real_log_given_to_the_other_robot_is_refused(capsys):
    # both arms have 7 joints: only their joint ranges tell the logs apart (the LWR4+'s joint
    # 6 swings to -1.8 rad, below the Panda's -0.02; the Panda's joint 6 beyond the LWR4+'s)
    lwr = real_path("lwr4plus_free_motion", "m1.npz")
    panda = real_path("panda_free_motion", "panda_excitation.npz")
    for log, robot in ((lwr, "panda"), (panda, "lwr4p")):
        assert main(["check-model", str(log), "--robot", robot]) == 2
        assert f"beyond {robot}'s limits" in capsys.readouterr().err


def _sim_log(tmp_path, robot_name="lwr4p", n=400):
    """A log made from the model itself: exact torques, so check-model must give ~0."""
    from coexist.robot import load_robot

    robot = load_robot(robot_name)
    t = np.arange(n) * 0.005
    w = np.linspace(0.5, 1.2, robot.n)
    q = 0.3 * np.sin(np.outer(t, w))
    dq = 0.3 * w * np.cos(np.outer(t, w))
    ddq = -0.3 * w**2 * np.sin(np.outer(t, w))
    tau = np.array([robot.inverse_dynamics(a, b, c) for a, b, c in zip(q, dq, ddq, strict=True)])
    return t, q, dq, ddq, tau


def test_csv_log_with_mapped_keys_and_derived_accelerations(tmp_path):
    t, q, dq, ddq, tau = _sim_log(tmp_path)
    cols = ["time"] + [f"pos_{j}" for j in range(7)] + [f"vel_{j}" for j in range(7)]
    cols += [f"tau_{j}" for j in range(7)]
    path = tmp_path / "log.csv"
    np.savetxt(
        path, np.column_stack([t, q, dq, tau]), delimiter=",", header=",".join(cols), comments=""
    )
    log = load_joint_log(path, keys={"q": "pos", "dq": "vel"})
    assert log.ddq_derived
    np.testing.assert_allclose(log.q, q)
    inner = slice(30, -30)  # Savitzky-Golay is exact for polynomials, near-exact for sines
    np.testing.assert_allclose(log.ddq[inner], ddq[inner], atol=2e-3)
    out = tmp_path / "r.json"
    assert (
        main(
            [
                "check-model",
                str(path),
                "--robot",
                "lwr4p",
                "--key",
                "q=pos",
                "--key",
                "dq=vel",
                "--json",
                str(out),
            ]
        )
        == 0
    )
    assert max(json.loads(out.read_text())["rms_nm"]) < 0.05


def test_npz_log_exact_model_gives_zero_error(tmp_path):
    t, q, dq, ddq, tau = _sim_log(tmp_path)
    path = tmp_path / "log.npz"
    np.savez(path, t=t, q=q, dq=dq, ddq=ddq, tau=tau)
    out = tmp_path / "r.json"
    assert main(["check-model", str(path), "--robot", "lwr4p", "--json", str(out)]) == 0
    assert max(json.loads(out.read_text())["rms_nm"]) < 1e-9


def test_bad_logs_raise_clear_errors(tmp_path, capsys):
    with pytest.raises(LogError, match="does not exist"):
        load_joint_log(tmp_path / "nope.npz")
    (tmp_path / "dir.npz").mkdir()  # a folder where the log was meant
    with pytest.raises(LogError, match="dir.npz is a folder, not a file"):
        load_joint_log(tmp_path / "dir.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(LogError, match="cannot read as .npz"):
        load_joint_log(bad)
    np.savez(tmp_path / "nokey.npz", t=np.arange(5.0), q=np.zeros((5, 7)))
    with pytest.raises(LogError, match=r"no dq, tau signal; the log has keys \['q', 't'\]"):
        load_joint_log(tmp_path / "nokey.npz")
    np.savez(
        tmp_path / "shape.npz",
        t=np.arange(5.0),
        q=np.zeros((4, 7)),
        dq=np.zeros((5, 7)),
        tau=np.zeros((5, 7)),
    )
    with pytest.raises(LogError, match=r"q has shape \(4, 7\)"):
        load_joint_log(tmp_path / "shape.npz")
    nan = np.zeros((5, 7))
    nan[2, 3] = np.nan
    np.savez(
        tmp_path / "nan.npz", t=np.arange(5.0), q=nan, dq=np.zeros((5, 7)), tau=np.zeros((5, 7))
    )
    with pytest.raises(LogError, match="non-finite"):
        load_joint_log(tmp_path / "nan.npz")
    (tmp_path / "x.txt").write_text("1,2")
    with pytest.raises(LogError, match="unknown log format"):
        load_joint_log(tmp_path / "x.txt")
    # the CLI turns them into a message and exit code 2, no traceback
    assert main(["check-model", str(tmp_path / "nokey.npz"), "--robot", "lwr4p"]) == 2
    assert "error: " in capsys.readouterr().err
    # wrong joint count for the robot
    np.savez(
        tmp_path / "six.npz",
        t=np.arange(50.0) * 0.01,
        q=np.zeros((50, 6)),
        dq=np.zeros((50, 6)),
        tau=np.zeros((50, 6)),
    )
    with pytest.raises(LogError, match="6 joints, the robot has 7"):
        load_joint_log(tmp_path / "six.npz", n_joints=7)


def test_bench_writes_figures_with_machine(tmp_path, capsys):
    out = tmp_path / "b.json"
    assert main(["bench", "model", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    fig = res["model.dynamics_us"]
    assert fig["min"] <= fig["median"] <= fig["max"] and fig["unit"] == "us"
    assert fig["machine"] == res["machine"]["cpu"] and res["machine"]["cores"] >= 1
    assert "speedup_vs_reference" in fig
    assert "model.dynamics_us" in capsys.readouterr().out
    # a prefix that names nothing: exit code 2 and the groups there are
    assert main(["bench", "nosuch"]) == 2
    err = capsys.readouterr().err
    assert "no benchmark matches ['nosuch']" in err and "contact, control, model" in err


def test_a_log_of_another_robot_or_in_degrees_and_bad_sample_ranges_are_refused(tmp_path, capsys):
    from coexist.observer import calibrate
    from coexist.robot import load_robot

    robot = load_robot("lwr4p")
    t = np.arange(200) * 0.005
    q = 0.5 * np.sin(t[:, None] + np.arange(7))  # within every joint's limits [rad]
    path = tmp_path / "deg.npz"
    np.savez(path, t=t, q=np.degrees(q), dq=np.zeros((200, 7)), tau=np.zeros((200, 7)))
    log = load_joint_log(tmp_path / "deg.npz")
    with pytest.raises(LogError, match=r"beyond lwr4p's limits .* or in degrees\?"):
        log.check_joint_range(robot.q_min, robot.q_max, robot.name)
    np.savez(path, t=t, q=q, dq=np.zeros((200, 7)), tau=np.zeros((200, 7)))
    with pytest.raises(LogError, match="or in degrees"):  # the library refuses it too
        calibrate(robot, log)
    load_joint_log(path).check_for(robot)  # in radians: no error
    with pytest.raises(LogError, match=r"need 0 <= START, STOP <= 200"):
        load_joint_log(path).slice(5, 6)
    for samples, message in (
        ("5:3", "STOP - START >= 2"),
        ("a:b", "takes START:STOP"),
        ("7", "takes START:STOP"),
        ("0:999", "STOP <= 200"),
    ):
        assert main(["calibrate", str(path), "--robot", "lwr4p", "--samples", samples]) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err, (samples, err)
    th = tmp_path / "th.json"
    assert (
        main(["calibrate", str(path), "--robot", "lwr4p", "--samples", "0:100", "--json", str(th)])
        == 0
    )
    for bad in (["--margin", "-1"], ["--floor", "-0.5"]):  # thresholds <= 0: every sample
        assert main(["calibrate", str(path), "--robot", "lwr4p", *bad]) == 2
        assert "margin > 0 and floor >= 0" in capsys.readouterr().err
    # another arm's thresholds (and torque offsets) are refused, not used
    assert main(["detect", str(path), "--robot", "panda", "--thresholds", str(th)]) == 2
    assert "calibrated for robot 'lwr4p', not 'panda'" in capsys.readouterr().err
    assert main(["detect", str(path), "--robot", "lwr4p", "--thresholds", str(th)]) == 0


def test_output_paths_that_cannot_be_written_are_said_before_the_work(tmp_path, capsys):
    # a folder where a file is asked for, a file in the way of the folder: exit code 2 and a
    # message before the benchmarks (or a run, a demo) spend their time, no traceback
    blocker = tmp_path / "a_file"
    blocker.write_text("kept")
    cases = [
        (["bench", "model", "--json", str(tmp_path)], "is an existing folder"),
        (["bench", "model", "--json", str(blocker / "b.json")], "is an existing file"),
        (["demo", "--out", str(blocker)], "is an existing file"),
        (["demo", "--out", str(tmp_path / "d"), "--duration", "nan"], "finite time > 0"),
        (["run", "paper", "--out", str(blocker), "--duration", "0.1"], "is an existing file"),
        (["run", "paper", "--out", str(tmp_path / "r"), "--seed", "-1"], "integer >= 0"),
        (["run", "paper", "--out", str(tmp_path / "r"), "--duration", "0"], "finite time > 0"),
    ]
    for argv, message in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err, (argv, err)
    assert blocker.read_text() == "kept"
    assert not (tmp_path / "d").exists() and not (tmp_path / "r").exists()


def test_module_entry_point_runs():
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "coexist", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "check-model" in r.stdout


def test_identify_then_check_calibrate_and_detect_with_the_fit(tmp_path, capsys):
    # fitted on m1, the LWR4+'s model predicts m3 (faster, not seen by the fit) to 0.2-0.7 Nm
    # RMS against 0.3-2.6 Nm (measured: [1.10 2.07 0.30 2.62 0.87 0.77 0.29] ->
    # [0.71 0.41 0.29 0.38 0.29 0.32 0.23] Nm), and thresholds calibrated on m1 with it at
    # margin 2 are [1.48 1.36 1.50 1.95 2.18 1.16 0.86] Nm against [2.53 4.48 1.53 5.55 3.93
    # 1.40 0.80] without it at the default 1.5, with no event in m2 or m3 either way (at 1.5
    # with the fit: 7 events in m3, its residual 1.01-1.19 times the thresholds of joints 1-2)
    m1, m2, m3 = (str(real_path("lwr4plus_free_motion", f"{k}.npz")) for k in ("m1", "m2", "m3"))
    fit, th, th_fit = tmp_path / "fit.json", tmp_path / "th.json", tmp_path / "th_fit.json"
    assert main(["identify", m1, "--robot", "lwr4p", "--json", str(fit)]) == 0
    assert "RMS fit" in capsys.readouterr().out

    def rms(*extra):
        out = tmp_path / "rms.json"
        assert main(["check-model", m3, "--robot", "lwr4p", "--json", str(out), *extra]) == 0
        return np.array(json.loads(out.read_text())["rms_nm"])

    before, after = rms(), rms("--identified", str(fit))
    assert after[1] < 0.3 * before[1] and after[3] < 0.3 * before[3], (before, after)
    assert np.all(after <= before + 0.02), (before, after)
    base = ["--robot", "lwr4p", "--json"]
    assert main(["calibrate", m1, *base, str(th)]) == 0
    assert (
        main(["calibrate", m1, *base, str(th_fit), "--identified", str(fit), "--margin", "2"]) == 0
    )
    r_low = np.array(json.loads(th.read_text())["r_low_nm"])
    r_fit = np.array(json.loads(th_fit.read_text())["r_low_nm"])
    assert r_fit[1] < 0.4 * r_low[1] and r_fit[3] < 0.4 * r_low[3], (r_low, r_fit)
    for log in (m2, m3):
        ev = tmp_path / "ev.json"
        args = [
            "detect",
            log,
            *base,
            str(ev),
            "--thresholds",
            str(th_fit),
            "--identified",
            str(fit),
        ]
        assert main(args) == 0
        assert json.loads(ev.read_text())["count"] == 0, log
    # a fit of another robot, or no such file, is refused with the command to make one
    from coexist.errors import ConfigError
    from coexist.robot import Identification, load_robot

    with pytest.raises(ConfigError, match="identified for robot 'lwr4p', not 'panda'"):
        Identification.load(fit, load_robot("panda"))
    capsys.readouterr()
    assert main(["calibrate", m1, "--robot", "lwr4p", "--identified", str(tmp_path / "no")]) == 2
    assert "coexist identify" in capsys.readouterr().err


def test_detect_with_an_inertia_uncertainty_on_the_real_lwr4p(tmp_path, capsys):
    # thresholds at the default margin 1.5 with the fit (calibrated on m1) give 7 false events
    # in the faster m3; the bound of an inertia error raises the onset thresholds only where
    # the arm accelerates, and m3's excess comes with its speed (friction and Coriolis terms,
    # left to the calibration): measured 7, 7, 6, 5 events at eps 0, 0.05, 0.1, 0.2, and none
    # in m2 at any of them
    m1, m3 = (str(real_path("lwr4plus_free_motion", f"{k}.npz")) for k in ("m1", "m3"))
    fit, th = tmp_path / "fit.json", tmp_path / "th.json"
    assert main(["identify", m1, "--robot", "lwr4p", "--json", str(fit)]) == 0
    base = ["--robot", "lwr4p", "--identified", str(fit)]
    assert main(["calibrate", m1, *base, "--json", str(th)]) == 0
    counts = []
    for eps in ("0", "0.2"):
        ev = tmp_path / f"ev{eps}.json"
        argv = ["detect", m3, *base, "--thresholds", str(th), "--json", str(ev)]
        assert main([*argv, "--inertia-uncertainty", eps]) == 0
        out = json.loads(ev.read_text())
        assert out["inertia_uncertainty"] == float(eps)
        counts.append(out["count"])
    assert counts[0] == 7 and 0 < counts[1] < counts[0], counts
    capsys.readouterr()
    bad = ["detect", m3, *base, "--thresholds", str(th), "--inertia-uncertainty", "1.5"]
    assert main(bad) == 2
    err = capsys.readouterr().err
    assert "inertia uncertainty must be a relative size in [0, 1)" in err and "Traceback" not in err
