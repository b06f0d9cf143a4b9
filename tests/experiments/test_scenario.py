"""Scenario files: the built-ins load, and every mistake names its key."""

from __future__ import annotations

import numpy as np
import pytest

from coexist.errors import ConfigError
from coexist.sim.scenario import builtin_scenarios, load_scenario, parse_scenario


def test_builtin_paper_2cams_is_paper_with_a_second_camera():
    assert "paper_2cams" in builtin_scenarios()
    one, two = load_scenario("paper"), load_scenario("paper_2cams")
    assert [c.name for c in two.cameras] == ["kinect", "kinect2"]
    assert two.cameras[0] == one.cameras[0]
    assert two.pushers == one.pushers and two.task == one.task and two.robot == one.robot
    assert two.duration == one.duration and two.seed == one.seed


def test_builtin_paper_scenario_has_the_papers_events():
    assert "paper" in builtin_scenarios()
    sc = load_scenario("paper")
    assert sc.robot.name == "lwr4p" and sc.duration >= 80
    pushes = [(p.name, push.link, push.contact) for p in sc.pushers for push in p.pushes]
    assert [link for _, link, _ in pushes] == ["link3", "link6", "link3", "link5", "link3"]
    assert [round(c) for _, _, c in pushes] == [3, 13, 26, 46, 73]
    assert sc.task.type == "hexagon" and sc.task.center[0] == pytest.approx(-0.55)
    assert sc.task.speed == pytest.approx(0.2)


PUSH = {"link": "link3", "start": 0.5, "contact": 1.0, "release": 2.0}


