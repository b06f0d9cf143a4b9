"""ContactRefiner: the depth-space point refined with the residual, against MuJoCo's contacts."""

from __future__ import annotations

import numpy as np
import pytest

from coexist.errors import InputError, UnknownNameError
from coexist.experiments.observer_validation import run_push_trials, sample_surface_point
from coexist.observer import ContactRefiner
from coexist.robot import RobotModel, load_description
from coexist.robot.mesh import point_mesh_distance

Q = np.array([0.3, 0.6, -0.4, -1.3, 0.5, 0.9, 0.2])


@pytest.fixture(scope="module")
def lwr():
    return load_description("lwr4p")


@pytest.fixture(scope="module")
def refiner(lwr):
    return ContactRefiner(RobotModel(lwr))


def _link_distance(lwr, model, q, link, x):
    """Distance [m] of world point x from link's real surface at q."""
    T = model.link_pose(q, link)
    local = T[:3, :3].T @ (x - T[:3, 3])
    return min(
        float(point_mesh_distance(local[None], g.mesh.transformed(g.placement))[0])
        for g in lwr.geometry
        if g.link == link
    )


def test_exact_residual_moves_a_wrong_prior_onto_the_touch(lwr, refiner):
    model = refiner.robot
    rng = np.random.default_rng(4)
    for link in ("link6", "link7", "link5"):
        sp = sample_surface_point(model, Q, link, rng)
        F = -15.0 * sp.normal + 3.0 * np.cross(sp.normal, [0.0, 0.0, 1.0])  # pushes in
        r = model.contact_jacobian(Q, link, sp.position).T @ F
        prior = sp.position + 0.05 * np.array([0.6, -0.8, 0.0])  # the camera 5 cm off
        ref = refiner.refine(Q, r, prior)
        assert ref is not None and ref.link == link
        # on the real surface, and where the force acts; the line of action through the touch
        # leaves the position along it to the prior, within a centimetre on these links
        assert _link_distance(lwr, model, Q, link, ref.position) < 2e-3
        assert np.linalg.norm(ref.position - sp.position) < 0.012, link
        assert np.linalg.norm(ref.estimate.force - F) < 0.05 * np.linalg.norm(F)
        assert ref.unexplained_nm < 0.02 * np.linalg.norm(r)


def test_the_cameras_link_breaks_ties(refiner):
    # a force through joint 6's axis moves it not: links 5 and 6 explain it alike; without a
    # residual at all every link does, and the camera's link decides within its cost
    model = refiner.robot
    sp = sample_surface_point(model, Q, "link6", np.random.default_rng(2))
    for link in ("link5", "link6"):
        ref = refiner.refine(Q, np.zeros(model.n), sp.position, link=link)
        assert ref is not None and ref.link == link


def test_prior_costs_weigh_the_priors(refiner):
    # a force through joint 6's axis: a prior on link 5 and one on link 6 explain it alike,
    # and the cheaper search wins; a prior cost (the camera's evidence against a candidate)
    # moves the choice to the other prior, and its cost is in the result's
    model = refiner.robot
    sp = sample_surface_point(model, Q, "link6", np.random.default_rng(2))
    T5 = model.link_pose(Q, "link5")
    p5 = T5[:3, 3] + 0.5 * (sp.position - T5[:3, 3])  # a point between the two
    priors, links = [sp.position, p5], ["link6", "link5"]
    r = np.zeros(model.n)
    plain = refiner.refine_any(Q, r, priors, links)
    same = refiner.refine_any(Q, r, priors, links, prior_costs=[0.0, 0.0])
    assert plain is not None and same is not None
    assert same.link == plain.link and same.cost == plain.cost
    against = [50.0, 0.0] if plain.link == "link6" else [0.0, 50.0]
    moved = refiner.refine_any(Q, r, priors, links, prior_costs=against)
    assert moved is not None and moved.link != plain.link
    alone = refiner.refine_any(Q, r, [priors[links.index(moved.link)]], [moved.link])
    assert alone is not None and moved.cost == pytest.approx(alone.cost)
    for bad in ([1.0], [1.0, -1.0], [1.0, np.nan]):
        with pytest.raises(InputError, match="prior_costs"):
            refiner.refine_any(Q, r, priors, links, prior_costs=bad)


