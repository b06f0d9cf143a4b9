"""localize_views and ``coexist localize``: contact points in a folder of recorded depth frames
(the simulated Kinect's, written as a user's camera would: uint16 mm PNGs, joint angles, K.txt)
against MuJoCo's contacts, and bad input."""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

import coexist  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from coexist.cli import main
from coexist.depth.camera import Camera, look_at
from coexist.depth.camera_pose_fit import load_pose_views
from coexist.depth.localizer import ContactLocalizer
from coexist.depth.recorded_views import localize_views
from coexist.errors import InputError
from coexist.robot import load_description
from coexist.sim.sensors import SimulatedKinect
from coexist.sim.world import (
    OBSTACLE_CONAFFINITY,
    OBSTACLE_CONTYPE,
    ContactTruth,
    World,
    WorldConfig,
)

Q = np.array([0.3, 0.6, 0.0, -1.0, 0.2, 0.5, 0.0])  # [rad]
V = np.array([0.4, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0])  # the logged motion [rad/s]
T0 = 1000.0  # the log's clock at its start [s]
#: each frame's time [s], between the log's 5 ms samples (where the nearest sample is 1.25 ms
#: off: 0.5 mrad at 0.4 rad/s)
TIMES = {"bg0": T0 + 0.10125, "bg1": T0 + 0.70125, "free": T0 + 0.40125, "touch": T0 + 0.20125}


def _q(t: float) -> np.ndarray:
    """The logged configuration at time ``t`` [s]: a straight joint-space line."""
    return Q + (t - T0) * V


def _hand(spec: mujoco.MjSpec) -> None:
    b = spec.worldbody.add_body(name="hand", pos=[5, 5, 5], mocap=True)  # out of sight
    b.add_geom(
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        size=[0.04, 0.06, 0],
        contype=OBSTACLE_CONTYPE,
        conaffinity=OBSTACLE_CONAFFINITY,
    )


class _Folder:
    """Frames of the LWR4+ (noise on) written to a folder: ``bg0``, ``bg1`` (no obstacle, two
    postures), ``free`` (no obstacle) and ``touch`` (the hand pressed on link 4), taken at
    ``TIMES`` while the robot moved as ``_q``, with each frame's angles in ``qpos/``, its
    time in ``times.txt`` and the joint log (200 Hz) in ``log.npz``. A second Kinect, beside
    the robot, writes the same frames to ``root2``."""

    def __init__(self, root: Path, root2: Path) -> None:
        from PIL import Image

        self.root, self.root2 = root, root2
        for r in (root, root2):
            for sub in ("qpos", "depth"):
                (r / sub).mkdir()
        base = WorldConfig().default_camera()
        cams = [
            Camera(base.intrinsics, base.pose, "kinect"),
            Camera(base.intrinsics, look_at([1.6, 1.4, 1.0], [-0.2, 0.0, 0.5]), "kinect2"),
        ]
        world = World(load_description("lwr4p"), cameras=cams, build_extra=_hand, q0=Q)
        try:
            with (
                SimulatedKinect(world, "kinect", seed=2) as kinect,
                SimulatedKinect(world, "kinect2", seed=3) as kinect2,
            ):
                self.camera, self.camera2 = kinect.camera, kinect2.camera

                def save(name: str, q: np.ndarray) -> None:
                    world.set_qpos(q)
                    for r, k in ((root, kinect), (root2, kinect2)):
                        mm = np.rint(k.capture().depth * 1000.0).astype(np.uint16)
                        Image.fromarray(mm).save(r / "depth" / f"{name}.png")
                        np.savetxt(r / "qpos" / f"{name}.txt", q)

                for name in ("bg0", "bg1", "free"):
                    save(name, _q(TIMES[name]))
                qt = _q(TIMES["touch"])
                T = world.robot.link_pose(qt, "link4")
                side = np.cross(T[:3, 2], kinect.camera.pose[:3, 3] - T[:3, 3])
                side /= np.linalg.norm(side)
                world.data.mocap_pos[0] = T[:3, 3] + T[:3, :3] @ [0, 0, 0.1] + side * 0.158
                quat = np.zeros(4)
                mujoco.mju_quatZ2Vec(quat, side)
                world.data.mocap_quat[0] = quat
                save("touch", qt)
                self.truth: list[ContactTruth] = world.contacts()
        finally:
            world.close()
        for r, c in ((root, self.camera), (root2, self.camera2)):
            np.savetxt(r / "K.txt", c.intrinsics.matrix)
            np.savetxt(r / "pose.txt", c.pose)
        np.savetxt(root / "camera_from_base.txt", np.linalg.inv(self.camera.pose))
        (root / "times.txt").write_text("".join(f"{n} {t!r}\n" for n, t in TIMES.items()))
        t = T0 + np.arange(0.0, 1.0, 0.005)
        np.savez(root / "log.npz", t=t, q=np.array([_q(ti) for ti in t]))


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> _Folder:
    return _Folder(tmp_path_factory.mktemp("views"), tmp_path_factory.mktemp("views2"))


