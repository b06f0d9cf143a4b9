"""isolate_contact: the candidate whose contact Jacobian explains the residual."""

from __future__ import annotations

import numpy as np
import pytest

from coexist.errors import InputError
from coexist.observer import isolate_contact
from coexist.robot import load_robot

Q = np.array([0.3, 0.6, 0.0, -1.0, 0.2, 0.5, 0.0])


@pytest.fixture(scope="module")
def lwr():
    return load_robot("lwr4p")


def _point(lwr, link: str, local: list[float]) -> np.ndarray:
    T = lwr.link_pose(Q, link)
    return T[:3, :3] @ np.asarray(local) + T[:3, 3]


def test_the_link_that_explains_the_residual_wins(lwr):
    rng = np.random.default_rng(0)
    hits = 0
    for _ in range(20):
        f = rng.normal(size=3)
        f *= 15.0 / np.linalg.norm(f)
        x5 = _point(lwr, "link5", [0.07, 0.0, 0.1])  # on link 5's side
        r = lwr.contact_jacobian(Q, "link5", x5).T @ f
        # a tie from the image: links 6 and 4 near the box, first in the depth order
        cands = [
            lwr.contact_jacobian(Q, "link6", _point(lwr, "link6", [0.07, 0.0, 0.0])),
            lwr.contact_jacobian(Q, "link4", _point(lwr, "link4", [0.07, 0.0, 0.15])),
            lwr.contact_jacobian(Q, "link5", x5),
        ]
        iso = isolate_contact(cands, r)
        assert iso.unexplained_nm.shape == (3,)
        assert iso.unexplained_nm[2] == pytest.approx(0.0, abs=1e-9)
        hits += iso.chosen == 2
        if iso.chosen == 2:
            np.testing.assert_allclose(iso.estimate.force, f, atol=1e-9)
    # a force whose line of action also passes near a wrong candidate cannot be told apart
    assert hits >= 18


def test_the_depth_order_stays_when_the_residual_cannot_tell(lwr):
    x = _point(lwr, "link5", [0.07, 0.0, 0.1])
    J = lwr.contact_jacobian(Q, "link5", x)
    r = J.T @ np.array([0.0, 10.0, 0.0])
    # two candidates on the same line of action explain r equally: the first is kept
    Jb = lwr.contact_jacobian(Q, "link5", x + 1e-4 * np.array([0.0, 1.0, 0.0]))
    assert isolate_contact([J, Jb], r).chosen == 0
    assert isolate_contact([Jb, J], r).chosen == 0
    # a tiny residual (noise) does not overrule the image
    far = lwr.contact_jacobian(Q, "link7", _point(lwr, "link7", [0.0, 0.0, 0.02]))
    assert isolate_contact([far, J], 1e-3 * r).chosen == 0


def test_bad_input(lwr):
    J = lwr.contact_jacobian(Q, "link5", _point(lwr, "link5", [0.07, 0.0, 0.1]))
    with pytest.raises(InputError, match="at least one"):
        isolate_contact([], np.zeros(7))
    with pytest.raises(InputError, match="margins"):
        isolate_contact([J], np.zeros(7), rel_margin=-1)
    with pytest.raises(InputError, match="n = len"):
        isolate_contact([J], np.zeros(6))
