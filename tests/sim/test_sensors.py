"""The simulated Kinect V2: MuJoCo's depth agrees with coexist's rasteriser pixel for pixel
(camera model), the noise model's statistics, timestamps at 30 Hz."""

from __future__ import annotations

import numpy as np
import pytest

import coexist  # noqa: F401  (MUJOCO_GL before mujoco)
from coexist.depth.virtual import VirtualRenderer
from coexist.robot import load_description
from coexist.sim.sensors import KinectNoise, SimulatedKinect
from coexist.sim.world import World


@pytest.fixture(scope="module")
def world() -> World:
    return World(load_description("lwr4p"), q0=np.array([0.3, 0.6, 0.0, -1.0, 0.2, 0.5, 0.0]))


def test_mujoco_depth_matches_our_rasteriser(world: World) -> None:
    import mujoco

    q = world.joint_state().q
    with SimulatedKinect(world, noise=KinectNoise.off()) as k:
        opt = mujoco.MjvOption()
        opt.geomgroup[0] = opt.geomgroup[2] = 0  # robot only (group 1)
        d = k._renderer.depth(world.data, k.camera.name, opt)
    v = VirtualRenderer(world.robot, padding=0.0, cell=0.0).render(q, world.cameras[0])
    mj, ours = d < 4.0, np.isfinite(v.depth)
    assert ours.sum() > 1000
    assert (mj ^ ours).sum() <= 0.002 * ours.sum()  # same pixels (principal point, focal)
    both = mj & ours
    assert np.percentile(np.abs(d[both] - v.depth[both]), 99) < 1e-3


def test_static_scene_rendered_once_gives_the_whole_render(world: World) -> None:
    """Renderer.depth with the floor and table rendered once per camera and option: the
    nearer of that and each frame's other geoms is the whole render, bit for bit, as the
    robot moves, with the robot hidden, and a pusher in view; a camera that is not fixed in
    the world is rendered whole."""
    import mujoco

    from coexist.sim.pushers import PusherSpec, Waypoint, build_pushers
    from coexist.sim.render import STATIC_GROUP, Renderer

    cam = world.cameras[0]
    k = cam.intrinsics
    pushers, build = build_pushers(
        [PusherSpec("hand", "capsule", (0.05, 0.1), (Waypoint(0.0, (0.3, -0.35, 0.5)),))]
    )
    with World(world.robot.description, build_extra=build, q0=world.joint_state().q) as w:
        for p in pushers:
            p.attach(w)
        m = w.model
        static = np.flatnonzero(m.geom_group == STATIC_GROUP)
        assert {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in static} == {
            "floor",
            "table",
        }
        hide_robot = mujoco.MjvOption()
        hide_robot.geomgroup[1] = 0
        with (
            Renderer(m, k.width, k.height, samples=0) as fast,
            Renderer(m, k.width, k.height, samples=0, cache_static=False) as whole,
        ):
            assert fast._cache_static and not whole._cache_static
            rng = np.random.default_rng(0)
            for i in range(4):
                w.reset(world.joint_state().q + rng.uniform(-0.3, 0.3, 7))
                for opt in (None, hide_robot):
                    got = fast.depth(w.data, cam.name, opt)
                    want = whole.depth(w.data, cam.name, opt)
                    np.testing.assert_array_equal(got, want, err_msg=f"state {i}, {opt}")
                    assert np.any(want < 3.0) and np.any(want > 3.5)  # near things and floor
            assert len(fast._static) == 2  # one static render per option
            # a camera on a moving body: no cache
            m.cam_bodyid[m.camera(cam.name).id] = m.body("robot/joint7").id
            assert fast._static_key(cam.name, None) is None
            m.cam_bodyid[m.camera(cam.name).id] = 0


def test_depth_read_back_is_mujocos(world: World, monkeypatch: pytest.MonkeyPatch) -> None:
    """Renderer.depth's one-pass conversion of the depth buffer (numba, and its NumPy twin)
    gives mujoco.Renderer.render's depth image bit for bit."""
    from coexist.sim import render as render_mod
    from coexist.sim.render import Renderer

    cam = world.cameras[0]
    with Renderer(world.model, cam.intrinsics.width, cam.intrinsics.height) as r:
        assert r._fast_depth  # this MuJoCo has what the fast path drives
        fast = r.depth(world.data, cam.name)
        r._r.enable_depth_rendering()
        r._r.update_scene(world.data, camera=cam.name)
        reference = r._r.render().astype(np.float32)
        r._r.disable_depth_rendering()
        monkeypatch.setattr(render_mod, "optional_module", lambda name: None)
        plain = r.depth(world.data, cam.name)
        # without the private members (another MuJoCo version): render() itself
        monkeypatch.setattr(r, "_fast_depth", False)
        public = r.depth(world.data, cam.name)
    assert np.isfinite(reference).all() and np.mean(reference < 4.0) > 0.1  # table, robot
    for img in (fast, plain, public):
        assert img.dtype == np.float32 and img.shape == reference.shape
        np.testing.assert_array_equal(img, reference)


