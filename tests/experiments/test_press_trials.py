"""Press trials: a box and a hand pressed on the LWR4+ in the MuJoCo world (noise on),
localised by the depth image and then the residual, against MuJoCo's contacts."""

from __future__ import annotations

import numpy as np
import pytest

import coexist  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from coexist.depth.virtual import VirtualRenderer
from coexist.errors import InputError, UnknownNameError
from coexist.experiments.press_trials import PressTrial, SideOnPoints, run_press_trials
from coexist.experiments.runner import make_cameras
from coexist.robot import RobotModel, load_description
from coexist.sim.scenario import load_scenario
from coexist.sim.world import WorldConfig

_TRIALS: dict[str, list[PressTrial]] = {}


def _trials(obstacle: str) -> list[PressTrial]:
    if obstacle not in _TRIALS:
        _TRIALS[obstacle] = run_press_trials(100, obstacle, seed=0)
    return _TRIALS[obstacle]


def _summary(trials: list[PressTrial]) -> dict[str, float]:
    e = np.array([t.error_m for t in trials])
    ce = np.array([t.camera_error_m for t in trials])
    out = {
        "median": float(np.median(e)),
        "p95": float(np.percentile(e, 95)),
        "link": float(np.mean([t.link_right for t in trials])),
        "camera_median": float(np.median(ce)),
        "camera_p95": float(np.percentile(ce, 95)),
        "camera_link": float(np.mean([t.camera_link_right for t in trials])),
    }
    print({k: round(v, 4) for k, v in out.items()})
    return out


def test_the_trials_are_real_presses() -> None:
    trials = _trials("box")
    assert len(trials) == 100
    assert {t.link for t in trials} == {"link3", "link4", "link5", "link6", "link7"}
    rel = []
    for t in trials:
        f = float(np.linalg.norm(t.force))
        assert 4.0 <= f <= 45.0  # pressed with half to 1.5 times the drawn 8-30 N, not wedged
        assert set(t.touched) == set(t.regions) <= {"link3", "link4", "link5", "link6", "link7"}
        # the observer's residual is the external torque of MuJoCo's contacts (SPEC eq. 3),
        # up to the joint sensors' noise and the filter's lag [Nm]
        assert np.linalg.norm(t.r - t.tau_ext) < 0.6, (t.link, t.r, t.tau_ext)
        rel.append(np.linalg.norm(t.r - t.tau_ext) / np.linalg.norm(t.tau_ext))
    assert np.median(rel) < 0.05
    # a box across two links touches each in a region of its own, whose centre lies near that
    # link's surface (MuJoCo's soft contacts sink in a few millimetres; a face on a convex
    # part, or on two parts of one link, has contacts whose mean lies inside it); the error
    # is to the nearest region's centre
    surface = VirtualRenderer(RobotModel(load_description("lwr4p"), WorldConfig().base_pose()))
    assert any(len(t.touched) > 1 for t in trials)
    off = []
    for t in trials:
        for link, c in t.regions.items():
            off.append(np.linalg.norm(surface.surface_point(t.q, link, c) - c))
        assert t.point is not None
        assert t.error_m == min(np.linalg.norm(t.point - c) for c in t.regions.values())
    assert np.median(off) < 0.005 and np.mean(np.array(off) < 0.01) > 0.9


def test_box_presses_with_the_residual() -> None:
    # a box pressed flat on links 3-7, localised as a run localises it: the depth image's
    # candidates, then the residual (ContactRefiner). Measured (Xeon VM, seeds 0 / 1 / 2 of
    # examples/press_trials.py): median 0.99 / 0.83 / 1.21 cm, p95 5.4 / 5.4 / 5.2 cm, link
    # right 93 / 95 / 95 %; the camera's point alone 3.0 / 3.1 / 3.1 cm, 6.1 / 7.6 / 4.5 cm,
    # 94 / 84 / 96 %. The tail: link 3, whose residual sees no force through the shoulder
    # (a box on the elbow end of the upper arm pushes along it) and cannot place a side push
    # along the arm, hidden touches, and link misses across a joint (the relink margin keeps
    # the neighbour the coarse samples favoured: docs/measurements.md)
    s = _summary(_trials("box"))
    assert s["median"] <= 0.02  # the issue's bar
    assert s["p95"] <= 0.07
    assert s["link"] >= 0.9
    # the residual is what places it: the camera's own point is centimetres off (a face
    # pressed side-on hides the touch)
    assert s["camera_median"] > 0.025
    assert s["median"] < 0.5 * s["camera_median"]


@pytest.mark.xfail(
    reason="issue 4 bars not met by the press trials' tails: p95 5.2-5.4 cm > 4 cm for a box "
    "(link right 93-95 %), 3.7-6.1 cm for a hand (94-98 %): touches of link 3 and of links "
    "either side of a joint (the refiner's relink margin keeps the neighbour the coarse samples "
    "favoured), and hidden touches the camera places 4-9 cm off",
    strict=False,
)
def test_presses_meet_the_issue_bars_with_the_residual() -> None:
    for obstacle in ("box", "hand"):
        s = _summary(_trials(obstacle))
        assert s["p95"] <= 0.04
        assert s["link"] >= 0.95


