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
from coexist.depth.camera_pose_fit import load_pose_views
from coexist.depth.localizer import ContactLocalizer
from coexist.depth.recorded_views import localize_views
from coexist.errors import InputError
from coexist.robot import load_description
from coexist.sim.sensors import SimulatedKinect
from coexist.sim.world import OBSTACLE_CONAFFINITY, OBSTACLE_CONTYPE, ContactTruth, World

Q = np.array([0.3, 0.6, 0.0, -1.0, 0.2, 0.5, 0.0])  # [rad]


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
    postures), ``free`` (no obstacle) and ``touch`` (the hand pressed on link 4)."""

    def __init__(self, root: Path) -> None:
        from PIL import Image

        self.root = root
        for sub in ("qpos", "depth"):
            (root / sub).mkdir()
        world = World(load_description("lwr4p"), build_extra=_hand, q0=Q)
        try:
            with SimulatedKinect(world, seed=2) as kinect:
                self.camera = kinect.camera

                def save(name: str, q: np.ndarray) -> None:
                    world.set_qpos(q)
                    mm = np.rint(kinect.capture().depth * 1000.0).astype(np.uint16)
                    Image.fromarray(mm).save(root / "depth" / f"{name}.png")
                    np.savetxt(root / "qpos" / f"{name}.txt", q)

                save("bg0", Q)
                save("bg1", Q + 0.25)
                save("free", Q - 0.1)
                T = world.robot.link_pose(Q, "link4")
                side = np.cross(T[:3, 2], kinect.camera.pose[:3, 3] - T[:3, 3])
                side /= np.linalg.norm(side)
                world.data.mocap_pos[0] = T[:3, 3] + T[:3, :3] @ [0, 0, 0.1] + side * 0.158
                quat = np.zeros(4)
                mujoco.mju_quatZ2Vec(quat, side)
                world.data.mocap_quat[0] = quat
                save("touch", Q)
                self.truth: list[ContactTruth] = world.contacts()
        finally:
            world.close()
        np.savetxt(root / "K.txt", self.camera.intrinsics.matrix)
        np.savetxt(root / "pose.txt", self.camera.pose)
        np.savetxt(root / "camera_from_base.txt", np.linalg.inv(self.camera.pose))


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> _Folder:
    return _Folder(tmp_path_factory.mktemp("views"))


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
    # the inverse pose file with --camera-from-base: the same answer
    out2 = tmp_path / "inv.json"
    inv = ["--pose", str(folder.root / "camera_from_base.txt"), "--camera-from-base"]
    assert main([*argv, *inv, "--frames", "touch", "--json", str(out2)]) == 0
    again = json.loads(out2.read_text())["frames"][0]["points"][0]
    assert again["link"] == "link4"
    np.testing.assert_allclose(again["position_m"], touch["position_m"], atol=0.005)


def test_localize_views_matches_the_in_memory_frame(folder: _Folder) -> None:
    # the folder's uint16 millimetres against the float frame the camera gave: the same point
    robot = load_description("lwr4p")
    views = load_pose_views(folder.root, 7, ["touch"], "depth")
    loc = ContactLocalizer(robot)
    (r,) = localize_views(loc, views, folder.camera.pose)
    assert r.name == "touch" and np.array_equal(r.q, Q)
    c = r.result.contact
    assert c is not None and c.link == "link4"
    assert np.allclose(c.jacobian, loc.robot.contact_jacobian(Q, "link4", c.position))


def test_localize_bad_input(folder: _Folder, tmp_path: Path) -> None:
    robot = load_description("lwr4p")
    views = load_pose_views(folder.root, 7, kind="depth")
    loc = ContactLocalizer(robot)
    with pytest.raises(InputError, match="not among the views: bg0, bg1, free, touch"):
        localize_views(loc, views, folder.camera.pose, ["nope"])
    with pytest.raises(InputError, match="none is left"):
        localize_views(loc, views, folder.camera.pose, list(views.names))
    bent = folder.camera.pose.copy()
    bent[0, 0] = 2.0
    with pytest.raises(InputError, match="not a rigid transform"):
        localize_views(loc, views, bent)
    masks = views._replace(observations=tuple(o.depth > 0 for o in views.observations))  # type: ignore[union-attr]
    with pytest.raises(InputError, match="needs depth views"):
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
