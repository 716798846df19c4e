"""The NICO-like URDF: valid, loadable, kinematically consistent, with the real joint facts."""
from __future__ import annotations

import numpy as np
import pytest
import yourdfpy

from nico_sim import urdf_builder as ub
from nico_sim.kinematics import ARM_JOINTS, arm_kinematics
from nico_sim.motors import MOTORS

REAL_LIMITS = {  # ../shared/DESIGN.md, the real NICO URDF (rad)
    "r_shoulder_z": (-1.309, 0.960),
    "r_shoulder_y": (-0.524, 1.745),
    "r_arm_x": (-2.059, 1.518),
    "r_elbow_y": (-1.745, 0.0),
    "r_wrist_z": (-1.396, 1.396),
    "r_wrist_x": (0.0, 0.873),
}


@pytest.fixture(scope="module")
def urdf():
    return yourdfpy.URDF.load(str(ub.ROBOT_URDF), load_meshes=False)


def test_committed_assets_are_what_the_builder_writes():
    assert ub.ROBOT_URDF.read_text() == ub.robot_urdf()
    assert ub.TABLE_URDF.read_text() == ub.table_urdf()


def test_yourdfpy_validates_both_files(urdf):
    assert urdf.validate()
    assert yourdfpy.URDF.load(str(ub.TABLE_URDF), load_meshes=False).validate()


@pytest.mark.parametrize("path", sorted(ub.ASSET_DIR.glob("*.urdf")), ids=lambda p: p.name)
def test_every_link_of_every_generated_urdf_has_a_physical_inertia(path):
    """Mass > 0, and the inertia tensor (as written, 6 significant digits) symmetric positive
    definite with principal moments that satisfy the triangle inequality (a real body's do)."""
    links = yourdfpy.URDF.load(str(path), load_meshes=False).robot.links
    assert links
    for link in links:
        assert link.inertial is not None and link.inertial.mass > 0, link.name
        inertia = np.asarray(link.inertial.inertia, float)
        assert np.array_equal(inertia, inertia.T), link.name
        moments = np.linalg.eigvalsh(inertia)
        assert np.all(moments > 0), (link.name, moments)
        a, b, c = moments  # ascending
        assert a + b >= c * (1 - 1e-9), (link.name, moments)


def test_the_robot_weighs_like_a_childs_upper_body(urdf):
    total = sum(link.inertial.mass for link in urdf.robot.links)
    robot_mass = total - next(l.inertial.mass for l in urdf.robot.links if l.name == "chair")
    assert 3.0 <= robot_mass <= 7.0  # a child-sized humanoid upper body


def test_arm_joint_names_order_axes_and_limits_are_the_real_ones(urdf):
    revolute = [j for j in urdf.robot.joints if j.type == "revolute"]
    arm = [j for j in revolute if j.name in REAL_LIMITS]
    assert [j.name for j in arm] == list(ARM_JOINTS)
    for j in arm:
        assert (j.limit.lower, j.limit.upper) == pytest.approx(REAL_LIMITS[j.name], abs=1e-6)
        letter = j.name.split("_")[-1]
        expected_axis = {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1)}[letter]
        assert tuple(np.asarray(j.axis)) == pytest.approx(expected_axis)
    names = {j.name for j in revolute}
    assert {"head_z", "head_y"} <= names
    fingers = [j for j in revolute if j.name in ub.FINGER_SEGMENTS]
    assert len(fingers) == 6
    for j in fingers:
        assert (j.limit.lower, j.limit.upper) == pytest.approx((-1.309, 0.0))
    links = {l.name for l in urdf.robot.links}
    assert {"left_eye", "right_eye", "left_ear", "right_ear", "l_upper_arm", "l_forearm", "r_palm"} <= links


def test_finger_joints_have_nicos_names_and_each_motor_drives_its_own():
    # NICO's URDF (knowledgetechnologyuhh/NICO-software, urdf/complete.urdf); this hand has
    # no r_*_2nd_x joints (two segments a finger, see urdf_builder's docstring)
    assert list(ub.FINGER_SEGMENTS) == ["r_indexfingers_x", "r_indexfinger_1st_x", "r_ringfingers_x",
                                        "r_ringfinger_1st_x", "r_thumb_x", "r_thumb_1st_x"]
    assert MOTORS["r_indexfingers_x"].joints == ("r_indexfingers_x", "r_indexfinger_1st_x",
                                                 "r_ringfingers_x", "r_ringfinger_1st_x")
    assert MOTORS["r_thumb_x"].joints == ("r_thumb_x", "r_thumb_1st_x")
    for name, seg in ub.FINGER_SEGMENTS.items():
        assert name.startswith(seg.finger) and name.endswith("_x")
        assert seg.motor in MOTORS and name in MOTORS[seg.motor].joints


def test_chain_lengths_match_a_childs_proportions():
    kin = arm_kinematics()
    frames, _ = kin.frames(np.zeros(6))
    pos = {n: f[:3, 3] for n, f in zip(ARM_JOINTS, frames)}
    expected = {("r_arm_x", "r_elbow_y"): 0.175, ("r_elbow_y", "r_wrist_z"): 0.126, ("r_wrist_z", "r_wrist_x"): 0.074}
    for (a, b), length in expected.items():
        assert np.linalg.norm(pos[b] - pos[a]) == pytest.approx(length, rel=0.15)
    urdf = kin.urdf
    tips = [urdf.get_transform(seg.link, "r_palm")[:3, 3] for seg in ub.FINGER_SEGMENTS.values()
            if seg.segment == "distal"]
    assert len(tips) == 3
    for tip in tips:
        to_tip = tip[2] + ub.FINGER_DISTAL + ub.FINGER_RADIUS  # along the hand's z, from r_wrist_x
        assert to_tip == pytest.approx(0.09, rel=0.15)


def test_yourdfpy_and_pybullet_agree_on_link_poses(world, urdf):
    bc, robot = world.bc, world.robot
    rng = np.random.default_rng(7)
    movable = [j for j in urdf.robot.joints if j.type == "revolute"]
    worst = 0.0
    for _ in range(20):
        cfg = {j.name: float(rng.uniform(j.limit.lower, j.limit.upper)) for j in movable}
        urdf.update_cfg(cfg)
        for name, q in cfg.items():
            bc.resetJointState(robot.body, robot.joint_index[name], q)
        for link, idx in robot.link_index.items():
            ours = urdf.get_transform(link, "chair")[:3, 3]
            theirs = np.array(bc.getLinkState(robot.body, idx, computeForwardKinematics=1)[4])
            worst = max(worst, float(np.linalg.norm(ours - theirs)))
        q_arm = np.array([cfg[n] for n in ARM_JOINTS])
        tool = arm_kinematics().fk(q_arm)[:3, 3]
        tool_pb = np.array(bc.getLinkState(robot.body, robot.link_index["r_grasp_point"], computeForwardKinematics=1)[4])
        assert np.linalg.norm(tool - tool_pb) < 1e-3
    assert worst < 1e-3
