"""One EMIL interaction: place an object, play an action, read the motors and touch at 30 Hz.

``run_episode(world, object_name, action, seed)`` spawns the object on the marked spot
(seeded placement), plans the action's trajectory on where the object actually lies, and
steps the physics at 240 Hz while streaming the arm's goals. Every 8 physics steps (30 Hz,
one reading per camera frame) it records the 10 EMIL motors' positions (degrees, motor
convention; a finger motor reports its shaft, ``robot.TendonShafts``) and currents (motor
units, ``current.py``) and the fingertip touch sensor, and calls ``on_frame`` (for
cameras); ``on_step`` is called after every physics step (for audio). It ends by checking
the outcome: how far and where the object moved, whether it was lifted, dropped or missed,
and whether the action achieved what its name says.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .actions import ObjectFrame, Trajectory, action_script, plan
from .current import CurrentModel
from .distractors import place_distractors
from .kinematics import ARM_JOINTS
from .motors import EMIL_MOTORS, MOTORS, MX64
from .objects import spawn
from .objects.builder import BuiltObject
from .objects.catalog import object_spec
from .objects.spawn import SETTLE_STEPS, Placement, draw_placement
from .rates import FPS, STEPS_PER_FRAME, TIME_STEP
from .robot import POSITION_GAIN, VELOCITY_GAIN, TendonShafts
from .touch import TouchSensor
from .variation import SceneVariation, add_position_noise, tinted

WRIST_TORQUE_LIMIT = 1.2  # N m the wrist servos are set to while streaming the arm's goals
# N m the shoulder and elbow MX-64s are limited to (Dynamixel's torque-limit register, 22 % of
# stall): enough to lift the heaviest toy, and a blocked arm yields instead of pushing through,
# so its current reading stays under EMIL's 1000 mA (at most ~975 mA with gear friction)
ARM_TORQUE_LIMIT = 1.3
CLOSED_CURL = -1.25  # rad per finger segment when the hand closes
HAND_SPEED = 1.1  # rad/s of the finger servos: under 10 motor degrees per 30 Hz row (EMIL rule)
SUCCESS_SHIFT = 0.02  # m an object must move for push, pull (along x)
SUCCESS_SCOOT = 0.03  # m sideways for scoot
SUCCESS_RISE = 0.05  # m for lift
HAND_GOALS = {
    "open": {"r_indexfingers_x": 0.0, "r_thumb_x": 0.0},
    "close": {"r_indexfingers_x": CLOSED_CURL, "r_thumb_x": CLOSED_CURL},
    "close_index": {"r_indexfingers_x": CLOSED_CURL},
    "bend_thumb": {"r_thumb_x": CLOSED_CURL},
}


@dataclass(frozen=True)
class Outcome:
    """What the action did to the object."""

    action: str
    success: bool
    displacement: tuple[float, float, float]  # final minus initial object position, m
    max_rise: float  # highest the object got above its start, m
    lifted: bool
    dropped: bool
    missed: bool
    fell_off: bool
    reason: str
    ik_error: float  # worst inverse-kinematics miss of the plan, m

    def as_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


@dataclass
class EpisodeRecord:
    """The 30 Hz readings of one episode and its outcome."""

    object_name: str
    action: str
    seed: int
    placement: Placement
    time: np.ndarray  # [N] s since the episode started
    position_deg: np.ndarray  # [N, 10] EMIL motor order, motor-convention degrees
    current: np.ndarray  # [N, 10] mA (MX-64) or raw units (SR-SEED56)
    touch_time: np.ndarray  # [N] s, time of the latest touch sample
    touch_count: np.ndarray  # [N] samples so far
    touch: np.ndarray  # [N, 3] counts (1 mN)
    object_position: np.ndarray  # [N, 3] m
    phase: np.ndarray  # [N] index into ``phases``
    phases: list[str]
    outcome: Outcome
    trajectory: Trajectory = field(repr=False)
    lead_s: float = SETTLE_STEPS * TIME_STEP  # simulated time from placing the object to the first frame

    @property
    def n_frames(self) -> int:
        return len(self.time)


def _seeds(seed: int) -> list[int]:
    return [int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(4)]


def object_frame(world, obj: BuiltObject) -> ObjectFrame:
    boxes = [world.bc.getAABB(obj.body, link) for link in obj.links]
    lo = np.min([b[0] for b in boxes], axis=0)
    hi = np.max([b[1] for b in boxes], axis=0)
    spec = obj.spec
    parts = tuple((np.array(b[0]), np.array(b[1])) for b in boxes) if spec.grasped_across_part else None
    return ObjectFrame(lo, hi, float(world.marked_spot[2]), spec.grasp_height, parts)


def varied_placement(variation: SceneVariation, placement_seed: int) -> Placement:
    """Where the object is put down: the varied placement, else the human's seeded one, plus
    a scene variant's shift of the spot."""
    pl = Placement(*variation.placement) if variation.placement is not None else draw_placement(placement_seed)
    if variation.placement_shift is not None:  # a scene variant's own spot, the human's noise on top
        pl = Placement(pl.dx + variation.placement_shift[0], pl.dy + variation.placement_shift[1], pl.yaw)
    return pl


