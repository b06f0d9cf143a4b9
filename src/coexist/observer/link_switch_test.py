"""LinkSwitchTest: a contact's link changes only on sustained evidence (a CUSUM test).

Beyond the paper. Where two links explain the residual almost alike (a force through a joint's
axis does not move that joint; a link whose ``J_c^T`` loses rank, e.g. the LWR4+'s link 3 with
its three shoulder axes meeting in one point), the cheapest link of
:class:`~coexist.observer.ContactRefiner` flickers between them from one refinement to the next
on noise alone. A touch does not jump between links every few milliseconds, but it does slide
across a joint now and then, so a fixed cost for leaving a link (the refiner's
``switch_cost``) either lets the flicker through or holds a sliding touch on its old link.

This test keeps the contact on its link ``h`` and accumulates, for every other link ``l``, how
much cheaper ``l`` has been than ``h`` over the refinements since ``l`` last fell behind (Page's
cumulative sum, the refiner's costs being ``-2 log`` likelihoods)::

    S_l <- max(0, S_l + cost_h - cost_l)

and moves the contact to ``l`` once ``S_l`` exceeds ``threshold``: one refinement with a
clear lead, or a few with a small one, but not the noise's alternating small leads.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from coexist.errors import InputError


class LinkSwitchTest:
    """Which link a contact is on, changed only on sustained evidence (module docstring).

    Args:
        threshold: cumulative cost advantage [-] another link needs over the refinements since
            it last fell behind before the contact moves to it (the refiner's costs: whitened
            squared residual plus prior terms); 0: the cheapest link at every refinement.

    Raises:
        InputError: a negative or non-finite threshold.
    """

    def __init__(self, threshold: float) -> None:
        if not (math.isfinite(threshold) and threshold >= 0):
            raise InputError(f"threshold must be a finite number >= 0, got {threshold}")
        self.threshold = float(threshold)
        self.link: str | None = None
        self._lead: dict[str, float] = {}

    def reset(self) -> None:
        """Forget the contact (it is over): the next update starts from its cheapest link."""
        self.link = None
        self._lead.clear()

    def update(self, costs: Mapping[str, float]) -> str:
        """The contact's link after one refinement.

        Args:
            costs: the refinement's cheapest cost on each link that has an admissible point
                (:attr:`~coexist.observer.Refinement.link_costs`) [-].

        Raises:
            InputError: no link, or a non-finite cost.
        """
        if not costs:
            raise InputError("costs must name at least one link")
        for name, c in costs.items():
            if not math.isfinite(c):
                raise InputError(f"cost of {name} must be finite, got {c}")
        held = self.link
        if held is None or held not in costs:  # a new contact, or its link out of reach
            self.link = min(costs, key=costs.__getitem__)
            self._lead.clear()
            return self.link
        here = costs[held]
        lead = self._lead
        for name in list(lead):
            if name not in costs:
                lead[name] = 0.0
        for name, c in costs.items():
            if name != held:
                lead[name] = max(0.0, lead.get(name, 0.0) + here - c)
        if lead:
            best = max(lead, key=lead.__getitem__)
            if lead[best] > self.threshold:
                held = self.link = best
                lead.clear()
        return held
