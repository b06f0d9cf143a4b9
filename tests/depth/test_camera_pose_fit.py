"""fit_camera_pose against the simulator's true camera pose (depth frames with the Kinect's
noise, and robot masks), on real Panda images with their robot masks, and bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import coexist  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from coexist.cli import main
from coexist.depth.camera import Camera, look_at
from coexist.depth.camera_pose_fit import fit_camera_pose, load_pose_views, perturb_pose
from coexist.depth.frame import DepthFrame
from coexist.errors import InputError
from coexist.robot import load_description
from coexist.sim.sensors import SimulatedKinect
from coexist.sim.world import World
from conftest import real_path

# the initial pose's error, in the camera frame: a turn of 3.5 degrees about the optical centre
# (it moves the robot 13 cm at 2.2 m) and a shift of 5.4 cm
OFF = np.array([0.03, -0.05, 0.02, 0.03, -0.02, 0.04])


class _Views:
    """Four configurations of the LWR4+ seen by the World's Kinect (noise on) and the robot
    masks of the noise-free images."""

    def __init__(self) -> None:
        self.world = World(load_description("lwr4p"))
        self.true = self.world.cameras[0]
        kinect = SimulatedKinect(self.world, seed=3)
        rng = np.random.default_rng(0)
        self.qs, self.frames, self.masks = [], [], []
        for _ in range(4):
            q = self.world.robot.random_configuration(rng, 0.3)
            self.world.set_qpos(q)
            self.qs.append(q)
            self.frames.append(kinect.capture())
            scene = kinect.exact_depth(hide_robot=True)
            self.masks.append(kinect.exact_depth() < scene - 1e-3)  # where the robot is
        kinect.close()
        # a pivot at the optical centre: OFF is the error seen from the camera
        pose = perturb_pose(self.true.pose, OFF, np.zeros(3))
        self.guess = Camera(self.true.intrinsics, pose, self.true.name)


@pytest.fixture(scope="module")
def views() -> _Views:
    return _Views()


def test_depth_frames_recover_the_true_pose(views: _Views) -> None:
    fit = fit_camera_pose(views.world.robot, views.frames, views.qs, views.guess)
    dist, angle = fit.shift_from(views.true.pose)
    # measured here: 0.28 mm and 0.008 degrees off the true pose (two other starting errors of
    # 5.4-5.8 cm: 0.4-0.7 mm, 0.013-0.020 degrees), with the sensor's noise (sigma about 9 mm
    # at 2.2 m); from the noise-free images the fit is the true pose to 1e-5 m
    print(f"depth fit: {dist * 1e3:.2f} mm, {np.degrees(angle):.3f} deg, {fit.evaluations} evals")
    assert dist < 0.003 and np.degrees(angle) < 0.1
    assert fit.cost < fit.initial_cost
    # the residual that is left is the sensor's noise
    assert np.all((fit.depth_rms > 0.005) & (fit.depth_rms < 0.015))
    assert np.all(fit.iou > 0.95)


def test_robot_masks_recover_the_true_pose(views: _Views) -> None:
    fit = fit_camera_pose(views.world.robot, views.masks, views.qs, views.guess)
    dist, angle = fit.shift_from(views.true.pose)
    print(f"mask fit: {dist * 1e3:.2f} mm, {np.degrees(angle):.3f} deg, IoU {fit.iou}")
    # measured here: 0.48 mm, 0.010 degrees, IoU 0.9995-0.9998 (a silhouette tells the
    # distance along the optical axis less well than depth does)
    assert dist < 0.01 and np.degrees(angle) < 0.2
    assert np.all(fit.iou > 0.97)
    assert np.all(np.isnan(fit.depth_rms))


def test_real_panda_masks() -> None:
    # EasyHeC's Franka example (../shared/real/panda_rgb_masks): RGB frames with robot masks and
    # the joint angles, and a rough guess of the camera pose (a hand-made one, 0.6 m and 33
    # degrees from where the fit ends). Only frames 0 and 1 are used: the other eight masks do
    # not show the configuration of the same index (at a pose fitted to frames 0 and 1, each
    # of their configurations' silhouettes overlaps another index's mask better, IoU 0.75-0.8,
    # than its own, 0.5-0.65), so the folder's pairing holds for those two only
    folder = real_path("panda_rgb_masks")
    views = load_pose_views(folder, 7, frames=["000000", "000001"])
    assert views.names == ("000000", "000001") and views.intrinsics.shape == (480, 640)
    camera_from_base = np.array(
        [
            [0.93969262, 0.34202009, 0.0, -0.64085639],
            [0.17101002, -0.46984622, -0.86602539, 0.49582830],
            [-0.29619810, 0.81379771, -0.49999991, 1.24120010],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )
    guess = Camera(views.intrinsics, np.linalg.inv(camera_from_base), "rgb")
    masks, qs = views.observations, views.qs
    fit = fit_camera_pose(load_description("panda_hand"), masks, qs, guess)
    # measured here: IoU 0.25 and 0.27 at the guess, 0.84 and 0.88 fitted (the masks' edges
    # are a segmentation's, the model the URDF's visual meshes)
    print(
        f"real Panda masks: IoU {np.round(fit.iou, 3)}, cost {fit.initial_cost:.3f} -> "
        f"{fit.cost:.3f}"
    )
    assert fit.initial_cost > 0.6
    assert np.all(fit.iou > 0.8)


def test_bad_input(views: _Views) -> None:
    r, f, m, q, g = views.world.robot, views.frames, views.masks, views.qs, views.guess
    with pytest.raises(InputError, match="one configuration per observation"):
        fit_camera_pose(r, f, q[:3], g)
    with pytest.raises(InputError, match="one configuration per observation"):
        fit_camera_pose(r, [], [], g)
    with pytest.raises(InputError, match="mask must have the image's shape"):
        fit_camera_pose(r, [m[0][:, :-1]], q[:1], g)
    with pytest.raises(InputError, match="bool or 0/1"):
        fit_camera_pose(r, [m[0] * 2.0], q[:1], g)
    other = Camera(g.intrinsics.scaled(256, 212), g.pose, g.name)
    small = DepthFrame(0.0, np.ones((212, 256), np.float32), other)
    with pytest.raises(InputError, match="intrinsics"):
        fit_camera_pose(r, [small], q[:1], g)
    bad_q = q[0].copy()
    bad_q[2] = np.nan
    with pytest.raises(InputError):
        fit_camera_pose(r, f[:1], [bad_q], g)
    away = Camera(g.intrinsics, look_at([0.0, 3.0, 1.0], [0.0, 6.0, 1.0]), g.name)
    with pytest.raises(InputError, match="out of sight"):
        fit_camera_pose(r, f[:1], q[:1], away)
    with pytest.raises(InputError, match="coexist Camera"):
        fit_camera_pose(r, f[:1], q[:1], g.pose)  # type: ignore[arg-type]
    for kwargs in ({"depth_tol": 0.0}, {"levels": [4, 0]}, {"step": (0.0, 0.1)}):
        with pytest.raises(InputError):
            fit_camera_pose(r, f[:1], q[:1], g, **kwargs)  # type: ignore[arg-type]


def test_fit_camera_command_on_a_folder_of_depth_images(
    views: _Views, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from PIL import Image

    k = views.true.intrinsics
    for sub in ("qpos", "depth"):
        (tmp_path / sub).mkdir()
    for i, (q, f) in enumerate(zip(views.qs, views.frames, strict=True)):
        np.savetxt(tmp_path / "qpos" / f"{i:03d}.txt", q)
        mm = np.rint(f.depth * 1000.0).astype(np.uint16)  # the Kinect's native unit
        Image.fromarray(mm).save(tmp_path / "depth" / f"{i:03d}.png")
    np.savetxt(tmp_path / "K.txt", k.matrix)
    np.savetxt(tmp_path / "guess.txt", np.linalg.inv(views.guess.pose))
    out = tmp_path / "fit.json"
    argv = ["fit-camera", str(tmp_path), "--robot", "lwr4p", "--pose", str(tmp_path / "guess.txt")]
    rc = main([*argv, "--camera-from-base", "--frames", "000,001", "--json", str(out)])
    assert rc == 0
    res = json.loads(out.read_text())
    assert res["views"] == ["000", "001"]
    fit_pose = np.array(res["pose"])
    assert np.linalg.norm(fit_pose[:3, 3] - views.true.pose[:3, 3]) < 0.005
    assert np.allclose(np.array(res["camera_from_base"]) @ fit_pose, np.eye(4), atol=1e-9)
    assert all(0.005 < r < 0.015 for r in res["depth_rms_m"])
    # bad folders and files: exit code 2 and a message, no traceback
    assert main(["fit-camera", str(tmp_path / "none"), "--robot", "lwr4p", "--pose", "x"]) == 2
    assert main([*argv[:-1], str(tmp_path / "no_pose.txt")]) == 2
    assert main([*argv, "--frames", "007"]) == 2
    assert main([*argv, "--kind", "mask"]) == 2  # there is no mask/ folder
    # joint angles written in degrees: said, not fitted ("out of sight" at best)
    np.savetxt(tmp_path / "qpos" / "001.txt", np.degrees(views.qs[1]))
    assert main([*argv, "--frames", "000,001"]) == 2
    assert "at view 001" in capsys.readouterr().err


def test_load_pose_views_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="not a folder"):
        load_pose_views(tmp_path / "none", 7)
    (tmp_path / "qpos").mkdir()
    with pytest.raises(InputError, match="no mask/ folder"):
        load_pose_views(tmp_path, 7)
    (tmp_path / "mask").mkdir()
    with pytest.raises(InputError, match="no name has both"):
        load_pose_views(tmp_path, 7)
    np.savetxt(tmp_path / "qpos" / "a.txt", np.zeros(5))
    np.save(tmp_path / "mask" / "a.npy", np.ones((4, 6), bool))
    with pytest.raises(InputError, match="camera matrix"):
        load_pose_views(tmp_path, 7)
    np.savetxt(tmp_path / "K.txt", np.eye(3))
    with pytest.raises(InputError, match="5 values, the robot has 7"):
        load_pose_views(tmp_path, 7)
    views = load_pose_views(tmp_path, 5)
    assert views.intrinsics.shape == (4, 6) and views.observations[0].dtype == np.bool_
    np.savetxt(tmp_path / "qpos" / "b.txt", np.zeros(5))
    np.save(tmp_path / "mask" / "b.npy", np.ones((4, 5), bool))
    with pytest.raises(InputError, match="mask/b: 5x4 px, but mask/a is 6x4"):
        load_pose_views(tmp_path, 5)
    (tmp_path / "depth").mkdir()
    np.save(tmp_path / "depth" / "a.npy", np.ones((4, 6), np.int8))
    with pytest.raises(InputError, match="depth/a: .* has dtype int8"):
        load_pose_views(tmp_path, 5, ["a"], "depth")
    np.savetxt(tmp_path / "qpos" / "a.txt", [0.0, np.nan, 0.0, 0.0, 0.0])
    with pytest.raises(InputError, match="a.txt: joint angles not finite"):
        load_pose_views(tmp_path, 5, ["a"])


def test_perturb_pose_turns_about_the_pivot() -> None:
    from coexist.depth.camera_pose_fit import pose_distance

    pose = look_at([2.0, 0.5, 1.0], [0.0, 0.0, 0.5])
    pivot = np.array([0.1, -0.05, 2.0])  # a point 2 m in front of the camera, camera frame
    moved = perturb_pose(pose, np.array([0.02, -0.03, 0.01, 0.0, 0.0, 0.0]), pivot)
    # the pivot's world point stays where it was; the camera itself moves and turns
    world = pose[:3, :3] @ pivot + pose[:3, 3]
    np.testing.assert_allclose(moved[:3, :3] @ pivot + moved[:3, 3], world, atol=1e-12)
    dist, angle = pose_distance(moved, pose)
    assert angle == pytest.approx(np.linalg.norm([0.02, -0.03, 0.01]), rel=1e-9)
    assert dist > 0.05  # a turn about a point 2 m away moves the optical centre
    shifted = perturb_pose(pose, np.array([0.0, 0.0, 0.0, 0.01, 0.0, 0.0]))
    np.testing.assert_allclose(shifted[:3, 3], pose[:3, 3] + 0.01 * pose[:3, 0], atol=1e-12)
    with pytest.raises(InputError, match="6 finite numbers"):
        perturb_pose(pose, np.zeros(5))
    with pytest.raises(InputError, match=r"\(4, 4\)"):
        perturb_pose(pose[:3], np.zeros(6))
