"""The demo run renders the Kinect's view offscreen (EGL) and writes its picture."""

from __future__ import annotations

import numpy as np

from coexist.cli import main


def test_demo_writes_picture_and_signals(tmp_path):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--duration", "0.5"]) == 0
    png, npz = out / "demo.png", out / "demo.npz"
    assert png.stat().st_size > 10_000
    data = np.load(npz)
    assert data["q"].shape == (100, 7) and np.isfinite(data["tau"]).all()


def test_demo_of_a_urdf_with_package_meshes_and_finger_joints(tmp_path, capsys):
    # the Panda's URDF as a user has it: package:// meshes, 7 arm and 2 finger joints
    from coexist.robot.panda import example_robot_data_dir

    share = example_robot_data_dir()
    urdf = str(share / "robots" / "panda_description" / "urdf" / "panda.urdf")
    argv = ["demo", "--robot", urdf, "--out", str(tmp_path / "d"), "--duration", "0.2"]
    assert main(argv) == 2  # its meshes are not found: said, with the option that finds them
    assert "--package-dir DIR" in capsys.readouterr().err
    assert main([*argv, "--package-dir", str(share.parent)]) == 0
    q = np.load(tmp_path / "d" / "demo.npz")["q"]
    assert q.shape == (40, 9) and np.isfinite(q).all()
    assert np.all((q[0, 7:] >= 0.0) & (q[0, 7:] <= 0.04))  # the fingers within their range


def test_kinect_depth_sees_the_robot():
    from coexist.robot import load_description
    from coexist.sim.render import Renderer
    from coexist.sim.world import World

    with World(load_description("lwr4p")) as w:
        cam = w.cameras[0]
        k = cam.intrinsics
        with Renderer(w.model, k.width, k.height) as r:
            depth = r.depth(w.data, cam.name)
        assert depth.shape == (424, 512) and depth.dtype == np.float32
        # the base of the robot projects to a pixel whose depth is the distance along the axis
        base_px = cam.project(np.array([[0.0, 0.0, 0.3]]))[0]
        u, v = int(round(base_px[0])), int(round(base_px[1]))
        assert 0 <= u < 512 and 0 <= v < 424
        # the link surface is in front of the axis point by at most the link radius (~7 cm)
        assert base_px[2] - 0.1 < depth[v, u] < base_px[2]