def test_camera_prior_costs():
    from coexist.experiments.runner import camera_prior_costs

    c = camera_prior_costs([0.0, 0.01, 0.0], [0.002, 0.05, 0.002], 0.02)
    # the best supported candidate pays nothing; the others the squared shortfall
    np.testing.assert_allclose(c, [0.0, (0.01**2 + 0.048**2) / 0.02**2, 0.0])
    assert np.all(camera_prior_costs([0.0, 0.01], [0.0, 0.05], 0.0) == 0.0)  # off
    with pytest.raises(InputError, match="direct distance"):
        camera_prior_costs([0.0, 0.01], [0.0], 0.02)


def test_staying_on_the_contacts_link(refiner):
    # two priors, one per link, where links 5 and 6 explain the residual alike (no residual):
    # the cheaper wins; told the contact was on the other link, the switch cost keeps it there
    model = refiner.robot
    sp = sample_surface_point(model, Q, "link6", np.random.default_rng(2))
    sticky = ContactRefiner(model, switch_cost=50.0)
    priors = [sp.position, sp.position + 0.03 * sp.normal]  # the link-5 one farther off
    free = sticky.refine_any(Q, np.zeros(model.n), priors, ["link6", "link5"])
    assert free is not None and free.link == "link6"
    stay = sticky.refine_any(Q, np.zeros(model.n), priors, ["link6", "link5"], stay_on="link5")
    assert stay is not None and stay.link == "link5" and stay.cost > free.cost
    # with no switch cost (the default), where it was changes nothing
    same = refiner.refine_any(Q, np.zeros(model.n), priors, ["link6", "link5"], stay_on="link5")
    assert same is not None and same.link == "link6" and same.cost == pytest.approx(free.cost)
    with pytest.raises(UnknownNameError, match="link to stay on"):
        sticky.refine_any(Q, np.zeros(model.n), priors, ["link6", "link5"], stay_on="link9")
    with pytest.raises(InputError, match="switch_cost"):
        ContactRefiner(model, switch_cost=-1.0)


def test_link_costs_and_the_link_switch_test(refiner):
    # links 5 and 6 explain no residual alike: the link-6 prior is nearer, so link 6 is the
    # cheapest; a contact the switch test holds on link 5 stays there, at link 5's cheapest
    # point, until link 6's lead has summed past the threshold
    from coexist.observer import LinkSwitchTest

    model = refiner.robot
    sp = sample_surface_point(model, Q, "link6", np.random.default_rng(2))
    priors = [sp.position, sp.position + 0.03 * sp.normal]
    r0 = np.zeros(model.n)
    plain = refiner.refine_any(Q, r0, priors, ["link6", "link5"])
    assert plain is not None and plain.link == "link6"
    assert dict(plain.link_costs) == {"link6": pytest.approx(plain.cost)}  # the winner's only
    # a new contact: the test starts it on the cheapest link, the same refinement
    free = refiner.refine_any(Q, r0, priors, ["link6", "link5"], switch_test=LinkSwitchTest(9.0))
    assert free is not None and free.link == "link6" and free.cost == plain.cost
    np.testing.assert_array_equal(free.position, plain.position)
    costs = free.link_costs
    assert {"link5", "link6"} <= set(costs)
    assert costs["link6"] == pytest.approx(free.cost)
    assert all(c >= free.cost for c in costs.values())
    lead = costs["link5"] - costs["link6"]
    assert lead > 0
    test = LinkSwitchTest(2.5 * lead)
    test.update({"link5": 0.0, "link6": 1.0})  # the contact began on link 5
    held = refiner.refine_any(Q, r0, priors, ["link6", "link5"], switch_test=test)
    assert held is not None and held.link == "link5" and test.link == "link5"
    assert held.cost == pytest.approx(costs["link5"]) and held.cost > free.cost
    assert _link_distance(refiner.robot.description, model, Q, "link5", held.position) < 2e-3
    # the third refinement with the same lead moves it (sums lead, 2 lead, 3 lead)
    links = [
        refiner.refine_any(Q, r0, priors, ["link6", "link5"], switch_test=test).link
        for _ in range(2)
    ]
    assert links == ["link5", "link6"]
    again = refiner.refine_any(Q, r0, priors, ["link6", "link5"], switch_test=test)
    assert again.link == "link6"
    np.testing.assert_allclose(again.position, free.position)