def varied_color(object_name: str, variation: SceneVariation) -> tuple[float, float, float] | None:
    """The object's shade under the `texture` knob; None: its own colour."""
    return tinted(object_spec(object_name).color, variation.object_tint) if variation.object_tint else None


def put_objects(world, object_name: str, placement: Placement, variation: SceneVariation) -> BuiltObject:
    """Put the episode's object down at ``placement`` in its varied shade, then the
    variation's distractors (after it: its body id is the unvaried one); none settled yet."""
    obj = spawn(world, object_name, 0, settle=False, placement=placement,  # placement given: no seed used
                color=varied_color(object_name, variation))
    if variation.distractors:
        place_distractors(world, variation.distractors, object_name)
    return obj


def run_episode(
    world,
    object_name: str,
    action: str,
    seed: int,
    on_object: Callable[[BuiltObject], None] | None = None,
    on_step: Callable[[np.ndarray, np.ndarray], None] | None = None,
    on_frame: Callable[[int], None] | None = None,
    variation: SceneVariation | None = None,
) -> EpisodeRecord:
    """Play ``action`` on ``object_name`` in a freshly made world (robot at home, no object yet).

    ``on_object(obj)`` is called once the object is placed, ``on_step(torque, speed)`` after
    every physics step from then on (the 0.5 s the object settles included: the microphones
    record from the moment the object is put down, before the first camera frame), and
    ``on_frame(k)`` at each of the 30 Hz readings.
    """
    action_script(action)  # unknown action: one clear error before anything happens
    placement_seed, plan_seed, current_seed, touch_seed = _seeds(seed)
    robot, bc = world.robot, world.bc
    variation = variation or SceneVariation()
    placement = varied_placement(variation, placement_seed)
    obj = put_objects(world, object_name, placement, variation)
    if on_object is not None:
        on_object(obj)
    for _ in range(SETTLE_STEPS):
        world.step()
        if on_step is not None:
            _, v, tau = robot.read()
            on_step(tau, v)
    traj = plan(action, object_frame(world, obj), robot.joint_angles(ARM_JOINTS), plan_seed)
    currents = CurrentModel(current_seed)
    touch = TouchSensor(world, touch_seed)
    arm_idx = [robot.joint_index[j] for j in ARM_JOINTS]
    n_frames = math.ceil(traj.duration * FPS) + 1
    n_steps = (n_frames - 1) * STEPS_PER_FRAME + 1
    specs = [MOTORS[m] for m in EMIL_MOTORS]
    pos_deg = np.empty((n_frames, 10))
    cur = np.empty((n_frames, 10))
    t_touch = np.empty(n_frames)
    n_touch = np.empty(n_frames, dtype=np.int64)
    f_touch = np.empty((n_frames, 3))
    obj_pos = np.empty((n_frames, 3))
    phase = np.empty(n_frames, dtype=np.int64)
    tau_sum = np.zeros(10)
    vel_sum = np.zeros(10)
    n_sum = 0
    seg_index = -1
    t_start = world.time
    effort = [ARM_TORQUE_LIMIT if MOTORS[j].servo == MX64 else WRIST_TORQUE_LIMIT for j in ARM_JOINTS]
    kp, kd = [POSITION_GAIN] * 6, [VELOCITY_GAIN] * 6
    shafts = TendonShafts(robot, robot.read()[0])
    for step in range(n_steps):
        t = step * TIME_STEP
        k = traj.segment_at(t)
        if k != seg_index:
            seg_index = k
            hand = traj.segments[k].hand
            if hand is not None:
                robot.command_many(HAND_GOALS[hand], speed=HAND_SPEED)
        if step % STEPS_PER_FRAME == 0:
            f = step // STEPS_PER_FRAME
            q, v, tau = robot.read()
            if n_sum:
                tau, v = tau_sum / n_sum, vel_sum / n_sum
            tau_sum[:] = 0.0
            vel_sum[:] = 0.0
            n_sum = 0
            pos_deg[f] = [s.to_motor_deg(x) for s, x in zip(specs, shafts.reading(q))]
            cur[f] = currents.read(tau, v)
            t_touch[f], n_touch[f], f_touch[f] = touch.reading()
            t_touch[f] -= t_start if n_touch[f] else 0.0
            obj_pos[f] = bc.getBasePositionAndOrientation(obj.body)[0]
            phase[f] = k
            if on_frame is not None:
                on_frame(f)
            if step == n_steps - 1:
                break
        q_goal, qd_goal = traj.at(t, k)
        bc.setJointMotorControlArray(
            robot.body, arm_idx, bc.POSITION_CONTROL, targetPositions=q_goal.tolist(),
            targetVelocities=qd_goal.tolist(), forces=effort, positionGains=kp, velocityGains=kd,
        )
        world.step()
        touch.update()
        q, v, tau = robot.read()
        shafts.update(q, TIME_STEP)
        tau_sum += tau
        vel_sum += v
        n_sum += 1
        if on_step is not None:
            on_step(tau, v)
    if variation.noise_seed is not None:
        pos_deg = add_position_noise(pos_deg, np.array([s.servo == MX64 for s in specs]), variation.noise_seed)
    outcome = judge(action, obj_pos, phase, [s.phase for s in traj.segments], float(world.marked_spot[2]),
                    max(s.ik_error for s in traj.segments))
    return EpisodeRecord(
        object_name, action, seed, placement, np.arange(n_frames) / FPS, pos_deg, cur,
        t_touch, n_touch, f_touch, obj_pos, phase, [s.phase for s in traj.segments], outcome, traj,
    )


