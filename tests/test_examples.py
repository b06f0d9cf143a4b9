"""The examples run and say what they claim (they are part of the docs)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np

from conftest import real_path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _module(name: str):  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_localize_a_touch_finds_the_hand_on_link_4() -> None:
    c, truth, _ = _module("localize_a_touch").localize_touch()
    assert c is not None and c.link == "link4"
    assert truth and {t.link for t in truth} == {"link4"}
    err = min(np.linalg.norm(c.position - t.position) for t in truth)
    assert err < 0.02  # [m]


def test_detect_contacts_in_a_real_log() -> None:
    logs = real_path("lwr4plus_free_motion")
    out = subprocess.run(
        [
            sys.executable,
            str(EXAMPLES / "detect_contacts_in_a_log.py"),
            str(logs / "m1.npz"),
            str(logs / "m2.npz"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    assert "thresholds [Nm]:" in out.stdout
    assert "m2.npz: 0 contact event(s)" in out.stdout  # contact-free motion: no false alarm


def test_fit_a_camera_pose_recovers_the_true_pose() -> None:
    result, true, rough = _module("fit_a_camera_pose").fit()
    d, a = result.shift_from(true.pose)
    d0, _ = result.shift_from(rough.pose)
    assert d0 > 0.02  # it moved from the rough pose ...
    assert d < 0.003 and np.degrees(a) < 0.1  # ... to the true one [m], [deg]


def test_random_scenarios_are_valid_scenario_files(tmp_path: Path) -> None:
    import tomllib

    from coexist.experiments.run import run
    from coexist.robot import load_description
    from coexist.sim.scenario import load_scenario

    mod = _module("random_scenarios")
    for robot in ("lwr4p", "panda"):
        axes = mod.link_axes(robot)
        links = set(load_description(robot).contact_links)
        assert axes and set(axes) <= links
        for seed in range(3):
            data = mod.draw_scenario(robot, seed)
            path = tmp_path / f"{robot}_{seed}.toml"
            path.write_text(mod.to_toml(data))
            assert tomllib.loads(path.read_text()) == data  # the TOML says what was drawn
            sc = load_scenario(path)  # and is a valid scenario
            assert len(sc.pushers) == 2
            for p, cap in zip(sc.pushers, ((8, 12), (30, 40)), strict=True):
                push = p.pushes[0]
                d = np.array(push.direction)
                assert abs(np.linalg.norm(d) - 1) < 1e-3 and abs(d[2]) < 1e-9  # horizontal
                assert cap[0] <= push.max_force <= cap[1]
                centre, axis, half = axes[push.link]
                off = np.array(push.point) - centre  # on the link's long axis, inside it
                assert abs(off @ axis) <= 0.6 * half + 1e-3
                assert np.linalg.norm(off - (off @ axis) * axis) < 1e-3
            eye = np.array(sc.cameras[0].eye) - np.array(sc.cameras[0].target)
            assert 2.0 - 1e-3 <= np.hypot(eye[0], eye[1]) <= 2.6 + 1e-3
        boxed = mod.draw_scenario(robot, 0, box=True)  # the strong push with the paper's box
        path = tmp_path / f"{robot}_box.toml"
        path.write_text(mod.to_toml(boxed))
        shapes = [p.shape for p in load_scenario(path).pushers]
        assert shapes == ["capsule", "box"]
        # a model mismatch and the identification change nothing of the draw
        mm = mod.draw_scenario(robot, 1, mass_spread=0.05, identify_s=20.0, inertia_uncertainty=0.1)
        path = tmp_path / f"{robot}_mm.toml"
        path.write_text(mod.to_toml(mm))
        sc_mm = load_scenario(path)
        assert sc_mm.mass_spread == 0.05 and sc_mm.observer.identify_s == 20.0
        assert sc_mm.observer.inertia_uncertainty == 0.1
        plain = load_scenario(tmp_path / f"{robot}_1.toml")
        assert sc_mm.pushers == plain.pushers and sc_mm.cameras == plain.cameras
    # the strong push's time over f_abort counts its window only (from its start until half
    # a second after it lets go), and 25 N exactly is not over
    t = np.arange(0.0, 16.0, 0.005)
    f = np.zeros((t.size, 3))
    for a, b, x in ((3.0, 3.5, 40.0), (11.0, 11.2, 30.0), (12.0, 12.5, 25.0), (14.0, 14.3, 40.0)):
        f[(t >= a - 1e-9) & (t < b - 1e-9), 0] = x
    over = mod.strong_push_over_f_abort_s({"t": t, "force_true": f}, 25.0)
    assert abs(over - 0.2) < 1e-9
    # one runs (shortened: the light push's approach and touch)
    m = run(tmp_path / "lwr4p_0.toml", tmp_path / "out", duration=4.0, progress=False)
    assert m["detection.true_events"] >= 1 and m["detection.false_alarms"] == 0
    assert mod.expected_states(m)[0]  # relax during the light push


def test_press_trials_prints_both_localisations() -> None:
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / "press_trials.py"), "--obstacle", "hand", "--n", "3"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    assert "3 presses of a hand" in out.stdout
    lines = [ln for ln in out.stdout.splitlines() if "median" in ln]
    assert len(lines) == 2 and "camera alone" in lines[0] and "with the residual" in lines[1]
