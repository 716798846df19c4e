"""What the ears hear: turns the PyBullet state of each physics step into an ``AudioStep``.

Per step: the 10 motors' currents (|torque| over the servo's stall torque) and speeds; the
contacts of the object with the table and the robot's hand, one per touching body pair
(forces of the manifold points summed, force-weighted position, slip speed from the bodies'
velocities at the point, rolling speed for balls and car wheels); the ear and motor
positions (refreshed every camera frame; the head holds still in EMIL's actions).
"""
from __future__ import annotations

import numpy as np

from . import urdf_builder as ub
from .audio import MATERIALS, AudioStep, AudioSynthesizer, Contact, get_material
from .motors import EMIL_MOTORS, MOTORS, MX64
from .objects.builder import BuiltObject
from .rates import TIME_STEP

TABLE_MATERIAL = MATERIALS["wood"]
HAND_MATERIAL = MATERIALS["plastic_hollow"].scaled(0.06)
_STALL = np.array([ub.MX64_EFFORT if MOTORS[m].servo == MX64 else ub.HAND_EFFORT for m in EMIL_MOTORS])
# the link whose frame sits at each motor (finger motors sit in the palm)
_MOTOR_LINK = {m: ("r_palm" if MOTORS[m].is_finger else None) for m in EMIL_MOTORS}
_ZERO3 = np.zeros(3)


def _plus_cross(v, w, d) -> tuple[float, float, float]:
    """v + w x d on plain floats, term for term as ``v + np.cross(w, d)`` (a tenth of its cost)."""
    return (v[0] + (w[1] * d[2] - w[2] * d[1]), v[1] + (w[2] * d[0] - w[0] * d[2]),
            v[2] + (w[0] * d[1] - w[1] * d[0]))


def _force_weighted(points) -> tuple[float, list[float]]:
    """The summed normal force of one body pair's manifold points and their force-weighted
    position (their mean where the force is nil), as ``np.sum``/``np.mean`` give them.

    Under 8 points on plain floats, added as numpy adds so few (in turn, from 0.0); numpy
    sums more pairwise, so more go through numpy itself."""
    if len(points) >= 8:
        f = np.array([c[9] for c in points])
        total = float(f.sum())
        pos = np.array([c[6] for c in points])
        return total, ((f[:, None] * pos).sum(axis=0) / total if total > 1e-9 else pos.mean(axis=0)).tolist()
    total = sx = sy = sz = 0.0
    for c in points:
        f, (x, y, z) = c[9], c[6]
        total += f
        sx += f * x
        sy += f * y
        sz += f * z
    if total > 1e-9:
        return total, [sx / total, sy / total, sz / total]
    sx = sy = sz = 0.0
    for c in points:
        x, y, z = c[6]
        sx += x
        sy += y
        sz += z
    n = len(points)
    return total, [sx / n, sy / n, sz / n]


class Ears:
    """Feeds an AudioSynthesizer from one world with one object in it."""

    def __init__(self, world, obj: BuiltObject, seed: int, refresh_every: int = 8):
        self.world = world
        self.obj = obj
        self.synth = AudioSynthesizer(sample_rate=48000, physics_dt=TIME_STEP, seed=seed)
        self.material = get_material(obj.spec.material).scaled(obj.spec.size)
        robot = world.robot
        self._joint_links = []
        for m in EMIL_MOTORS:
            spec = MOTORS[m]
            link = _MOTOR_LINK[m]
            idx = robot.link_index[link] if link else robot.joint_index[spec.joints[0]]
            self._joint_links.append(idx)
        self.refresh_every = refresh_every
        self._count = 0
        self._positions = np.zeros((10, 3))
        self._ears = (np.zeros(3), np.zeros(3))
        self._radius = obj.spec.half_extents[2] if obj.spec.shape == "sphere" else 0.0
        self._wheel_radius = obj.spec.dims[3] if obj.spec.shape == "car" else 0.0

    def _refresh_geometry(self) -> None:
        bc, robot = self.world.bc, self.world.robot
        states = bc.getLinkStates(robot.body, self._joint_links, computeForwardKinematics=1)
        self._positions = np.array([s[4] for s in states])
        self._ears = (robot.link_pose("left_ear")[0], robot.link_pose("right_ear")[0])

    def _contacts(self) -> tuple[Contact, ...]:
        bc, body = self.world.bc, self.obj.body
        pts = bc.getContactPoints(bodyA=body)
        if not pts:
            return ()
        groups: dict[tuple, list] = {}
        for c in pts:
            if c[2] != body:
                groups.setdefault((c[3], c[2], c[4]), []).append(c)
        v_obj, w_obj = bc.getBaseVelocity(body)
        com = bc.getBasePositionAndOrientation(body)[0]
        out = []
        for (link_a, other, link_b), cs in groups.items():
            total, p = _force_weighted(cs)
            normal = np.array(cs[0][7])
            v_a = np.array(_plus_cross(v_obj, w_obj, [a - b for a, b in zip(p, com)]))
            if other == self.world.table:
                v_b, material = _ZERO3, TABLE_MATERIAL
            else:
                st = bc.getLinkState(other, link_b, computeLinkVelocity=1) if link_b >= 0 else None
                v_b = np.array(st[6]) if st is not None else _ZERO3
                material = HAND_MATERIAL
            rel = v_a - v_b
            slip = float(np.linalg.norm(rel - (rel @ normal) * normal))
            rolling = 0.0
            if other == self.world.table:
                if self._radius:
                    rolling = float(np.linalg.norm(w_obj[:2])) * self._radius
                elif link_a in self.obj.wheel_links:
                    rolling = abs(bc.getJointState(body, link_a)[1]) * self._wheel_radius
                if rolling > 0.0:
                    slip = max(0.0, slip - rolling)
            out.append(Contact(p, self.material, material, normal_force=total, slip_speed=slip,
                               rolling_speed=rolling, normal_impulse=total * TIME_STEP,
                               contact_id=(body, link_a, other, link_b)))
        return tuple(out)

    def step(self, torque: np.ndarray, speed: np.ndarray) -> None:
        """Record one physics step (call after the world stepped), with the motors' readings."""
        if self._count % self.refresh_every == 0:
            self._refresh_geometry()
        self._count += 1
        current = np.clip(np.abs(torque) / _STALL, 0.0, 1.0)
        self.synth.step(AudioStep(current, np.abs(speed), self._positions, self._ears[0], self._ears[1],
                                  self._contacts()))

    def render(self) -> np.ndarray:
        """The stereo signal so far, float32 [n_samples, 2] in [-1, 1]."""
        return self.synth.render()