def test_tracking_the_contacts_point(refiner):
    # no residual: the prior decides alone; a contact point a tick ago pulls the refinement
    # towards it, the more the smaller track_std_m
    model = refiner.robot
    sp = sample_surface_point(model, Q, "link4", np.random.default_rng(1))
    prior = sp.position + 0.01 * sp.normal
    prev = sp.position + 0.06 * np.cross(sp.normal, [0.0, 0.0, 1.0])  # 6 cm along the surface
    free = refiner.refine(Q, np.zeros(model.n), prior)
    assert free is not None
    gaps = []
    for std in (0.2, 0.05, 0.02):
        tr = ContactRefiner(model, track_std_m=std)
        ref = tr.refine_any(Q, np.zeros(model.n), [prior], [None], previous=prev)
        assert ref is not None
        gaps.append(float(np.linalg.norm(ref.position - prev)))
    assert gaps[0] > gaps[1] > gaps[2]
    assert gaps[0] <= np.linalg.norm(free.position - prev) + 1e-9
    with pytest.raises(InputError, match="previous point"):
        tr.refine_any(Q, np.zeros(model.n), [prior], [None], previous=np.full(3, np.nan))
    with pytest.raises(InputError, match="track_std_m"):
        ContactRefiner(model, track_std_m=-0.1)
    with pytest.raises(InputError, match="push_std_rad"):
        ContactRefiner(model, push_std_rad=-0.1)


def test_no_residual_keeps_the_prior_on_the_surface(lwr, refiner):
    model = refiner.robot
    sp = sample_surface_point(model, Q, "link4", np.random.default_rng(1))
    prior = sp.position + 0.02 * sp.normal  # a depth point 2 cm out, on the padding
    ref = refiner.refine(Q, np.zeros(model.n), prior)  # no camera link: no preference
    assert ref is not None
    # the robot's surface point nearest the prior, to the fine samples' spacing
    nearest = min(_link_distance(lwr, model, Q, k, prior) for k in refiner.links)
    assert nearest <= 0.02 + 1e-6
    assert ref.prior_offset_m <= nearest + 0.006
    assert _link_distance(lwr, model, Q, ref.link, ref.position) < 2e-3
    assert ref.prior_offset_m == pytest.approx(np.linalg.norm(ref.position - prior))


def test_hidden_touches_in_mujoco(lwr, refiner):
    # real presses in the MuJoCo world, observer on noisy sensors; the camera's point is taken
    # 6 cm off the touch in a random direction (what a hidden contact gives)
    trials = run_push_trials(lwr, 14, ["link5", "link6", "link7"], force_range=(8.0, 40.0), seed=21)
    rng = np.random.default_rng(0)
    errors, links_ok = [], []
    for t in trials:
        assert t.q is not None and t.r is not None and t.position is not None
        d = rng.normal(size=3)
        if np.linalg.norm(t.force_true) < 3.0:
            continue  # a probe that barely touched: its residual is sensor noise
        prior = t.position + 0.06 * d / np.linalg.norm(d)
        ref = refiner.refine(t.q, t.r, prior)
        assert ref is not None
        errors.append(float(np.linalg.norm(ref.position - t.position)))
        links_ok.append(ref.link == t.link)
    errors_a = np.array(errors)
    assert len(errors_a) >= 10
    assert np.median(errors_a) <= 0.02, errors_a
    # links 6-7 pin the line of action down; link 5 (five joints) leaves one direction to the
    # prior, and a touch near the elbow can end on link 4: at most one as far off as the prior
    assert np.sum(errors_a >= 0.06) <= 1, errors_a
    assert np.mean(links_ok) >= 0.75, links_ok


def test_far_prior_gives_none(refiner):
    assert refiner.refine(Q, np.zeros(7), np.array([5.0, 5.0, 5.0])) is None


def test_prior_spreads_weigh_the_distance_to_each_prior(refiner):
    # no residual: every surface point explains it, and a point's cost is its squared distance
    # to its prior over that prior's spread squared (the nearest surface point wins)
    model = refiner.robot
    r = np.zeros(model.n)
    priors = []
    for link, off, seed in (("link5", 0.02, 3), ("link6", 0.04, 4)):
        sp = sample_surface_point(model, Q, link, np.random.default_rng(seed))
        priors.append(sp.position + off * sp.normal)  # off the surface, outwards
    links = ["link5", "link6"]
    plain = refiner.refine_any(Q, r, priors, links)
    same = refiner.refine_any(Q, r, priors, links, prior_stds_m=[refiner.prior_std_m] * 2)
    assert plain is not None and same is not None
    assert same.cost == plain.cost and same.link == plain.link == "link5"  # the nearer prior
    assert plain.cost == pytest.approx(plain.prior_offset_m**2 / refiner.prior_std_m**2)
    # a tight spread on the nearer prior and a wide one on the other: the other wins
    moved = refiner.refine_any(Q, r, priors, links, prior_stds_m=[0.01, 0.3])
    assert moved is not None and moved.link == "link6"
    assert moved.cost == pytest.approx(moved.prior_offset_m**2 / 0.3**2)
    assert 0.03 < moved.prior_offset_m < 0.045
    for bad in ([0.1], [0.1, 0.0], [0.1, np.inf], [0.1, -0.1]):
        with pytest.raises(InputError, match="prior_stds_m"):
            refiner.refine_any(Q, r, priors, links, prior_stds_m=bad)


