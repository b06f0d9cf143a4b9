"""LinkSwitchTest: Page's cumulative sum on the refiner's per-link costs."""

from __future__ import annotations

import numpy as np
import pytest

from coexist.errors import InputError
from coexist.observer import LinkSwitchTest


def test_a_new_contact_starts_on_its_cheapest_link():
    test = LinkSwitchTest(5.0)
    assert test.link is None
    assert test.update({"link3": 2.0, "link4": 1.5}) == "link4"
    assert test.link == "link4"


def test_alternating_small_leads_do_not_move_the_contact():
    # the noise's flicker: the other link cheaper by 1 every other refinement
    test = LinkSwitchTest(2.0)
    test.update({"link3": 1.0, "link4": 1.5})
    for k in range(50):
        lead = 1.0 if k % 2 else -1.0
        assert test.update({"link3": 1.0, "link4": 1.0 - lead}) == "link3"


def test_a_sustained_lead_moves_it_once_the_sum_exceeds_the_threshold():
    test = LinkSwitchTest(2.5)
    test.update({"link3": 0.0, "link4": 1.0})
    # link 4 cheaper by 1 per refinement: sums 1, 2, 3 -> moves at the third
    seen = [test.update({"link3": 2.0, "link4": 1.0}) for _ in range(3)]
    assert seen == ["link3", "link3", "link4"]
    # and back the same way: the sums restart from zero at each move
    seen = [test.update({"link3": 1.0, "link4": 2.0}) for _ in range(3)]
    assert seen == ["link4", "link4", "link3"]


def test_a_clear_lead_moves_it_at_once_and_a_lapse_resets_the_sum():
    test = LinkSwitchTest(4.0)
    test.update({"link5": 0.0, "link6": 1.0})
    assert test.update({"link5": 10.0, "link6": 1.0}) == "link6"  # lead 9 > 4
    test.reset()
    test.update({"link5": 0.0, "link6": 1.0})
    test.update({"link5": 3.0, "link6": 0.0})  # sum 3
    test.update({"link5": 0.0, "link6": 5.0})  # link 6 falls behind: back to 0
    assert test.update({"link5": 3.0, "link6": 0.0}) == "link5"  # 3 again, not 6


def test_the_link_out_of_reach_and_reset():
    test = LinkSwitchTest(100.0)
    test.update({"link3": 0.0, "link4": 1.0})
    # the held link has no admissible point any more: the cheapest of the others
    assert test.update({"link4": 3.0, "link5": 2.0}) == "link5"
    test.reset()
    assert test.link is None
    assert test.update({"link4": 1.0, "link5": 2.0}) == "link4"


def test_threshold_zero_is_the_cheapest_link_every_time():
    rng = np.random.default_rng(0)
    test = LinkSwitchTest(0.0)
    names = ("link3", "link4", "link5")
    for _ in range(200):
        costs = dict(zip(names, rng.random(3).tolist(), strict=True))
        assert test.update(costs) == min(costs, key=costs.__getitem__)


def test_bad_input():
    with pytest.raises(InputError, match="threshold"):
        LinkSwitchTest(-1.0)
    with pytest.raises(InputError, match="threshold"):
        LinkSwitchTest(float("nan"))
    test = LinkSwitchTest(1.0)
    with pytest.raises(InputError, match="at least one link"):
        test.update({})
    with pytest.raises(InputError, match="cost of link4 must be finite"):
        test.update({"link3": 1.0, "link4": float("inf")})
