"""LinkPusher's scripted spring target: approach, shove to ``depth``, hold (``hold_depth``),
withdraw, in the MuJoCo world."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

import coexist  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from coexist.robot import load_description
from coexist.sim.pushers import LinkPusher, PusherSpec, Waypoint
from coexist.sim.scenario import PushConfig
from coexist.sim.world import World

PARK = np.array([-0.3, -1.0, 0.65])


def _on_link3(spec: PusherSpec, **push: Any) -> tuple[LinkPusher, World]:
    """``spec`` pushing link 3 along +y from 1.5 s (``push``: the rest of its PushConfig), in
    the LWR4+ world."""
    config = PushConfig(
        link="link3", start=0.0, contact=1.5, point=(0.0, 0.0, 0.07), direction=(0, 1, 0), **push
    )
    pusher = LinkPusher(spec, PARK, [config])
    world = World(load_description("lwr4p"), build_extra=pusher.build)
    pusher.attach(world)
    return pusher, world


def _targets(hold_depth: float | None) -> tuple[LinkPusher, World, dict[float, np.ndarray]]:
    spec = PusherSpec("box", "box", (0.07, 0.07, 0.07), (Waypoint(0.0, PARK),), axis=(0, 0, 1))
    pusher, world = _on_link3(spec, release=4.0, end=5.0, depth=0.16, hold_depth=hold_depth)
    out = {}
    for t in (0.0, 1.5, 2.0, 2.5, 3.9, 4.3, 5.5):
        world.data.time = t
        out[t] = pusher.target_at(world)[0]
    return pusher, world, out


@pytest.mark.parametrize("hold_depth", [None, 0.0, 0.05])
def test_shove_then_hold(hold_depth: float | None) -> None:
    pusher, world, tg = _targets(hold_depth)
    T = world.link_pose("link3")
    p = T[:3, :3] @ np.array([0.0, 0.0, 0.07]) + T[:3, 3]
    d = np.array([0.0, 1.0, 0.0])
    lead = pusher.extent(d)
    assert lead == pytest.approx(0.07)  # the box's half-extent along the push
    np.testing.assert_allclose(tg[0.0], PARK, atol=1e-12)  # leaves the parking place
    np.testing.assert_allclose(tg[1.5], p - d * lead, atol=1e-9)  # its face at the link point
    np.testing.assert_allclose(tg[2.0], p + d * (0.16 - lead), atol=1e-9)  # the shove
    held = 0.16 if hold_depth is None else hold_depth
    for t in (2.5, 3.9):  # held until release
        np.testing.assert_allclose(tg[t], p + d * (held - lead), atol=1e-9)
    assert (tg[4.3] - p) @ d < -lead - pusher.standoff  # withdrawn along the push, back past
    np.testing.assert_allclose(tg[5.5], PARK, atol=1e-12)  # parked once the push is over


@pytest.mark.parametrize("mu", [0.1, 0.5])
def test_contact_has_the_pushers_friction(mu: float) -> None:
    # MuJoCo mixes two geoms' frictions by their maximum (the robot's is 1) and averages their
    # time constants unless priorities differ: the pusher's must be the ones in force
    spec = PusherSpec(
        "hand",
        "capsule",
        (0.045, 0.12),
        (Waypoint(0.0, PARK),),
        axis=(0, 1, 0),
        friction=mu,
        contact_timeconst=0.04,
    )
    pusher, world = _on_link3(spec, release=3.0, depth=0.1)
    gid = world.model.geom(pusher.geom_name).id
    seen = []
    while world.data.time < 2.5:
        world.step_control_period()
        d = world.data
        for i in range(d.ncon):
            c = d.contact[i]
            if gid in (c.geom1, c.geom2):
                seen.append((float(c.friction[0]), float(c.solref[0])))
    assert seen, "the pusher never touched the arm"
    np.testing.assert_allclose(seen, [(mu, 0.04)] * len(seen))