def test_camera_prior_stds():
    from coexist.experiments.runner import camera_prior_stds

    s = camera_prior_stds([0.0, 0.05, 0.0], [0.002, 0.01, 0.12], 0.1, 1.0)
    np.testing.assert_allclose(s, np.hypot(0.1, [0.002, 0.05, 0.12]))
    np.testing.assert_array_equal(camera_prior_stds([0.0, 0.3], [0.2, 0.0], 0.1, 0.0), 0.1)
    with pytest.raises(InputError, match="direct distance"):
        camera_prior_stds([0.0, 0.01], [0.0], 0.1, 1.0)
    with pytest.raises(InputError, match="gap_scale"):
        camera_prior_stds([0.0], [0.0], 0.1, -1.0)


def test_bad_input(lwr, refiner):
    model = refiner.robot
    with pytest.raises(InputError, match="residual"):
        refiner.refine(Q, np.zeros(6), np.zeros(3))
    with pytest.raises(InputError, match="residual"):
        refiner.refine(Q, np.full(7, np.nan), np.zeros(3))
    with pytest.raises(InputError, match="prior"):
        refiner.refine(Q, np.zeros(7), np.array([0.0, np.nan, 0.0]))
    with pytest.raises(InputError):
        refiner.refine(np.full(7, np.inf), np.zeros(7), np.zeros(3))
    with pytest.raises(UnknownNameError, match="link3"):
        ContactRefiner(model, links=["link9"])
    with pytest.raises(InputError, match="spacing"):
        ContactRefiner(model, spacing=0.0)
    with pytest.raises(InputError, match="min_push_cos"):
        ContactRefiner(model, min_push_cos=2.0)
    with pytest.raises(InputError, match="other_link_cost"):
        ContactRefiner(model, other_link_cost=-1.0)
    for bad in (-1.0, float("nan")):
        with pytest.raises(InputError, match="relink_margin"):
            ContactRefiner(model, relink_margin=bad)
    with pytest.raises(UnknownNameError, match="link3"):
        refiner.refine(Q, np.zeros(7), np.zeros(3), link="link1")
    with pytest.raises(InputError, match="one per prior"):
        refiner.refine_any(Q, np.zeros(7), [np.zeros(3), np.ones(3)], ["link5"])
    with pytest.raises(InputError, match="prior"):
        refiner.refine_any(Q, np.zeros(7), [np.zeros(3), np.full(3, np.nan)], [None, None])
    for bad in (0.0, -0.1, [0.1] * 6, [0.1] * 6 + [np.nan]):
        with pytest.raises(InputError, match="residual_std_nm"):
            ContactRefiner(model, residual_std_nm=bad)


def test_per_joint_residual_noise(lwr, refiner):
    """One value per joint: equal values are the scalar's search; a joint given a large noise
    stops counting (here the wrist joints, given a residual no touch on link 5 can make)."""
    model = refiner.robot
    rng = np.random.default_rng(5)
    sp = sample_surface_point(model, Q, "link5", rng)
    F = -12.0 * sp.normal + 3.0 * np.cross(sp.normal, [0.0, 0.0, 1.0])
    r = model.contact_jacobian(Q, "link5", sp.position).T @ F
    prior = sp.position + np.array([0.03, -0.02, 0.01])
    same = ContactRefiner(model, residual_std_nm=np.full(7, 0.2)).refine(Q, r, prior, "link5")
    ref = refiner.refine(Q, r, prior, "link5")
    assert same is not None and ref is not None
    np.testing.assert_allclose(same.position, ref.position)
    assert same.cost == pytest.approx(ref.cost)
    noisy = r.copy()
    noisy[5:] += 3.0
    fooled = refiner.refine(Q, noisy, prior, "link5")
    assert fooled is not None and fooled.link != "link5"  # only a wrist link explains it
    sigma = np.array([0.2] * 5 + [1e3, 1e3])
    deaf = ContactRefiner(model, residual_std_nm=sigma).refine(Q, noisy, prior, "link5")
    assert deaf is not None and deaf.link == "link5"
    assert np.linalg.norm(deaf.position - ref.position) < 0.01