def judge(action: str, obj_pos: np.ndarray, phase: np.ndarray, phases: list[str], table_z: float,
          ik_error: float) -> Outcome:
    """Decide what happened from the object's track over the episode."""
    p0, p1 = obj_pos[0], obj_pos[-1]
    d = p1 - p0
    rise = float(obj_pos[:, 2].max() - p0[2])
    lifted = rise >= SUCCESS_RISE
    dropped = False
    if lifted and "hold" in phases:
        hold = phase == phases.index("hold")
        dropped = bool(hold.any() and (obj_pos[hold, 2] - p0[2]).min() < 0.5 * SUCCESS_RISE)
    fell_off = bool(p1[2] < table_z - 0.05)
    moved = float(np.linalg.norm(d[:2]))
    missed = moved < 0.005 and rise < 0.005
    if action == "push":
        success, reason = d[0] >= SUCCESS_SHIFT, f"moved {d[0] * 100:+.1f} cm away from the robot"
    elif action == "pull":
        success, reason = -d[0] >= SUCCESS_SHIFT, f"moved {-d[0] * 100:+.1f} cm towards the robot"
    elif action == "lift":
        success = lifted and not dropped and abs(d[2]) < 0.02
        reason = f"rose {rise * 100:.1f} cm" + (", dropped during the hold" if dropped else "")
    else:
        success = abs(d[1]) >= SUCCESS_SCOOT and abs(d[1]) > abs(d[0])
        reason = f"moved {d[1] * 100:+.1f} cm sideways, {d[0] * 100:+.1f} cm forward"
    if missed:
        reason = "missed: the object did not move; " + reason
    if fell_off:
        success, reason = False, "fell off the table; " + reason
    return Outcome(action, bool(success), (float(d[0]), float(d[1]), float(d[2])), rise, lifted, dropped, missed,
                   fell_off, reason, ik_error)
