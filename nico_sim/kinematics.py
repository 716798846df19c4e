"""Forward and inverse kinematics of the right arm, from the URDF parsed by yourdfpy.

yourdfpy reads the joint chain (origins, axes, limits) from ``torso`` to the tool centre
``r_grasp_point``; forward kinematics here is the product of those transforms in numpy
(tens of microseconds, so inverse kinematics can iterate freely), and a test checks it
against yourdfpy's own forward kinematics and PyBullet's link poses.

Inverse kinematics: damped least squares on position (and optionally the hand's pointing
direction and palm normal), joint limits enforced by clamping, a few seeded restarts.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import yourdfpy

from . import urdf_builder as ub

# points kept above the table: (joint frame, fraction of the way to the next joint frame):
# the elbow, the middle of the forearm, the wrist roll joint and the wrist bend joint
FLOOR_POINTS = ((3, 0.0), (3, 0.5), (4, 0.0), (5, 0.0))
FOREARM_CLEARANCE = 0.03  # m: their link radius plus a margin
ARM_JOINTS: tuple[str, ...] = ("r_shoulder_z", "r_shoulder_y", "r_arm_x", "r_elbow_y", "r_wrist_z", "r_wrist_x")
TOOL_LINK = "r_grasp_point"
BASE_LINK = "chair"


def _rot(axis: tuple[float, float, float], angle: float) -> np.ndarray:
    x, y, z = axis  # plain floats: the same arithmetic, a third of numpy scalars' cost
    c, s = float(np.cos(angle)), float(np.sin(angle))
    C = 1.0 - c
    return np.array(
        [
            [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
            [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
            [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
        ]
    )


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis of length 3 (np.cross costs more than the IK step)."""
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def _cross3(a: list[float], b: list[float]) -> np.ndarray:
    """a x b of two 3-vectors on plain floats, term for term as ``_cross``."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@dataclass(frozen=True)
class IKResult:
    q: np.ndarray  # the 6 arm joint angles, rad
    position_error: float  # metres, tool centre to target
    direction_error: float  # radians between the hand's forward axis and the asked direction


class ArmKinematics:
    """Kinematic chain chair -> ... -> r_grasp_point of the NICO-like URDF."""

    def __init__(self, urdf_path: Path = ub.ROBOT_URDF):
        self.urdf = yourdfpy.URDF.load(str(urdf_path), build_scene_graph=True, load_meshes=False)
        joints_by_child = {j.child: j for j in self.urdf.robot.joints}
        chain = []
        link = TOOL_LINK
        while link != BASE_LINK:
            j = joints_by_child[link]
            chain.append(j)
            link = j.parent
        chain.reverse()
        # fold fixed joints into the next revolute joint's origin
        self._origins: list[np.ndarray] = []
        self._axes: list[np.ndarray] = []
        names = []
        pending = np.eye(4)
        for j in chain:
            pending = pending @ np.asarray(j.origin if j.origin is not None else np.eye(4), dtype=float)
            if j.type == "revolute":
                self._origins.append(pending)
                self._axes.append(np.asarray(j.axis, dtype=float))
                names.append(j.name)
                pending = np.eye(4)
        self._tool = pending
        self._axis_array = np.array(self._axes)
        self._axis_floats = [tuple(a.tolist()) for a in self._axes]
        if tuple(names) != ARM_JOINTS:
            raise ValueError(f"arm chain {names} differs from the expected {ARM_JOINTS}")
        self.floor_edge_x = ub.TABLE_CENTER_XY[0] - ub.TABLE_TOP_SIZE[0] / 2
        self.lower = np.array([j.limit.lower for j in chain if j.type == "revolute"])
        self.upper = np.array([j.limit.upper for j in chain if j.type == "revolute"])

    def frames(self, q: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        """World (chair) frames of the six joints after rotation, and the tool frame."""
        T = np.eye(4)
        out = []
        for origin, axis, angle in zip(self._origins, self._axis_floats, q):
            T = T @ origin
            T = np.concatenate([T[:, :3] @ _rot(axis, angle), T[:, 3:]], axis=1)
            out.append(T)
        return out, T @ self._tool

    def fk(self, q: np.ndarray) -> np.ndarray:
        """4x4 pose of the tool centre in the chair (base) frame."""
        return self.frames(q)[1]

    def _jacobian(self, q: np.ndarray, frames: list[np.ndarray] | None = None,
                  tool: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        if frames is None or tool is None:
            frames, tool = self.frames(q)
        F = np.stack(frames)
        W = np.einsum("kij,kj->ki", F[:, :3, :3], self._axis_array)  # joint axes in the world
        Jp = _cross(W, tool[:3, 3] - F[:, :3, 3])
        return tool, np.vstack([Jp.T, W.T])

    def ik(
        self,
        target: np.ndarray,
        forward: np.ndarray | None = None,
        down: np.ndarray | None = None,
        q0: np.ndarray | None = None,
        floor_z: float | None = None,
        orientation_weight: float = 1.0,
        iterations: int = 200,
        restarts: int = 4,
        seed: int = 0,
    ) -> IKResult:
        """Joint angles that put the tool centre at ``target`` (base frame, metres).

        ``forward``: wanted direction of the fingers (hand z axis); ``down``: wanted
        direction of the hand's y axis (across the palm, down in the zero pose). Both are
        soft goals weighted by ``orientation_weight``; position has priority.
        ``floor_z``: a plane (the table top) that elbow and wrist must stay above, by their
        radius plus a margin (``FOREARM_CLEARANCE``); it ranks with the position.
        """
        target = np.asarray(target, dtype=float)
        rng = np.random.default_rng(seed)
        starts = [np.clip(q0 if q0 is not None else np.zeros(6), self.lower, self.upper)]
        starts += [rng.uniform(self.lower, self.upper) for _ in range(restarts)]
        best: IKResult | None = None
        best_score = np.inf
        for start in starts:
            if forward is not None or down is not None:
                # reach the position first (robust), then turn the hand from there
                start = self._solve(start, target, None, None, floor_z, orientation_weight, iterations // 4)[0].q
            res, floor_miss = self._solve(start, target, forward, down, floor_z, orientation_weight, iterations)
            score = res.position_error + 0.01 * res.direction_error + 10.0 * floor_miss
            if score < best_score:
                best, best_score = res, score
            if res.position_error < 5e-4 and floor_miss < 1e-4 and (forward is None or res.direction_error < 0.1):
                break
        assert best is not None
        return best

    def _floor_rows(self, frames: list[np.ndarray], floor_z: float) -> tuple[np.ndarray, np.ndarray]:
        """Rows (z-Jacobians) and errors of the forearm points that sit below the floor.

        The floor is the table top: it begins at the table's near edge, so points in front
        of the robot's body (x below the edge) may go lower.
        """
        rows, errs = [], []
        origins = [f[:3, 3].tolist() for f in frames]  # the points on floats: the same arithmetic, cheaper
        for k, frac in FLOOR_POINTS:
            a = origins[k]
            p = a if frac == 0.0 else [(1 - frac) * x + frac * y for x, y in zip(a, origins[k + 1])]
            if p[0] < self.floor_edge_x:
                continue
            miss = floor_z + FOREARM_CLEARANCE - p[2]
            if miss > 0:
                row = np.zeros(6)
                for j in range(k + 1):
                    w = frames[j][:3, :3] @ self._axes[j]
                    d = np.array(p) - frames[j][:3, 3]
                    row[j] = w[0] * d[1] - w[1] * d[0]  # z of w x d
                rows.append(row)
                errs.append(miss)
        return np.array(rows).reshape(-1, 6), np.array(errs)

    def _linearise(self, q, target, forward, down, floor_z) -> tuple:
        """What a step needs from the pose ``q``: the Jacobian, the position error, the floor
        rows and errors, the orientation errors (it depends on ``q`` only, so the retries of
        one iteration share it). ``forward``, ``down``: unit vectors (lists) or None."""
        frames, tool = self.frames(q)
        _, J = self._jacobian(q, frames, tool)
        fr, fe = self._floor_rows(frames, floor_z) if floor_z is not None else (None, ())
        eo = [_cross3(tool[:3, col].tolist(), want) for want, col in ((forward, 2), (down, 1)) if want is not None]
        return J, target - tool[:3, 3], fr, fe, eo

    def _step(self, lin: tuple, free, w, lam) -> np.ndarray:
        """Task-priority step from a linearisation: position (and floor clearance) first,
        orientation in their null space; joints not in ``free`` (pinned at a limit) get no
        share of it."""
        J, e_pos, fr, fe, eo = lin
        J = J * free[None, :]
        if len(fe):
            A, e = np.vstack([J[:3], fr * free[None, :]]), np.concatenate([e_pos, fe])
        else:  # as np.vstack / np.concatenate of one block give them (C-contiguous copies)
            A, e = J[:3], e_pos
        A_pinv = A.T @ np.linalg.inv(A @ A.T + _scaled_eye(lam * lam, A.shape[0]))
        dq = A_pinv @ e
        if eo:
            Jo = np.vstack([J[3:]] * len(eo)) * w
            e_o = np.concatenate(eo) * w
            N = _scaled_eye(1.0, 6) - A_pinv @ A
            JoN = Jo @ N
            dq2 = JoN.T @ np.linalg.solve(JoN @ JoN.T + _scaled_eye(0.05, JoN.shape[0]), e_o - Jo @ dq)
            dq = dq + N @ dq2
        return dq

    def _solve(self, q, target, forward, down, floor_z, w, iterations) -> tuple[IKResult, float]:
        q = q.copy()
        # the wanted directions as unit vectors on floats, made once
        forward_n, down_n = (None if v is None else (np.asarray(v, float) / np.linalg.norm(v)).tolist()
                             for v in (forward, down))
        lam = 0.01
        for _ in range(iterations):
            free = np.ones(6, bool)
            lin = self._linearise(q, target, forward_n, down_n, floor_z)
            for _ in range(3):  # joints pinned at a limit and pushed outward drop out of the solve
                dq = self._step(lin, free.astype(float), w, lam) * free
                out = ((q + dq < self.lower) & (dq < 0)) | ((q + dq > self.upper) & (dq > 0))
                if not (out & free).any():
                    break
                free &= ~out
            step = np.linalg.norm(dq)
            if step > 0.2:
                dq *= 0.2 / step
            q = np.clip(q + dq, self.lower, self.upper)
            if step < 1e-7:
                break
        frames, tool = self.frames(q)
        pos_err = float(np.linalg.norm(target - tool[:3, 3]))
        dir_err = 0.0
        if forward is not None:
            f = np.asarray(forward, float) / np.linalg.norm(forward)
            dir_err = float(np.arccos(np.clip(tool[:3, 2] @ f, -1.0, 1.0)))
        floor_miss = 0.0
        if floor_z is not None:
            _, fe = self._floor_rows(frames, floor_z)
            floor_miss = float(fe.max()) if len(fe) else 0.0
        return IKResult(q, pos_err, dir_err), floor_miss


@lru_cache(maxsize=16)
def _scaled_eye(scale: float, n: int) -> np.ndarray:
    """``scale * np.eye(n)``, made once (read-only)."""
    out = scale * np.eye(n)
    out.setflags(write=False)
    return out


@lru_cache(maxsize=1)
def arm_kinematics() -> ArmKinematics:
    """The arm's kinematics from the shipped URDF (parsed once per process)."""
    return ArmKinematics()