def test_depth_needs_no_multisampling(world: World) -> None:
    """A renderer made with samples=0 (the depth cameras') gives the multisampled depth image,
    edges aside, and leaves the model's own setting as it was."""
    from coexist.errors import RenderError
    from coexist.sim.render import Renderer

    cam = world.cameras[0]
    k = cam.intrinsics
    before = int(world.model.vis.quality.offsamples)
    with (
        Renderer(world.model, k.width, k.height) as ms,
        Renderer(world.model, k.width, k.height, samples=0) as single,
    ):
        a, b = ms.depth(world.data, cam.name), single.depth(world.data, cam.name)
    assert int(world.model.vis.quality.offsamples) == before == 4
    near = a < 4.0  # the robot and the table
    assert near.mean() > 0.1
    assert np.mean(np.abs(a - b) > 1e-3) <= 0.005  # (here: identical)
    with pytest.raises(RenderError, match="samples"):
        Renderer(world.model, k.width, k.height, samples=-1)


def test_noise_statistics_range_and_quantisation(world: World) -> None:
    with SimulatedKinect(world, seed=3) as k:
        exact = k.exact_depth()
        near, far = k.camera.intrinsics.near, k.camera.intrinsics.far
        frames = [k.capture().depth for _ in range(8)]
    inr = (exact >= near) & (exact <= far)
    assert all(np.all(f[~inr] == 0) for f in frames)  # out of range -> 0
    f = frames[0]
    valid = f > 0
    np.testing.assert_allclose(f[valid] * 1000, np.rint(f[valid] * 1000), atol=2e-3)  # 1 mm
    # Gaussian noise of sigma0 + sigma2 z^2 on flat, non-edge pixels
    stack = np.stack(frames)
    good = inr & np.all(stack > 0, axis=0)
    pad = np.pad(exact, 1, mode="edge")
    flat = (
        np.max(
            np.abs(
                np.stack([pad[:-2, 1:-1], pad[2:, 1:-1], pad[1:-1, :-2], pad[1:-1, 2:]]) - exact
            ),
            axis=0,
        )
        < 0.01
    )
    sel = good & flat & (exact > 2.0) & (exact < 2.6)
    err = (stack[:, sel] - exact[sel]).ravel()
    z = float(np.median(exact[sel]))
    want = 0.0015 + 0.0015 * z * z
    assert np.std(err) == pytest.approx(want, rel=0.1)
    missing = 1 - np.mean(stack[:, inr & flat] > 0)
    assert 0.0005 < missing < 0.01
    # seedable
    with SimulatedKinect(world, seed=3) as a, SimulatedKinect(world, seed=3) as b:
        np.testing.assert_array_equal(a.capture().depth, b.capture().depth)


def test_frames_at_30_hz_with_timestamps(world: World) -> None:
    world.reset(world.joint_state().q)
    with SimulatedKinect(world, noise=KinectNoise.off()) as k:
        times = []
        for _ in range(200):  # 200 control periods of 5 ms = 1 s
            f = k.poll()
            if f is not None:
                times.append(f.t)
                assert f.depth.dtype == np.float32 and f.camera.name == "kinect"
            world.step_control_period()
    assert len(times) == 30
    np.testing.assert_allclose(np.diff(times), 1 / 30, atol=0.005)