def test_localize_command_finds_the_touch(folder: _Folder, tmp_path: Path) -> None:
    assert folder.truth and {t.link for t in folder.truth} == {"link4"}
    out = tmp_path / "loc.json"
    argv = ["localize", str(folder.root), "--robot", "lwr4p"]
    pose = ["--pose", str(folder.root / "pose.txt")]
    png = tmp_path / "loc.png"
    bg = ["--background", "bg0,bg1"]
    assert main([*argv, *pose, *bg, "--json", str(out), "--plot", str(png)]) == 0
    assert png.stat().st_size > 10_000  # a panel per frame
    res = json.loads(out.read_text())
    frames = {f["name"]: f for f in res["frames"]}
    assert list(frames) == ["free", "touch"]  # the background views are not localised
    assert frames["free"]["points"] == []
    assert frames["free"]["status"] == "no obstacle near the candidate links"
    touch = frames["touch"]["points"][0]
    assert touch["link"] == "link4"
    err = min(np.linalg.norm(np.array(touch["position_m"]) - t.position) for t in folder.truth)
    assert err < 0.02  # [m]; measured 1.1 cm (the example's in-memory frame: the same bar)
    assert touch["distance_m"] == 0.0  # the hand is inside the padding
    # the inverse pose file with --camera-from-base, and no tie-break: the same answer
    out2 = tmp_path / "inv.json"
    inv = ["--pose", str(folder.root / "camera_from_base.txt"), "--camera-from-base"]
    inv += ["--tie-padding", "-1"]
    assert main([*argv, *inv, "--frames", "touch", "--json", str(out2)]) == 0
    again = json.loads(out2.read_text())["frames"][0]["points"][0]
    assert again["link"] == "link4"
    np.testing.assert_allclose(again["position_m"], touch["position_m"], atol=0.005)


def test_localize_views_gives_the_point_and_its_jacobian(folder: _Folder) -> None:
    robot = load_description("lwr4p")
    views = load_pose_views(folder.root, 7, ["touch"], "depth")
    loc = ContactLocalizer(robot)
    (r,) = localize_views(loc, views, folder.camera.pose)
    qt = np.loadtxt(folder.root / "qpos" / "touch.txt")
    assert r.name == "touch" and np.array_equal(r.q, qt) and r.frames[0].t == 0.0  # no times
    c = r.result.contact
    assert c is not None and c.link == "link4"
    assert np.allclose(c.jacobian, loc.robot.contact_jacobian(qt, "link4", c.position))