def test_compiled_search_is_the_numpy_search(lwr, refiner, monkeypatch):
    """The numba search over a link's samples gives the NumPy path's refinement (same link and
    point, costs to rounding) on random touches, priors and weights."""
    pytest.importorskip("numba")
    from coexist.observer import contact_refiner as cr

    model = refiner.robot
    rng = np.random.default_rng(11)
    weighted = ContactRefiner(model, residual_std_nm=[0.1, 0.12, 0.05, 0.05, 0.03, 0.03, 0.03])
    tracking = ContactRefiner(model, track_std_m=0.03, switch_cost=2.0, push_std_rad=0.5)
    cases = []
    for link in ("link3", "link4", "link5", "link6", "link7"):
        sp = sample_surface_point(model, Q, link, rng)
        F = -rng.uniform(5, 30) * sp.normal + rng.normal(0, 3, 3)
        r = model.contact_jacobian(Q, link, sp.position).T @ F + rng.normal(0, 0.05, 7)
        prior = sp.position + rng.normal(0, 0.04, 3)
        cases.append((r, prior, link))

    def three(r, p, ln):  # type: ignore[no-untyped-def]
        prev = p + np.array([0.03, -0.02, 0.01])  # where the contact was a tick ago
        return (
            refiner.refine(Q, r, p, ln),
            weighted.refine(Q, r, p),
            tracking.refine_any(Q, r, [p], [ln], stay_on="link5", previous=prev),
        )

    fast = [three(r, p, ln) for r, p, ln in cases]
    monkeypatch.setattr(cr, "_fast_kernels", lambda: None)
    slow = [three(r, p, ln) for r, p, ln in cases]
    assert cr._fast_kernels() is None
    for pair_fast, pair_slow in zip(fast, slow, strict=True):
        for a, b in zip(pair_fast, pair_slow, strict=True):
            assert a is not None and b is not None
            assert a.link == b.link
            np.testing.assert_allclose(a.position, b.position, atol=1e-12)
            assert a.cost == pytest.approx(b.cost, rel=1e-9, abs=1e-12)


def test_strong_pushes_stay_on_their_link_despite_the_coarse_samples(lwr):
    # a strong force's cost valley is narrower than the coarse samples (2 cm), so the coarse
    # pass alone can rank another link first; relink_margin fine-searches every link's
    # cheapest coarse sample too. 200 single-point pushes of 5-40 N at random configurations
    # and surface points of links 3-7, the residual with 0.08 Nm of noise, the camera's point
    # 1.5 cm off on the touched link; measured: the touched link in 90.0 % against 84.5 % with
    # the coarse pass's link alone (inf). Refiner settings as the runs' (docs/scenarios.md)
    import math

    model = RobotModel(lwr)
    kw = {
        "residual_std_nm": 0.08,
        "prior_std_m": 0.05,
        "radius": 0.45,
        "min_push_cos": 0.6,
        "other_link_cost": 0.5,
    }
    new, old = ContactRefiner(model, **kw), ContactRefiner(model, relink_margin=math.inf, **kw)
    rng = np.random.default_rng(7)
    right: dict[float, list[bool]] = {new.relink_margin: [], old.relink_margin: []}
    for _ in range(200):
        q = model.random_configuration(rng, 0.2)
        link = lwr.contact_links[rng.integers(len(lwr.contact_links))]
        sp = sample_surface_point(model, q, link, rng)
        t = np.cross(sp.normal, rng.standard_normal(3))
        F = rng.uniform(5, 40) * (-sp.normal + 0.3 * rng.uniform() * t / np.linalg.norm(t))
        r = model.contact_jacobian(q, link, sp.position).T @ F + rng.normal(0, 0.08, model.n)
        prior = sp.position + rng.normal(0, 0.015, 3)
        for ref in (new, old):
            res = ref.refine(q, r, prior, link)
            right[ref.relink_margin].append(res is not None and res.link == link)
    a, b = np.mean(right[new.relink_margin]), np.mean(right[old.relink_margin])
    print(f"touched link: {a * 100:.1f} % (coarse pass's link alone: {b * 100:.1f} %)")
    assert a >= 0.88 and a >= b + 0.03
