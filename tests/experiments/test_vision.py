"""The runner's vision pipeline: one worker per camera, results in camera order, each camera's
frames independent of the others'."""

from __future__ import annotations

import numpy as np
import pytest

from coexist.depth.camera import Camera, look_at
from coexist.depth.filter import Label
from coexist.errors import SimulationError
from coexist.experiments.vision import VisionPipeline
from coexist.robot import load_description
from coexist.sim.sensors import KinectNoise
from coexist.sim.world import World, WorldConfig


def _frames(
    world: World, cams: list[Camera], seed: int, q: np.ndarray, warm_up: bool = False
) -> list[list]:
    desc = world.robot.description
    out = []
    with VisionPipeline(
        world.model,
        desc,
        world.robot.base_pose,
        cams,
        30.0,
        KinectNoise(),
        seed,
        0.03,
        None,
        warm_up_q=q if warm_up else None,
    ) as vp:
        assert all(s > 0 for s in vp.warm_up_seconds) == warm_up
        for k in range(12):  # 60 ms: two captures, the first handed over after 33 ms
            t = 0.005 * k
            got = vp.poll(t, world.data, q)
            if got:
                out.append(got)
    return out


def test_each_camera_on_its_own_worker_gives_what_it_gives_alone() -> None:
    desc = load_description("lwr4p")
    a = WorldConfig().default_camera()
    b = Camera(a.intrinsics, look_at([1.6, 1.4, 1.0], [-0.2, 0.0, 0.5]), "kinect2")
    q = np.array([0.3, 0.6, 0.0, -1.0, 0.2, 0.5, 0.0])
    with World(desc, cameras=[a, b], q0=q) as world:
        both = _frames(world, [a, b], 4, q)
        alone_a = _frames(world, [a], 4, q)
        # camera i of a pipeline draws from seed + i; a warm-up frame leaves the frames as
        # they are (it draws its noise from a stream of its own)
        alone_b = _frames(world, [b], 5, q, warm_up=True)
    assert len(both) == len(alone_a) == len(alone_b) >= 1
    for pair, fa, fb in zip(both, alone_a, alone_b, strict=True):
        assert [f.camera.name for f in pair] == ["kinect", "kinect2"]
        for got, want in ((pair[0], fa[0]), (pair[1], fb[0])):
            np.testing.assert_array_equal(got.depth, want.depth)
            np.testing.assert_array_equal(got.labels, want.labels)
            assert (got.labels == Label.ROBOT).sum() > 500  # the robot is in both views


def test_a_warm_up_that_fails_is_reported_when_the_pipeline_is_made() -> None:
    desc = load_description("lwr4p")
    with World(desc) as world:
        with pytest.raises(SimulationError, match="vision worker failed to start"):
            VisionPipeline(
                world.model,
                desc,
                world.robot.base_pose,
                world.cameras,
                30.0,
                KinectNoise(),
                0,
                0.03,
                None,
                warm_up_q=np.zeros(3),  # the arm has 7 joints
            )