def test_localize_with_a_joint_log_takes_the_angles_at_each_frames_time(
    folder: _Folder, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # no qpos/: the log's angles at each frame's time, interpolated between its samples
    logged = tmp_path / "views"
    logged.mkdir()
    for f in ("depth", "K.txt", "times.txt", "pose.txt"):
        (logged / f).symlink_to(folder.root / f)
    out = tmp_path / "log.json"
    argv = ["localize", str(logged), "--robot", "lwr4p", "--pose", str(logged / "pose.txt")]
    log = ["--log", str(folder.root / "log.npz")]
    assert main([*argv, *log, "--background", "bg0,bg1", "--json", str(out)]) == 0
    frames = {f["name"]: f for f in json.loads(out.read_text())["frames"]}
    for name in ("free", "touch"):
        np.testing.assert_allclose(frames[name]["q_rad"], _q(TIMES[name]), atol=1e-12)
    touch = frames["touch"]["points"][0]
    assert touch["link"] == "link4"
    err = min(np.linalg.norm(np.array(touch["position_m"]) - t.position) for t in folder.truth)
    assert err < 0.02
    assert frames["free"]["points"] == []
    # a frame outside the log: said, with the frame's name and time
    (tmp_path / "late.txt").write_text(f"touch {T0 + 5.0}\n")
    assert main([*argv, *log, "--times", str(tmp_path / "late.txt")]) == 2
    assert "view touch at t = 1005.0 s" in capsys.readouterr().err
    (tmp_path / "bad.txt").write_text("touch soon\n")
    assert main([*argv, *log, "--times", str(tmp_path / "bad.txt")]) == 2
    assert "bad.txt:1: expected '<name> <t [s]>'" in capsys.readouterr().err
    (tmp_path / "twice.txt").write_text("touch 1000.2\n# again\ntouch 1000.3\n")
    assert main([*argv, *log, "--times", str(tmp_path / "twice.txt")]) == 2
    assert "twice.txt:3: touch has a time already (1000.2 s)" in capsys.readouterr().err
    assert main([*argv]) == 2  # neither qpos/ nor a log
    assert main([*argv, "--log", str(tmp_path / "none.npz")]) == 2
    # fit-camera reads the same folder and log: the pose from 2 cm and 0.8 degrees off
    from coexist.depth.camera_pose_fit import perturb_pose

    guess = perturb_pose(folder.camera.pose, np.array([0.01, -0.01, 0.0, 0.02, 0.0, 0.0]))
    np.savetxt(tmp_path / "guess.txt", guess)
    fit = tmp_path / "fit.json"
    fit_argv = [
        "fit-camera",
        str(logged),
        "--robot",
        "lwr4p",
        "--pose",
        str(tmp_path / "guess.txt"),
    ]
    assert main([*fit_argv, *log, "--frames", "bg0,bg1", "--json", str(fit)]) == 0
    pose = np.array(json.loads(fit.read_text())["pose"])
    assert np.linalg.norm(pose[:3, 3] - folder.camera.pose[:3, 3]) < 0.005  # [m]


def test_localize_bad_input(folder: _Folder, tmp_path: Path) -> None:
    robot = load_description("lwr4p")
    views = load_pose_views(folder.root, 7, kind="depth")
    loc = ContactLocalizer(robot)
    with pytest.raises(InputError, match="not among camera camera's views: bg0, bg1, free, t"):
        localize_views(loc, views, folder.camera.pose, ["nope"])
    with pytest.raises(InputError, match="no view is left to localise: every one is a backg"):
        localize_views(loc, views, folder.camera.pose, list(views.names))
    bent = folder.camera.pose.copy()
    bent[0, 0] = 2.0
    with pytest.raises(InputError, match="not a rigid transform"):
        localize_views(loc, views, bent)
    masks = views._replace(observations=tuple(o.depth > 0 for o in views.observations))  # type: ignore[union-attr]
    with pytest.raises(InputError, match="depth views are needed"):
        localize_views(loc, masks, folder.camera.pose)
    argv = ["localize", str(folder.root), "--robot", "lwr4p"]
    pose = ["--pose", str(folder.root / "pose.txt")]
    for bad in (
        ["--links", "link9"],  # lists the links
        ["--padding", "-0.01"],
        ["--padding", "nan"],
        ["--rho", "0"],
        ["--frames", "zzz"],
    ):
        assert main([*argv, *pose, *bad]) == 2, bad
    assert main([*argv, "--pose", str(tmp_path / "none.txt")]) == 2
    assert main([*argv, *pose, "--plot", str(tmp_path)]) == 2  # a folder, said before the work
    assert main(["localize", str(tmp_path), "--robot", "lwr4p", *pose]) == 2  # no qpos/


def test_localize_two_cameras_fuses_their_candidates(
    folder: _Folder, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # the paper's Remark 3: one folder per camera, the frames matched by name
    out, png = tmp_path / "two.json", tmp_path / "two.png"
    folders = [str(folder.root), str(folder.root2)]
    poses = ["--pose", str(folder.root / "pose.txt"), "--pose", str(folder.root2 / "pose.txt")]
    argv = ["localize", *folders, "--robot", "lwr4p", *poses, "--background", "bg0,bg1"]
    assert main([*argv, "--json", str(out), "--plot", str(png)]) == 0
    res = json.loads(out.read_text())
    assert set(res["cameras"]) == {folder.root.name, folder.root2.name}
    np.testing.assert_allclose(res["cameras"][folder.root2.name], folder.camera2.pose)
    frames = {f["name"]: f for f in res["frames"]}
    assert frames["free"]["points"] == []
    touch = frames["touch"]["points"]
    assert touch[0]["link"] == "link4"
    err = min(np.linalg.norm(np.array(touch[0]["position_m"]) - t.position) for t in folder.truth)
    assert err < 0.02  # [m]
    assert {p["camera"] for p in touch} <= set(res["cameras"])
    assert png.stat().st_size > 10_000  # a panel per frame and camera
    assert main(["localize", *folders, "--robot", "lwr4p", *poses[:2]]) == 2  # one pose
    assert "2 folder(s) but 1 --pose" in capsys.readouterr().err
