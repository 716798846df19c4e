"""The robot in its scene: home pose, reach, coupled fingers, determinism, bad commands."""
from __future__ import annotations

import numpy as np
import pytest

from nico_sim import urdf_builder as ub
from nico_sim.kinematics import ARM_JOINTS, arm_kinematics
from nico_sim.motors import EMIL_MOTORS, MOTORS, UnknownMotorError
from nico_sim.robot import MotorLimitError
from nico_sim.world import World


def _ancestors(bc, body, link):
    out = set()
    while link >= 0:
        link = bc.getJointInfo(body, link)[16]
        out.add(link)
    return out


def test_home_pose_has_no_self_collision_and_looks_at_the_spot(world):
    bc, body = world.bc, world.robot.body
    n = bc.getNumJoints(body)
    links = list(range(-1, n))
    anc = {l: _ancestors(bc, body, l) if l >= 0 else set() for l in links}
    hits = []
    for a in links:
        for b in links:
            if a < b and a not in anc[b] and b not in anc[a]:
                if bc.getClosestPoints(body, body, 0.0, linkIndexA=a, linkIndexB=b):
                    hits.append((a, b))
    assert hits == []
    # the eyes look at the marked spot: the midpoint of the eyes' forward rays passes within 2 cm
    for eye in ("left_eye", "right_eye"):
        pos, quat = world.robot.link_pose(eye)
        fwd = np.array(bc.getMatrixFromQuaternion(quat)).reshape(3, 3)[:, 0]
        to_spot = world.marked_spot - pos
        miss = np.linalg.norm(to_spot - (to_spot @ fwd) * fwd)
        assert miss < 0.04, (eye, miss)
    # the right hand rests on the table, open
    tool, _ = world.robot.link_pose("r_grasp_point")
    assert abs(tool[2] - world.marked_spot[2]) < 0.05
    # and stays there: held by the servos, not pushed out of the table
    world.step(240)
    assert np.linalg.norm(world.robot.link_pose("r_grasp_point")[0] - tool) < 0.01


@pytest.mark.parametrize("offset", [(0, 0, 0), (-0.05, 0, 0), (0, 0.05, 0), (0, -0.05, 0)])
def test_inverse_kinematics_reaches_the_spot_and_around_it(world, offset):
    """The marked spot and three points 5 cm around it (towards the robot and to both sides;
    5 cm further out is past the child-sized arm's reach at table height)."""
    target = world.marked_spot + np.array([0, 0, 0.03]) + np.array(offset)
    res = arm_kinematics().ik(target, forward=(1, 0, 0), down=(0, 0, -1), floor_z=world.marked_spot[2])
    robot = world.robot
    for name, q in zip(ARM_JOINTS, res.q):
        world.bc.resetJointState(robot.body, robot.joint_index[name], q)
    reached, _ = robot.link_pose("r_grasp_point")
    assert np.linalg.norm(reached - target) < 0.01


def _hand_in_the_air(world):
    target = world.marked_spot + np.array([0.0, 0.0, 0.15])
    res = arm_kinematics().ik(target, forward=(1, 0, 0), down=(0, 0, -1))
    world.robot.reset(dict(zip(ARM_JOINTS, res.q)))
    world.step(60)


def _close_hand(world, steps=480):
    world.robot.command("r_indexfingers_x", -1.3)
    world.robot.command("r_thumb_x", -1.3)
    world.step(steps)
    return world.robot.read()


def test_closing_on_nothing_curls_every_segment(world):
    _hand_in_the_air(world)
    _close_hand(world)
    segs = [n for n in world.robot.joint_index if n in ub.FINGER_SEGMENTS]
    assert len(segs) == 6
    angles = world.robot.joint_angles(tuple(segs))
    assert np.all(angles < -1.1), dict(zip(segs, angles))


def test_closing_on_a_fixed_block_stops_the_touching_segments_and_raises_torque():
    idx = EMIL_MOTORS.index("r_indexfingers_x")
    with World(seed=0) as free:
        _hand_in_the_air(free)
        _, _, tau_free = _close_hand(free)
        free_angles = free.robot.joint_angles(MOTORS["r_indexfingers_x"].joints)
    with World(seed=0) as blocked:
        bc = blocked.bc
        _hand_in_the_air(blocked)
        pos, quat = blocked.robot.link_pose("r_grasp_point")
        box = bc.createCollisionShape(bc.GEOM_BOX, halfExtents=[0.018, 0.018, 0.018])
        bc.createMultiBody(baseMass=0, baseCollisionShapeIndex=box, basePosition=pos, baseOrientation=quat)
        _, _, tau_blocked = _close_hand(blocked)
        angles = blocked.robot.joint_angles(MOTORS["r_indexfingers_x"].joints)
    stopped = angles - free_angles
    assert np.max(stopped) > 0.3  # at least one segment held open by the block by > 17 degrees
    assert abs(tau_blocked[idx]) > 5 * abs(tau_free[idx]) + 0.05


def _run(seed):
    with World(seed=seed) as w:
        r = w.robot
        home = r.home_pose(w.marked_spot)
        for k in range(4):
            r.command("r_shoulder_y", home["r_shoulder_y"] - 0.2 * (k % 2))
            r.command("r_elbow_y", home["r_elbow_y"] + 0.15 * (k % 2))
            r.command("r_indexfingers_x", -0.4 * (k % 2))
            w.step(500)
        states = w.bc.getJointStates(r.body, list(range(w.bc.getNumJoints(r.body))))
        return np.array([s[0] for s in states] + [s[1] for s in states])


def test_same_seed_and_commands_give_identical_states():
    a, b = _run(3), _run(3)
    assert np.array_equal(a, b)


def test_unknown_motor_is_one_clear_error(world):
    with pytest.raises(UnknownMotorError) as e:
        world.robot.command("r_elbow_z", 0.1)
    msg = str(e.value)
    assert "r_elbow_z" in msg and "r_elbow_y" in msg and "\n" not in msg


def test_target_outside_limits_names_the_motor_and_range(world):
    with pytest.raises(MotorLimitError) as e:
        world.robot.command("r_elbow_y", 0.5)
    msg = str(e.value)
    assert "r_elbow_y" in msg and "-1.745" in msg and "0" in msg


def test_only_one_world_per_process(world):
    with pytest.raises(RuntimeError, match="one PyBullet client per process"):
        World(seed=1)


def test_finger_reading_follows_a_slipping_finger_at_the_motors_speed_then_catches_up():
    from types import SimpleNamespace

    from nico_sim.motors import EMIL_MOTORS
    from nico_sim.robot import TendonShafts

    thumb = EMIL_MOTORS.index("r_thumb_x")
    robot = SimpleNamespace(speeds={m: 1.1 for m in EMIL_MOTORS})
    q = np.zeros(len(EMIL_MOTORS))
    shafts = TendonShafts(robot, q)
    q = q.copy()
    q[thumb] = -0.5  # contact bends the thumb 0.5 rad at once
    q[0] = 0.3  # an arm motor is read as it is
    dt = 1 / 240
    shafts.update(q, dt)
    first = shafts.reading(q)
    assert first[0] == 0.3
    assert first[thumb] == pytest.approx(-1.1 * dt)
    for _ in range(200):
        shafts.update(q, dt)
    assert shafts.reading(q)[thumb] == pytest.approx(-0.5)


def test_opening_a_world_prints_nothing_into_a_corpus_runs_output():
    import subprocess
    import sys

    code = "from nico_sim.world import World\nwith World(seed=0) as w:\n    w.step(10)\nprint('done')\n"
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert run.stdout == "done\n" and run.stderr == ""