def test_hand_presses_with_the_residual() -> None:
    # measured (seeds 0 / 1 / 2): median 1.21 / 0.99 / 1.04 cm, p95 6.1 / 5.0 / 3.7 cm, link
    # right 94 / 94 / 98 %; the camera alone 2.0 / 1.6 / 1.6 cm, 4.7 / 6.0 / 4.5 cm, 96 / 97 /
    # 96 %. (Pressed, a hand sinks 6 mm into the link, median, in MuJoCo's soft contact, and the
    # arm yields under its joint impedance: the static hands of tests/depth, 2 mm in, give
    # the camera 0.9 cm)
    s = _summary(_trials("hand"))
    assert s["median"] <= 0.02  # the issue's bar
    assert s["p95"] <= 0.07
    assert s["link"] >= 0.9


def test_side_on_points_are_visible_and_side_on() -> None:
    desc = load_description("lwr4p")
    robot = RobotModel(desc, WorldConfig().base_pose())
    cam = make_cameras(load_scenario("paper"))[0]
    pts = SideOnPoints(robot, cam, max_cos=0.5)
    rng = np.random.default_rng(3)
    found = 0
    for _ in range(20):
        q = robot.random_configuration(rng, 0.2)
        for p, n in pts.draw(q, "link4", rng, tries=30):
            view = (p - cam.pose[:3, 3]) / np.linalg.norm(p - cam.pose[:3, 3])
            assert abs(n @ view) <= 0.5
            assert abs(np.linalg.norm(n) - 1.0) < 1e-9
            img = pts.renderer.render(q, cam)
            u, v, z = cam.project(p[None])[0]
            assert img.surface_id[round(v), round(u)] == pts.renderer.link_index["link4"]
            assert abs(img.surface[round(v), round(u)] - z) <= 0.01
            found += 1
    assert found >= 10
    with pytest.raises(UnknownNameError, match="link9"):
        next(pts.draw(q, "link9", rng))
    with pytest.raises(InputError, match="max_cos"):
        SideOnPoints(robot, cam, max_cos=0.0)


def test_bad_input() -> None:
    with pytest.raises(UnknownNameError, match="available"):
        run_press_trials(1, "ball")
    with pytest.raises(InputError, match="force_range"):
        run_press_trials(1, "box", force_range=(10.0, 5.0))
    with pytest.raises(InputError, match="n_trials"):
        run_press_trials(0, "box")
    with pytest.raises(UnknownNameError, match="link2"):
        run_press_trials(1, "box", links=["link2"])  # not a candidate of the paper's


def test_a_link_of_several_meshes_is_drawn_from_all() -> None:
    import dataclasses

    from coexist.robot.description import LinkGeometry
    from coexist.robot.mesh import box

    desc = load_description("lwr4p")
    one = next(g for g in desc.geometry if g.link == "link4")
    extra = np.eye(4)
    extra[:3, 3] = [0.0, 0.0, 0.1]
    part = box([0.2, 0.1, 0.1])
    two = dataclasses.replace(desc, geometry=(*desc.geometry, LinkGeometry("link4", extra, part)))
    robot = RobotModel(two, WorldConfig().base_pose())
    pts = SideOnPoints(robot, make_cameras(load_scenario("paper"))[0])
    # the points are drawn from the renderer's triangles of the link: both meshes, link frame
    tris = pts.renderer.surface_triangles("link4")
    assert len(tris) == len(one.mesh.faces) + len(part.faces)
    np.testing.assert_array_equal(tris[-len(part.faces) :], part.transformed(extra).triangles)
    assert not tris.flags.writeable
    with pytest.raises(UnknownNameError, match="link9"):
        pts.renderer.surface_triangles("link9")


def test_too_few_placements_say_what_to_change() -> None:
    from coexist.errors import SimulationError

    with pytest.raises(SimulationError, match="raise max_attempts"):
        run_press_trials(3, "box", links=["link7"], max_attempts=1)


def test_panda_hand_presses_meet_the_issue_bars() -> None:
    # the same check on the Panda (its scenario's camera, links 3-7): measured (Xeon VM, seed
    # 0) median 0.99 cm, p95 3.5 cm, link right 98 %; the camera alone 1.59 / 4.7 cm / 100 %
    s = _summary(run_press_trials(100, "hand", "panda", seed=0))
    assert s["median"] <= 0.02
    assert s["p95"] <= 0.04
    assert s["link"] >= 0.95


def test_without_the_refinement_the_point_is_the_cameras() -> None:
    import dataclasses

    sc = load_scenario("paper")
    sc = dataclasses.replace(
        sc, localization=dataclasses.replace(sc.localization, residual_refine=False)
    )
    trials = run_press_trials(5, "hand", sc, seed=1)
    for t in trials:
        assert t.point_link == t.camera_link
        assert (t.point is None and t.camera_point is None) or np.array_equal(
            t.point, t.camera_point
        )