def test_noise_kernel_matches_numpy_reference(world: World) -> None:
    from coexist._optional import optional_module
    from coexist.sim.sensors import apply_noise_numpy, noise_draws, quantile_table

    kernels = optional_module("coexist.sim._noise_kernels")
    if kernels is None:
        pytest.skip("numba not installed")
    with SimulatedKinect(world, noise=KinectNoise.off()) as k:
        exact = k.exact_depth()
        near, far = k.camera.intrinsics.near, k.camera.intrinsics.far
    # plus a synthetic image with sharp edges and values out of range
    synth = np.full((60, 80), 2.0, np.float32)
    synth[10:40, 20:50] = 1.2
    synth[45:, :] = 9.0
    synth[:5, :5] = 0.0
    synth[25, 60] = np.nan  # beside in-range pixels: NaN is the largest jump, no edge
    synth[29, 70], synth[31, 70] = 2.5, 1.5  # equal jumps up and down: the first (up) wins
    rng = np.random.default_rng(7)
    for noise in (KinectNoise(), KinectNoise(flying=0.0, quantization=0.0), KinectNoise.off()):
        for d in (exact, synth):
            d32 = np.ascontiguousarray(d, np.float32)
            key = noise.frame_key(rng)
            params = noise._params(near, far)
            want = apply_noise_numpy(d32, *noise_draws(d32.shape, key), noise.enabled, *params)
            got = np.empty(d32.shape, np.float32)
            kernels.apply_noise(d32, np.uint64(key), quantile_table(), noise.enabled, *params, got)
            np.testing.assert_array_equal(got, want)
            assert got.dtype == np.float32
    # apply() takes one key from the generator; float64 input gives the same
    noise = KinectNoise()
    a = noise.apply(exact, near, far, np.random.default_rng(11))
    key = noise.frame_key(np.random.default_rng(11))
    want = apply_noise_numpy(exact, *noise_draws(exact.shape, key), True, *noise._params(near, far))
    np.testing.assert_array_equal(a, want)
    np.testing.assert_array_equal(
        noise.apply(exact.astype(np.float64), near, far, np.random.default_rng(11)), a
    )
    # edge pixels: some fly (values strictly between the two sides), some are lost
    g = np.random.default_rng(3)
    outs = np.stack([noise.apply(synth, near, far, g) for _ in range(20)])
    col = outs[:, 25, 19:21].ravel()  # the left edge of the near box (1.2 m vs 2.0 m)
    assert np.any((col > 1.25) & (col < 1.95)) and np.any(col == 0)


def test_noise_draws_are_uniform_and_normal() -> None:
    """The counter-based draws: uniform in [0, 1), the normals' quantiles right to 2e-5, the
    four kinds of draw and neighbouring pixels uncorrelated, frames with other keys
    independent."""
    from scipy import stats

    from coexist.sim.sensors import noise_draws, normal_quantile, table_normal

    p = np.concatenate([np.linspace(1e-9, 1 - 1e-9, 20001), [1e-15, 0.02425, 0.5, 0.97575]])
    np.testing.assert_allclose(normal_quantile(p), stats.norm.ppf(p), rtol=2e-9, atol=1e-12)
    np.testing.assert_allclose(table_normal(p), stats.norm.ppf(p), rtol=0, atol=2e-5)
    u, mix, n, r = noise_draws((300, 400), 12345)
    for x in (u, mix, r):
        assert x.min() >= 0.0 and x.max() < 1.0
        assert stats.kstest(x.ravel(), "uniform").pvalue > 1e-3
    assert stats.kstest(n.ravel(), "norm").pvalue > 1e-3
    flat = np.stack([u.ravel(), mix.ravel(), n.ravel(), r.ravel(), np.roll(u, 1, axis=1).ravel()])
    corr = np.corrcoef(flat)
    assert np.abs(corr[~np.eye(5, dtype=bool)]).max() < 0.01  # 1/sqrt(120000) = 0.003
    other = noise_draws((300, 400), 12346)[2]
    assert abs(np.corrcoef(n.ravel(), other.ravel())[0, 1]) < 0.01


def test_sensor_benchmarks_are_registered() -> None:
    from coexist import bench

    figures, machine = bench.run(["sensor"])
    names = {f.name: f for f in figures}
    assert set(names) == {
        "sensor.depth_ms",
        "sensor.depth_whole_ms",
        "sensor.noise_ms",
        "sensor.noise_numpy_ms",
    }
    assert names["sensor.noise_ms"].reference == "sensor.noise_numpy_ms"
    assert all(np.all(f.samples > 0) for f in figures) and machine["cores"]


def test_world_benchmarks_are_registered() -> None:
    from coexist import bench

    figures, _ = bench.run(["world"])
    names = {f.name: f for f in figures}
    assert set(names) == {"world.step_us", "world.mj_step_us"}
    assert names["world.step_us"].reference == "world.mj_step_us"
    assert all(np.all(f.samples > 0) for f in figures)