@pytest.mark.parametrize(
    "data, message",
    [
        ({"durration": 3}, r"^durration: unknown key; valid keys here: name, description"),
        ({"task": {"type": "circle"}}, r"task.type: 'circle' unknown; choose from"),
        ({"task": {"speed": "fast"}}, r"task.speed: expected a number, got 'fast'"),
        ({"robot": {"q0": [0, 1]}, "duration": -1}, r"duration: must be a finite time > 0"),
        ({"duration": float("inf")}, r"^duration: must be a finite number, got inf"),
        ({"seed": -1}, r"seed: must be an integer >= 0, got -1"),
        ({"seed": 1.5}, r"seed: expected an integer, got 1.5"),
        (
            {"pushers": [{"name": "h", "pushes": [{"lnk": "link3"}]}]},
            r"pushers\[0\].pushes\[0\].lnk: unknown key",
        ),
        (
            {
                "pushers": [
                    {
                        "name": "h",
                        "pushes": [{"link": "link3", "start": 2, "contact": 1, "release": 3}],
                    }
                ]
            },
            r"pushers\[0\].pushes\[0\]: need start < contact <= release < end",
        ),
        ({"pushers": [{"name": "h", "shape": "cone"}]}, r"pushers\[0\].shape: 'cone' unknown"),
        (
            {"pushers": [{"name": "h", "shape": "box", "size": [0.1]}]},
            r"pushers\[0\].size: a box needs 3 positive values",
        ),
        ({"pushers": [{"pushes": []}]}, r"pushers\[0\]: missing required key\(s\) name"),
        ({"controller": {"k_x": 1.0}}, r"controller.k_x: unknown key; valid keys: "),
        ({"cameras": [{"name": "a"}, {"name": "a"}]}, r"cameras: names must be unique"),
        ({"cameras": [{"preset": "realsense"}]}, r"cameras\[0\].preset: 'realsense' unknown"),
        (
            {"cameras": [{"pose_error": [0.0, 0.01, 0.0]}]},
            r"cameras\[0\].pose_error: expected 6 values, got 3",
        ),
        (
            {"cameras": [{"pose_error": [0.0, float("nan"), 0.0, 0.0, 0.0, 0.0]}]},
            r"cameras\[0\].pose_error\[1\]: must be a finite number, got nan",
        ),
        ({"cameras": [{"fit_views": 0}]}, r"cameras\[0\].fit_views: must be >= 1"),
        (
            {"cameras": [{"eye": [1, 0, 1], "target": [1, 0, 1]}]},
            r"cameras\[0\] \(eye, target, up\): look_at: eye and target are the same point",
        ),
        (
            {"cameras": [{"eye": [0, 0, 3], "target": [0, 0, 0]}]},
            r"cameras\[0\] \(eye, target, up\): .* parallel to up",
        ),
        ({"cameras": [{"pose": [[1, 0, 0], [0, 1, 0]]}]}, r"cameras\[0\].pose: expected 4 rows"),
        (
            {"cameras": [{"pose": [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}]},
            r"cameras\[0\].pose is not a rigid transform",
        ),
        ({"cameras": [{"fit_pose": "yes"}]}, r"cameras\[0\].fit_pose: expected true or false"),
        (
            {"localization": {"refine_residual_std": -0.1}},
            r"localization.refine_residual_std: must be > 0 \[Nm\]",
        ),
        (
            {"localization": {"refine_residual_std": [0.1, 0.0]}},
            r"localization.refine_residual_std: must be > 0",
        ),
        (
            {"localization": {"refine_residual_scale": 0}},
            r"localization.refine_residual_scale: must be > 0",
        ),
        ({"localization": {"cell": -0.01}}, r"localization.cell: must be >= 0 \[m\]"),
        (
            {"localization": {"when": "sometimes"}},
            r"localization.when: 'sometimes' unknown; choose from \('contact', 'always'\)",
        ),
        (
            {"localization": {"refine_min_push_cos": 1.5}},
            r"localization.refine_min_push_cos: must be a cosine in \[-1, 1\]",
        ),
        (
            {"localization": {"refine_push_std": -0.1}},
            r"localization.refine_push_std: must be an angle >= 0",
        ),
        ({"localization": {"refine_spacing": 0}}, r"localization.refine_spacing: must be > 0"),
        (
            {"localization": {"refine_track_std": -0.01}},
            r"localization.refine_track_std: must be a finite length >= 0",
        ),
        (
            {"localization": {"refine_switch_cost": -1}},
            r"localization.refine_switch_cost: must be a finite number >= 0",
        ),
        (
            {"localization": {"refine_other_link_cost": -1}},
            r"localization.refine_other_link_cost: must be a finite number >= 0",
        ),
        (
            {"localization": {"refine_relink_margin": -0.5}},
            r"localization.refine_relink_margin: must be a number >= 0, or -1 \(off\)",
        ),
        (
            {"localization": {"refine_camera_std": float("nan")}},
            r"localization.refine_camera_std: must be a finite number, got nan",
        ),
        ({"localization": {"cell": 0.1}}, r"localization.cell: .* small against the padding"),
        (
            {"pushers": [{"name": "h", "friction": -0.5}]},
            r"pushers\[0\].friction: must be a finite coefficient >= 0",
        ),
        (
            {"pushers": [{"name": "h", "stiffness": -400.0}]},
            r"pushers\[0\].stiffness: must be > 0 \[N/m\], got -400.0",
        ),
        ({"pushers": [{"name": "h", "axis": [0, 0, 0]}]}, r"pushers\[0\].axis: must be a non-zero"),
        (
            {"pushers": [{"name": "h", "pushes": [{**PUSH, "max_force": -5.0}]}]},
            r"pushers\[0\].pushes\[0\].max_force: must be > 0 \[N\], got -5.0",
        ),
        (
            {"pushers": [{"name": "h", "pushes": [{**PUSH, "depth": float("nan")}]}]},
            r"pushers\[0\].pushes\[0\].depth: must be a finite number, got nan",
        ),
        ({"observer": {"gain": -5.0}}, r"observer.gain: must be a gain > 0 \[1/s\], got -5.0"),
        ({"cameras": [{"width": 0, "height": 0}]}, r"cameras\[0\]: width and height must be > 0"),
        ({"localization": {"rho": -1.0}}, r"localization.rho: must be > 0 \[m\], got -1.0"),
        ({"localization": {"padding": -0.01}}, r"localization.padding: must be >= 0 \[m\]"),
        ({"localization": {"tie_padding": -0.01}}, r"localization.tie_padding: must be >= 0"),
        ({"localization": {"tie_break": 1}}, r"localization.tie_break: expected true or false"),
        (
            {"localization": {"backend": "gpu"}},
            r"localization.backend: 'gpu' unknown; choose from auto, numpy, numba, cuda",
        ),
        ({"observer": {"calibration_s": 0.0}}, r"observer.calibration_s: must be >= 1 \[s\]"),
        ({"noise": {"tau_std": -1.0}}, r"noise.tau_std: must be a standard deviation >= 0"),
        (
            {"observer": {"force_prior": "cone"}},
            r"observer.force_prior: 'cone' unknown; choose from none, normal",
        ),
        ({"observer": {"force_prior_gap": -0.01}}, r"observer.force_prior_gap: must be a finite"),
        ({"observer": {"identify_s": 1.0}}, r"observer.identify_s: must be 0 \(off\) or"),
        ({"observer": {"identify_s": -2.0}}, r"observer.identify_s: must be 0 \(off\) or a finite"),
        ({"observer": {"identify_amplitude": 2.0}}, r"observer.identify_amplitude: must be in"),
        ({"observer": {"identify_prior": 0.0}}, r"observer.identify_prior: must be a relative"),
        ({"observer": {"inertia_uncertainty": 1.0}}, r"observer.inertia_uncertainty: must be"),
        ({"observer": {"inertia_uncertainty": -0.1}}, r"observer.inertia_uncertainty: must be"),
    ],
)
def test_bad_scenarios_name_the_key(data, message):
    with pytest.raises(ConfigError, match=message):
        parse_scenario(data)


def test_missing_or_broken_files(tmp_path):
    with pytest.raises(ConfigError, match="neither a built-in .*paper.* nor an existing TOML"):
        load_scenario(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_scenario(bad)


def test_unknown_link_in_a_push_is_reported_with_the_valid_links():
    from coexist.experiments.runner import make_pushers
    from coexist.robot import load_robot

    sc = parse_scenario(
        {
            "pushers": [
                {
                    "name": "h",
                    "pushes": [{"link": "link9", "start": 0.1, "contact": 1, "release": 2}],
                }
            ]
        }
    )
    with pytest.raises(
        ConfigError,
        match=r"pushers\[0\].pushes\[0\].link: unknown link "
        r"'link9'; available links: base, link1",
    ):
        make_pushers(sc, load_robot("lwr4p"))


def test_refiner_residual_noise_comes_from_the_calibration_run():
    import numpy as np

    from coexist.experiments.runner import (
        DEFAULT_RESIDUAL_STD_NM,
        RESIDUAL_STD_FLOOR_NM,
        refiner_residual_std,
    )

    std = np.array([0.05, 0.08, 0.035, 0.03, 0.018, 0.018, 0.016])  # [Nm]
    sc = parse_scenario({})
    rms = np.sqrt(np.mean(std**2))
    assert refiner_residual_std(sc, std) == pytest.approx(
        sc.localization.refine_residual_scale * rms
    )
    assert refiner_residual_std(sc, None) == DEFAULT_RESIDUAL_STD_NM  # thresholds given
    given = parse_scenario({"localization": {"refine_residual_std": 0.3}})
    assert refiner_residual_std(given, std) == pytest.approx(0.3)
    per_joint = parse_scenario({"localization": {"refine_residual_std": list(std)}})
    np.testing.assert_allclose(refiner_residual_std(per_joint, None), std)
    # noise-free sensors: the floor, not the calibration's near-zero spread
    assert refiner_residual_std(sc, np.full(7, 1e-4)) == RESIDUAL_STD_FLOOR_NM


def test_the_refiners_relink_margin_from_toml(tmp_path):
    import math

    from coexist.experiments.runner import make_refiner
    from coexist.robot import load_robot

    model = load_robot("lwr4p")
    assert make_refiner(parse_scenario({}), model).relink_margin == 4.0
    path = tmp_path / "s.toml"
    path.write_text("[localization]\nrefine_relink_margin = -1\n")  # off
    assert math.isinf(make_refiner(load_scenario(path), model).relink_margin)


def test_a_calibration_error_is_applied_and_the_fit_removes_it():
    import numpy as np

    from coexist.experiments.runner import (
        believed_cameras,
        make_cameras,
        make_trajectory,
        start_posture,
    )
    from coexist.robot import RobotModel, load_description

    error = [0.0, 0.015, 0.0, 0.02, 0.0, 0.0]  # 0.86 degrees and 2 cm
    cams = [{"name": "kinect", "eye": [2.2, 0.0, 1.6], "target": [-0.3, 0.0, 0.45]}]
    sc = parse_scenario({"cameras": [{**cams[0], "pose_error": error}]})
    desc = load_description(sc.robot.name)
    q0 = start_posture(sc, RobotModel(desc), make_trajectory(sc))
    true = make_cameras(sc)
    known, info = believed_cameras(sc, true, desc, desc, q0)
    assert info[0]["fitted"] is False
    assert info[0]["error_m"] == pytest.approx(0.02) and info[0]["error_rad"] == pytest.approx(
        0.015
    )
    assert not np.allclose(known[0].pose, true[0].pose, atol=1e-3)
    fitted = parse_scenario({"cameras": [{**cams[0], "pose_error": error, "fit_pose": True}]})
    known, info = believed_cameras(fitted, true, desc, desc, q0)
    # measured here: 0.9 mm and 0.02 degrees from the 8 noisy views (4 views: 3.3 mm, 0.08)
    assert info[0]["initial_error_m"] == pytest.approx(0.02)
    assert info[0]["error_m"] < 0.002 and np.degrees(info[0]["error_rad"]) < 0.05
    assert known[0].name == "kinect" and known[0].intrinsics == true[0].intrinsics


def test_a_camera_pose_given_as_a_matrix():
    import numpy as np

    from coexist.depth.camera import look_at
    from coexist.experiments.runner import make_cameras

    T = look_at([1.5, 1.0, 1.2], [0.0, 0.0, 0.5])
    sc = parse_scenario({"cameras": [{"name": "c", "pose": T.tolist()}]})
    np.testing.assert_array_equal(make_cameras(sc)[0].pose, T)
    by_eye = parse_scenario(
        {"cameras": [{"name": "c", "eye": [1.5, 1.0, 1.2], "target": [0, 0, 0.5]}]}
    )
    np.testing.assert_allclose(make_cameras(by_eye)[0].pose, T)


def test_overrides_are_validated_before_anything_runs(tmp_path):
    from coexist.errors import InputError
    from coexist.experiments.run import run
    from coexist.experiments.runner import run_scenario

    sc = load_scenario("paper")
    assert sc.with_(seed=3).seed == 3
    with pytest.raises(ConfigError, match=r"seed: must be an integer >= 0, got -1"):
        sc.with_(seed=-1)
    with pytest.raises(ConfigError, match=r"duration: must be a finite time > 0 \[s\], got 0"):
        run_scenario(sc, duration=0.0)
    # an output folder that cannot be made is said before the simulation, not after it
    blocker = tmp_path / "a_file"
    blocker.write_text("kept")
    for out in (blocker, blocker / "sub"):
        with pytest.raises(InputError, match="output folder"):
            run(sc, out, duration=0.1)
    assert blocker.read_text() == "kept"


def test_a_camera_straight_above_its_target_takes_an_up():
    from coexist.experiments.runner import make_cameras

    sc = parse_scenario({"cameras": [{"eye": [0, 0, 3], "target": [0, 0, 0], "up": [1, 0, 0]}]})
    (cam,) = make_cameras(sc)
    np.testing.assert_allclose(cam.pose[:3, 2], [0, 0, -1], atol=1e-12)  # looking down
    assert cam.pose[:3, 1] @ [1, 0, 0] < 0  # the image's top towards +x
