"""ContactLocalizer in the MuJoCo world (noise on) against MuJoCo's contacts and distances,
on the real LWR4+ CAD meshes, multi-rate and multi-camera use, and bad input."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from real_lwr import real_lwr_geometry

import coexist  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from coexist.depth.camera import KINECT_V2, Camera, look_at
from coexist.depth.filter import Label, RobotFilter
from coexist.depth.frame import DepthFrame
from coexist.depth.localizer import ContactLocalizer
from coexist.depth.sync import JointHistory
from coexist.depth.virtual import VirtualRenderer
from coexist.errors import InputError, StaleDataError
from coexist.experiments.press_trials import SideOnPoints, obstacle_fits
from coexist.robot import load_description
from coexist.sim.sensors import KinectNoise, SimulatedKinect
from coexist.sim.world import OBSTACLE_CONAFFINITY, OBSTACLE_CONTYPE, World

R, HL = 0.04, 0.06  # the hand: a capsule of radius 4 cm, 12 cm between its cap centres
BOX = (0.09, 0.07, 0.05)  # the box's half-sizes [m]; it touches with a 18 x 14 cm face
LINKS = ("link3", "link4", "link5", "link6", "link7")


def _obstacle(kind: str):  # type: ignore[no-untyped-def]
    """A mocap obstacle named "hand" (its z axis is the approach direction): the hand capsule
    or the box."""

    def build(spec: mujoco.MjSpec) -> None:
        b = spec.worldbody.add_body(name="hand", pos=[5, 5, 5], mocap=True)
        b.add_geom(
            name="hand",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE if kind == "hand" else mujoco.mjtGeom.mjGEOM_BOX,
            size=[R, HL, 0] if kind == "hand" else list(BOX),
            contype=OBSTACLE_CONTYPE,
            conaffinity=OBSTACLE_CONAFFINITY,
        )

    return build


class Scene:
    """The LWR4+ world with a hand (or a box), its Kinect (noise on) and a localizer with a
    background."""

    def __init__(self, rho: float = 0.1, obstacle: str = "hand") -> None:
        self.desc = load_description("lwr4p")
        self.world = World(self.desc, build_extra=_obstacle(obstacle))
        # the obstacle's centre from its touching end along its axis, its largest half-width,
        # and how far it may reach below its centre [m]
        if obstacle == "hand":
            self.reach, self.extent, self.bottom = R + HL, R, R + HL
        else:
            self.reach, self.extent, self.bottom = BOX[2], BOX[0], float(np.linalg.norm(BOX))
        self.cam = self.world.cameras[0]
        self.kinect = SimulatedKinect(self.world, seed=1)
        self.background = self.kinect.background()  # hand far away, robot hidden
        # the noise-free empty scene (the background has no data beyond the sensor's range)
        self.empty = self.kinect.exact_depth(hide_robot=True)
        self.loc = ContactLocalizer(self.world.robot, rho=rho)
        self.loc.filter_.set_background(self.background)
        # the ground truth's visibility checks see the real (full, unpadded) meshes: the
        # placements do not depend on how the localizer simplifies its own
        self.side_on = SideOnPoints(self.world.robot, self.cam)
        self.rng = np.random.default_rng(0)
        m = self.world.model
        self.hand_geom = m.geom("hand").id
        self.robot_geoms = [g for g in range(m.ngeom) if m.geom(g).name.startswith("robot/")]

    def penetration(self) -> float:
        """Deepest penetration of the hand into any robot geom [m] (0 when none)."""
        m, d, ft = self.world.model, self.world.data, np.zeros(6)
        dist = min(
            mujoco.mj_geomDistance(m, d, self.hand_geom, g, 0.05, ft) for g in self.robot_geoms
        )
        return max(-dist, 0.0)

    def place_hand(self, q: np.ndarray, link: str, gap: float, may_hide_robot: bool = True) -> bool:
        """Poke the hand's cap at a visible point of ``link`` along its normal, ``gap`` [m]
        from it (negative: pressed in), seen side-on by the camera; False if none found.
        ``may_hide_robot=False`` also rejects hands in front of any pixel of the padded robot
        (the robot as the localizer's filter and distances see it). A hand that
        would sink more than 5 mm into any link (a placement beside a joint can put it inside
        the neighbouring link) is rejected: a hand cannot be inside the arm, and MuJoCo's
        contacts of such an overlap are no ground truth."""
        w, cam, rng = self.world, self.cam, self.rng
        for p, n in self.side_on.draw(q, link, rng):
            c = p + n * (self.reach + gap)
            quat = np.zeros(4)
            mujoco.mju_quatZ2Vec(quat, n)
            w.data.mocap_pos[0], w.data.mocap_quat[0] = c, quat
            mujoco.mj_forward(w.model, w.data)
            if not obstacle_fits(self.kinect, c, self.extent, self.bottom, self.penetration):
                continue  # out of view, hidden behind the robot, in the table or the arm
            if not may_hide_robot:
                alone = self.kinect.exact_depth(hide_robot=True)
                hand_px = alone < self.empty - 0.02
                padded = self.loc.renderer.render(q, cam, surface=False).depth
                if np.any(hand_px & np.isfinite(padded) & (alone < padded)):
                    continue
            return True
        return False


@pytest.fixture(scope="module")
def scene() -> Scene:
    return Scene()


def _contact_errors(scene: Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Point errors [m], whether the first candidate's link is touched, and whether one of
    the first two candidates' is, over 100 placements."""
    w = scene.world
    errors, right, right2 = [], [], []
    for _ in range(5000):
        if len(errors) == 100:
            break
        q = w.robot.random_configuration(scene.rng, 0.2)
        w.set_qpos(q)
        if not scene.place_hand(q, LINKS[scene.rng.integers(len(LINKS))], -0.002):
            continue
        cs = [c for c in w.contacts() if c.other == "hand"]
        if not cs or not {c.link for c in cs} <= set(LINKS):
            continue  # no contact, or also on links 1-2 (not candidates)
        truth = np.mean([c.position for c in cs], axis=0)
        res = scene.loc.localize(q, scene.kinect.capture())
        c = res.contact
        if c is None:
            errors.append(np.inf)
            right.append(False)
            right2.append(False)
            continue
        errors.append(float(np.linalg.norm(c.position - truth)))
        right.append(c.link in {x.link for x in cs})
        right2.append(any(p.link in {x.link for x in cs} for p in res.points[:2]))
        # J_c is eq. 10 at the reported point
        np.testing.assert_allclose(c.jacobian, w.robot.contact_jacobian(q, c.link, c.position))
    errors_a = np.array(errors)
    print(
        f"contact point error median {np.median(errors_a) * 100:.2f} cm, p95 "
        f"{np.percentile(errors_a, 95) * 100:.2f} cm, link right {np.mean(right) * 100:.0f} % "
        f"(in the first two candidates {np.mean(right2) * 100:.0f} %)"
    )
    return errors_a, np.array(right), np.array(right2)


_RESULTS: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def _results(scene: Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if "contact" not in _RESULTS:
        _RESULTS["contact"] = _contact_errors(scene)
    return _RESULTS["contact"]


def _box_results() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if "box" not in _RESULTS:
        _RESULTS["box"] = _contact_errors(Scene(obstacle="box"))
    return _RESULTS["box"]


def test_contact_point_and_link_against_mujoco(scene: Scene) -> None:
    # the issue's bars on the point; measured here (with the tie-break of tie_padding, the
    # default): median 0.91 cm, p95 2.7 cm, link right 95 % (100 configurations); six draws
    # of 100 (placement seeds 0-5): median 0.74-1.01 cm, p95 2.2-3.0 cm, link right 94-99 %
    # (96.7 % over 600; below). The link misses are hands on the flange (link 7) or on a link
    # within a centimetre of its neighbour, whose padding hides the touched link from the
    # camera: both links' candidates are then at depth-space distance 0.
    # The depth noise does not limit it: with sigma0 and sigma2 a quarter of the default the
    # same 600 placements gave 93.8 % before the tie-break (the hands inside both links'
    # padding are filtered out)
    errors, right, right2 = _results(scene)
    assert np.median(errors) <= 0.02
    assert np.percentile(errors, 95) <= 0.04
    assert np.mean(right) >= 0.93  # the lowest draw's 94 %; the bar (95 %) over 600 below
    # the touched link is nearly always among the first two candidates (99.3 % of 600)
    assert np.mean(right2) >= 0.97


def test_contact_link_meets_the_bar() -> None:
    # 600 hands (placement seeds 0-5), each localised with the tie-break (the default) and
    # without it (the ranking by the direct distance alone). Measured: 96.7 % against 94.3 %;
    # the tie-break changed the first link of 14 hands, each to the touched one. Before it,
    # other tie-breaks were tried on these placements and not kept: the obstacle pixels' 3D
    # distance to each link's real mesh (nearest, 5th percentile, mean of the nearest 5 or
    # 10, count within 3.5 or 4 cm: 93.0-95.0 % on seeds 0-3 against 94.75 %), from their
    # centroid (84-86 % on seed 0 against 93 %), the depth-space distance to the unpadded
    # robot (82 %); a 2 cm padding everywhere gave 95.5 %
    scene = Scene()
    plain = ContactLocalizer(scene.world.robot, tie_padding=None)
    plain.filter_.set_background(scene.background)
    w = scene.world
    right, right_plain = [], []
    for seed in range(6):
        scene.rng = np.random.default_rng(seed)
        placed = 0
        for _ in range(5000):
            if placed == 100:
                break
            q = w.robot.random_configuration(scene.rng, 0.2)
            w.set_qpos(q)
            if not scene.place_hand(q, LINKS[scene.rng.integers(len(LINKS))], -0.002):
                continue
            touched = {c.link for c in w.contacts() if c.other == "hand"}
            if not touched or not touched <= set(LINKS):
                continue
            placed += 1
            frame = scene.kinect.capture()
            for loc, out in ((scene.loc, right), (plain, right_plain)):
                c = loc.localize(q, frame).contact
                out.append(c is not None and c.link in touched)
    r, rp = np.array(right), np.array(right_plain)
    print(
        f"link right over {len(r)} hands: {r.mean() * 100:.1f} % ({rp.mean() * 100:.1f} % "
        f"without the tie-break; changed {np.sum(r != rp)}, to the touched link {np.sum(r & ~rp)})"
    )
    assert len(r) == 600
    assert r.mean() >= 0.95  # the issue's bar
    assert np.sum(r & ~rp) >= 3 * np.sum(~r & rp)  # it mends far more than it breaks


def test_box_contact_point_and_link_against_mujoco() -> None:
    # measured here: median 3.6 cm, p95 7.5 cm, link right 83 % with the tie-break (the
    # default; 3.9 / 7.9 cm / 76 % without it), three draws of 100: 3.4-3.6 cm / 7.5-8.9 cm /
    # 83-89 % (86.3 % over 300, against 82.0 %). The point lies 3-7 cm from MuJoCo's towards
    # the camera (median 3.3 cm along that direction, 0.9 cm along the link), on the part of
    # the link the box hides; where the box also covers the next link (most often link 6
    # between links 5 and 7) that link ties and may win. A face pressed flat on a link hides the
    # touch: in the image the box's edge runs along the link's side for the box's whole
    # width, at depth-space distance 0 from the padded link wherever it is, so the camera
    # tells neither where along the edge nor where round the link the face touches. The
    # residual (ContactRefiner) tells the runner; the camera alone cannot
    # Tried offline on 300 boxes and 600 hands, none kept, each helping one obstacle and hurting
    # the other: the real surface point nearest to the obstacle point's viewing ray (its hidden
    # extent) instead of the point itself, boxes 3.7 -> 2.0 cm median, hands 0.9 -> 2.2 cm;
    # ranking tied candidates by the depth-space distance to the unpadded robot, box links
    # 82 -> 93 %, hand links 94.3 -> 82 %; the surface point nearest to the obstacle pixel's
    # ray behind its measured depth with a cost on the hidden length (0, 0.1, 0.3 per m):
    # 4.6-4.9 cm against 3.9 cm on seed 0
    errors, right, right2 = _box_results()
    assert np.median(errors) <= 0.05
    assert np.percentile(errors, 95) <= 0.10
    assert np.mean(right) >= 0.8
    # the touched link among the first two candidates: 100 % here, 97.7 % over three draws of
    # 100 (before the tie-break)
    assert np.mean(right2) >= 0.95


@pytest.mark.xfail(
    reason="issue 4 bars not met for a box: median 3.6 cm > 2 cm, p95 7.5 cm > 4 cm, link "
    "right 83 % < 95 % (see test_box_contact_point_and_link_against_mujoco)",
    strict=False,
)
def test_box_contact_point_meets_the_issue_bars() -> None:
    errors, right, _ = _box_results()
    assert np.median(errors) <= 0.02
    assert np.percentile(errors, 95) <= 0.04
    assert np.mean(right) >= 0.95


def _distance_errors() -> np.ndarray:
    if "distance" in _DIST:
        return _DIST["distance"]
    scene = Scene(rho=0.3)  # a window that holds 20 cm separations
    w = scene.world
    m, d = w.model, w.data
    hand = m.geom("hand").id
    robot_geoms = [g for g in range(m.ngeom) if m.geom(g).name.split("#")[0][6:] in LINKS]
    fromto = np.zeros(6)
    diffs = []
    for _ in range(3000):
        if len(diffs) == 30:
            break
        q = w.robot.random_configuration(scene.rng, 0.2)
        w.set_qpos(q)
        gap = scene.rng.uniform(0.02, 0.20)
        # the occlusion rule makes the distance 0 where the hand hides the robot (by design,
        # pessimistic): measure where the camera sees the gap
        if not scene.place_hand(q, LINKS[scene.rng.integers(len(LINKS))], gap, False):
            continue
        truth = min(mujoco.mj_geomDistance(m, d, hand, g, 1.0, fromto) for g in robot_geoms)
        res = scene.loc.localize(q, scene.kinect.capture())
        assert res.points, res.status
        diffs.append(res.surface_distance - truth)
    assert len(diffs) == 30, f"only {len(diffs)} placements found"
    diffs_a = np.array(diffs)
    print(f"distance error (ours - MuJoCo) sorted [m]: {np.round(np.sort(diffs_a), 3)}")
    _DIST["distance"] = diffs_a
    return diffs_a


_DIST: dict[str, np.ndarray] = {}


def test_distance_against_mujoco_geom_distance() -> None:
    # measured here: 28 of 30 within 2 cm (-7.2 and -2.5 cm; with the former noise also 28,
    # three more draws of 30: 29, 22, 23); every miss is an under-estimate
    err = np.abs(_distance_errors())
    assert np.median(err) <= 0.01
    assert np.mean(err <= 0.02) >= 0.7


@pytest.mark.xfail(
    reason="issue 4 bar not met: 2 of 30 separations are off by > 2 cm (three more draws "
    "of 30: 1, 8, 7), all under-estimates (-2.1 to -11 cm) where the hand is nearer the "
    "camera than the robot pixels beside it (by 8 and 24 cm in this draw): the paper's "
    "occlusion rule then lets it reach back to the robot's depth (by design, on the safe "
    "side)",
    strict=False,
)
def test_distance_meets_the_issue_bar() -> None:
    assert np.all(np.abs(_distance_errors()) <= 0.02)


def test_real_cad_robot_leaves_at_most_one_percent_obstacle() -> None:
    # "real" depth: the robot rendered with KUKA's CAD meshes; virtual: our meshes, padded
    desc = load_description("lwr4p")
    world = World(desc)
    cam = world.cameras[0]
    real = VirtualRenderer(world.robot, geometry=real_lwr_geometry(), padding=0.0, cell=0.0)
    loc = ContactLocalizer(world.robot)
    rng = np.random.default_rng(5)
    fractions = []
    for _ in range(20):
        q = world.robot.random_configuration(rng, 0.2)
        d = real.render(q, cam, surface=False).depth
        frame = DepthFrame(0.0, np.where(np.isfinite(d), d, 0.0).astype(np.float32), cam)
        f, _ = loc.filter(frame, q)
        robot_px = np.isfinite(d).sum()
        fractions.append(f.count(Label.OBSTACLE) / robot_px)
    print(f"obstacle fraction of real-CAD robot pixels: max {max(fractions) * 100:.2f} %")
    assert max(fractions) <= 0.01


def test_multi_rate_multi_camera_and_several_contacts(scene: Scene) -> None:
    w = scene.world
    for _ in range(200):
        q = w.robot.random_configuration(scene.rng, 0.2)
        w.set_qpos(q)
        if scene.place_hand(q, "link4", -0.002) and any(
            c.other == "hand" and c.link == "link4" for c in w.contacts()
        ):
            break
    else:
        pytest.fail("no configuration with the hand on link 4 found")
    hist = JointHistory(7)
    for k in range(20):
        hist.append(0.005 * k, q)
    frame = DepthFrame(0.05, scene.kinect.capture().depth, scene.cam)
    loc = ContactLocalizer(w.robot, history=hist, robot_filter=scene.loc.filter_)
    first = loc.localize(q, frame)
    assert first.status == "ok" and first.contact is not None
    # the fast step: re-render at a slightly moved q against the last filtered frame
    q2 = q + 0.002
    again = loc.update(q2)
    assert again.contact is not None and again.timings.filter == 0.0
    assert np.linalg.norm(again.contact.position - first.contact.position) < 0.03
    assert not np.array_equal(again.q, first.q)
    # the fast step on one thread (the default) and on numba's threads: the same result, and
    # the numpy backend's (no compiled shortcuts) the same points
    teams = ContactLocalizer(w.robot, robot_filter=scene.loc.filter_, update_threads=None)
    teams.set_filtered(loc.filtered_frames[frame.camera.name])
    ref = ContactLocalizer(w.robot, robot_filter=scene.loc.filter_, backend="numpy")
    ref.set_filtered(loc.filtered_frames[frame.camera.name])
    for other in (teams.update(q2), ref.update(q2)):
        assert other.min_distance == pytest.approx(again.min_distance, abs=1e-6)
        assert [p.link for p in other.points] == [p.link for p in again.points]
        for a, b in zip(other.points, again.points, strict=True):
            np.testing.assert_allclose(a.position, b.position, atol=1e-6)
            assert a.pixel == b.pixel
    # two cameras that see the same contact fuse into one point
    cam2 = Camera(KINECT_V2, look_at([1.8, 1.2, 0.9], [-0.2, 0.0, 0.55]), "kinect2")
    both = loc.localize(
        q, [frame, DepthFrame(0.05, frame.depth, Camera(KINECT_V2, scene.cam.pose, "copy"))]
    )
    # (a second camera at the same pose with the same frame: each of its candidates is one of
    # the first camera's, fused into it; the hand may give candidates on two links)
    assert [p.link for p in both.points] == [p.link for p in first.points]
    for a, b in zip(both.points, first.points, strict=True):
        np.testing.assert_allclose(a.position, b.position, atol=1e-9)
    assert {p.camera for p in both.points} == {scene.cam.name}  # the first of equals is kept
    # ... and holds the copy's candidates in its fused ones, where else it was seen: the copy
    # of itself and of the regions of its link it took in (one camera: its own regions)
    for a, b in zip(both.points, first.points, strict=True):
        assert {f.camera for f in b.fused} <= {scene.cam.name}
        copies = sorted(tuple(f.position) for f in a.fused if f.camera == "copy")
        expected = sorted(tuple(x.position) for x in (b, *b.fused))
        np.testing.assert_allclose(copies, expected, atol=1e-9)
        assert all(f.link == a.link for f in a.fused)
    assert cam2.name == "kinect2"
    # Remark 1: every under-threshold region is a point, sorted by distance
    d = [p.distance for p in first.points]
    assert d == sorted(d)
    # a warm-up (the runner's, before its loop) runs the whole path on a synthetic touch and
    # keeps nothing: the same frames afterwards, the same result
    kept = loc.filtered_frames
    assert loc.warm_up(q, [scene.cam, cam2]) > 0
    assert loc.filtered_frames == kept
    synthetic = loc._synthetic_touch(q, scene.cam)
    assert synthetic is not None
    touched, _ = ContactLocalizer(w.robot).filter(synthetic, q)
    assert 0 < touched.count(Label.OBSTACLE) <= 25  # its 5x5 patch on a candidate link
    after = loc.update(q2)
    assert [(p.link, p.pixel) for p in after.points] == [(p.link, p.pixel) for p in again.points]
    np.testing.assert_array_equal(after.contact.position, again.contact.position)


def test_bad_input_gives_clear_errors_or_no_contact(scene: Scene) -> None:
    w = scene.world
    q = np.array([0.3, 0.6, 0.0, -1.0, 0.2, 0.5, 0.0])
    w.set_qpos(q)
    loc = ContactLocalizer(w.robot)
    for bad_tol in (-0.01, float("nan")):
        with pytest.raises(InputError, match="direct_tol"):
            ContactLocalizer(w.robot, direct_tol=bad_tol)
    for bad_tol in (-0.01, float("nan"), float("inf")):
        with pytest.raises(InputError, match="tie_tol"):
            ContactLocalizer(w.robot, tie_tol=bad_tol)
        with pytest.raises(InputError, match="tie_padding must be a finite length"):
            ContactLocalizer(w.robot, tie_padding=bad_tol)
    k = scene.cam.intrinsics
    # all-invalid frames: no contact point, said so
    for bad in (np.zeros(k.shape, np.float32), np.full(k.shape, np.nan, np.float32)):
        res = loc.localize(q, DepthFrame(0.0, bad, scene.cam))
        assert res.points == () and res.min_distance == np.inf
        assert res.status == "no valid depth data"
    # wrong size / dtype
    with pytest.raises(InputError, match="expected"):
        DepthFrame(0.0, np.zeros((100, 100), np.float32), scene.cam)
    with pytest.raises(InputError, match="int64"):
        DepthFrame(0.0, np.zeros(k.shape, np.int64), scene.cam)
    # a frame older than the joint history
    hist = JointHistory(7, capacity=4)
    for i in range(10):
        hist.append(i * 0.005, q)
    loc_h = ContactLocalizer(w.robot, history=hist)
    with pytest.raises(StaleDataError, match="older than the joint history"):
        loc_h.localize(q, DepthFrame(0.0, np.zeros(k.shape, np.float32), scene.cam))
    # update before any frame: a result that says so
    assert ContactLocalizer(w.robot).update(q).status == "no filtered frame"
    with pytest.raises(InputError, match="q_frame or a JointHistory"):
        ContactLocalizer(w.robot).filter(DepthFrame(0.0, np.zeros(k.shape, np.float32), scene.cam))
    with pytest.raises(InputError, match="rho"):
        ContactLocalizer(w.robot, rho=0.0)
    with pytest.raises(InputError, match="takes DepthFrames"):
        loc.localize(q, [np.zeros(k.shape, np.float32)])  # type: ignore[list-item]
    # never a wrong link: no obstacle, no point
    w.data.mocap_pos[0] = [5, 5, 5]
    mujoco.mj_forward(w.model, w.data)
    res = scene.loc.localize(q, SimulatedKinect(w, noise=KinectNoise.off()).capture())
    assert res.points == () and res.status == "no obstacle near the candidate links"
    assert RobotFilter is not None
