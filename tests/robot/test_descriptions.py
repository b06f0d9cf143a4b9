"""The shipped robots: LWR4+ parameters as published, physically consistent inertias; Panda."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from coexist.errors import DescriptionError, MeshError
from coexist.robot import load_description, load_robot
from coexist.robot import lwr4p as lwr


def test_lwr4p_kinematics_as_kuka():
    robot = load_robot("lwr4p")
    q = np.zeros(7)
    # straight up at q = 0: joint origins on the z axis at the published offsets
    z = np.cumsum(lwr.JOINT_OFFSETS_M)
    for i in range(7):
        T = robot.link_pose(q, f"link{i + 1}")
        np.testing.assert_allclose(T[:3, 3], [0, 0, z[i]], atol=1e-12)
        np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-12)
    # joint axes +z, -y, +z, +y, +z, -y, +z: angular part of the Jacobian at q = 0
    J = robot.link_jacobian(q, "link7")
    np.testing.assert_allclose(J[3:].T, np.array(lwr.JOINT_AXES, float), atol=1e-12)
    np.testing.assert_allclose(np.rad2deg(robot.q_max), lwr.POSITION_LIMITS_DEG)
    np.testing.assert_allclose(np.rad2deg(robot.dq_max), lwr.VELOCITY_LIMITS_DEG_S)
    np.testing.assert_allclose(robot.tau_max, lwr.EFFORT_LIMITS_NM)


def test_lwr4p_inertials_published_masses_consistent_tensors():
    robot = load_robot("lwr4p")
    for i in range(1, 8):
        inertia = robot.model.inertias[i]
        assert inertia.mass == pytest.approx(lwr.LINK_MASSES_KG[i - 1])
        np.testing.assert_allclose(inertia.lever, lwr.com_in_link_frame(i), atol=1e-9)
        ev = np.linalg.eigvalsh(inertia.inertia)
        assert ev.min() > 0
        # triangle inequalities of the principal moments
        assert ev[0] + ev[1] >= ev[2] * (1 - 1e-9)


def test_panda_arm_only_and_with_hand():
    arm, hand = load_robot("panda"), load_robot("panda_hand")
    assert arm.n == hand.n == 7
    assert "panda_hand" not in arm.link_names and "panda_hand" in hand.link_names
    assert arm.friction is not None and hand.friction is not None
    q = np.array([0, -0.5, 0, -2.0, 0, 1.5, 0.7])
    # the hand adds load: gravity torque at the shoulder grows
    assert abs(hand.gravity(q)[1]) > abs(arm.gravity(q)[1])


def test_friction_is_zero_at_rest_and_opposes_motion():
    robot = load_robot("panda")
    np.testing.assert_allclose(robot.friction_torque(np.zeros(7)), 0, atol=1e-12)
    tau = robot.friction_torque(np.full(7, 0.5))
    assert np.all(tau > 0)
    assert np.all(robot.friction_torque(np.full(7, -0.5)) < 0)


def _write_urdf(tmp_path, mesh_tag, joint_type="revolute"):
    text = f"""<robot name="two">
      <link name="base"/>
      <link name="l1"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01"
        ixy="0" ixz="0" iyz="0"/></inertial>
        <collision><geometry>{mesh_tag}</geometry></collision></link>
      <joint name="j1" type="{joint_type}"><parent link="base"/><child link="l1"/>
        <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="10" velocity="1"/></joint>
    </robot>"""
    path = tmp_path / "two.urdf"
    path.write_text(text)
    return path


def test_user_urdf_with_relative_and_package_meshes(tmp_path):
    from coexist.robot.mesh import box, write_stl

    (tmp_path / "meshes").mkdir()
    write_stl(tmp_path / "meshes" / "l1.stl", box([0.1, 0.1, 0.2]))
    path = _write_urdf(tmp_path, '<mesh filename="meshes/l1.stl"/>')
    desc = load_description(path)
    assert desc.name == "two" and len(desc.geometry) == 1
    pkg = tmp_path / "pkgroot" / "mypkg"
    pkg.mkdir(parents=True)
    write_stl(pkg / "l1.stl", box([0.1, 0.1, 0.2]))
    path = _write_urdf(tmp_path, '<mesh filename="package://mypkg/l1.stl"/>')
    desc = load_description(path, package_dirs=[tmp_path / "pkgroot"])
    assert desc.geometry[0].source.endswith("l1.stl")
    from coexist.robot import RobotModel

    robot = RobotModel(desc)
    assert robot.n == 1 and robot.ee_frame == "l1"


def test_user_urdf_errors(tmp_path):
    path = _write_urdf(tmp_path, '<mesh filename="meshes/missing.stl"/>')
    with pytest.raises(MeshError, match="missing.stl.*not found; tried"):
        load_description(path)
    path = _write_urdf(tmp_path, '<box size="0.1 0.1 0.1"/>', joint_type="floating")
    with pytest.raises(DescriptionError, match="type 'floating'; supported types"):
        load_description(path)
    with pytest.raises(DescriptionError, match="does not exist"):
        load_description(tmp_path / "nope.urdf")
    (tmp_path / "dir.urdf").mkdir()
    with pytest.raises(DescriptionError, match="dir.urdf is a folder, not a file"):
        load_description(tmp_path / "dir.urdf")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot><link name='a'>")
    with pytest.raises(DescriptionError, match="not valid XML"):
        load_description(bad)


def test_pinocchio_sees_the_same_joint_count_as_the_urdf():
    desc = load_description("lwr4p")
    model = pin.buildModelFromXML(desc.urdf)
    assert model.nq == 7


MJCF = """<mujoco model="arm3"><compiler angle="radian"/><worldbody>
<body name="base"><geom type="cylinder" size="0.06 0.05" pos="0 0 0.05"/>
 <body name="l1" pos="0 0 0.1"><joint name="j1" type="hinge" axis="0 0 1" range="-2 2"/>
  <inertial pos="0.01 0 0.1" mass="1.5" diaginertia="0.02 0.02 0.003"/>
  <geom type="capsule" fromto="0 0 0 0 0 0.25" size="0.045"/>
  <body name="l2" pos="0 0 0.25"><joint name="j2" type="hinge" axis="0 1 0" range="-2 2"/>
   <inertial pos="0 0.01 0.12" mass="1.0" diaginertia="0.01 0.012 0.002"/>
   <geom type="box" size="0.03 0.03 0.12" pos="0 0 0.12"/>
   <body name="l3" pos="0 0 0.25"><joint name="j3" type="slide" axis="0 0 1" range="0 0.1"/>
    <inertial pos="0 0 0.03" mass="0.3" diaginertia="0.001 0.001 0.0005"/>
    <geom type="sphere" size="0.04" pos="0 0 0.03"/>
   </body></body></body></body></worldbody></mujoco>"""


def test_mjcf_arm_loads_and_agrees_with_mujoco(tmp_path):
    import mujoco

    from coexist.robot import RobotModel
    from coexist.sim.world import World

    path = tmp_path / "arm3.xml"
    path.write_text(MJCF)
    desc = load_description(path)
    assert desc.mjcf_path == path and desc.ee_frame == "l3"
    assert {g.link for g in desc.geometry} == {"base", "l1", "l2", "l3"}
    robot = RobotModel(desc)
    assert robot.n == 3 and robot.joint_names == ("j1", "j2", "j3")
    # dynamics against MuJoCo compiling the same file
    m = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.uniform([-1.5, -1.5, 0.0], [1.5, 1.5, 0.1])
        dq = rng.normal(size=3)
        d.qpos[:], d.qvel[:] = q, dq
        mujoco.mj_forward(m, d)
        M = np.zeros((3, 3))
        mujoco.mj_fullM(m, d, M)
        np.testing.assert_allclose(robot.mass_matrix(q), M, atol=1e-9)
        np.testing.assert_allclose(robot.nonlinear_effects(q, dq), d.qfrc_bias, atol=1e-9)
        np.testing.assert_allclose(
            robot.link_pose(q, "l3")[:3, 3], d.xpos[m.body("l3").id], atol=1e-12
        )
    # and coexist's world can be built from it
    with World(desc) as w:
        assert w.n == 3


def test_mjcf_with_a_free_joint_is_refused(tmp_path):
    path = tmp_path / "free.xml"
    path.write_text(
        '<mujoco><worldbody><body name="b"><freejoint/><geom size="0.1"/></body>'
        "</worldbody></mujoco>"
    )
    with pytest.raises(DescriptionError, match="is a mjJNT_FREE; supported joints: hinge, slide"):
        load_description(path)
