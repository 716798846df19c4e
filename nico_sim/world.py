"""The headless scene: one PyBullet DIRECT client with the table and the seated robot.

Fixed physics step of 1/240 s, the engine's determinism settings on, gravity, and a
seeded random generator for everything random in the scene. One client per process:
opening a second World while one is open is an error. ``renderer`` ("tiny" or "egl")
prepares the client for the cameras' renderer before any body is loaded.
"""
from __future__ import annotations

import numpy as np

from . import urdf_builder as ub
from ._pybullet import BulletClient, c_output_silenced, p
from .rates import TIME_STEP
from .render.renderers import prepare_renderer
from .robot import Robot

SOLVER_ITERATIONS = 100
TABLE_FRICTION = 0.45
FINGER_FRICTION = 1.5
FINGER_STOP_FORCE = 20.0  # N m the finger joints' end stops can resist

_open_worlds = 0


class World:
    """Table, robot and (later) one object, stepped at 1/240 s without any display."""

    def __init__(self, seed: int = 0, renderer: str = "tiny"):
        global _open_worlds
        if _open_worlds:
            raise RuntimeError("a World is already open in this process; close it first (one PyBullet client per process)")
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        with c_output_silenced():
            self.bc = BulletClient(connection_mode=p.DIRECT)
        _open_worlds += 1
        self._closed = False
        self.renderer = renderer
        if renderer != "tiny":  # the EGL plugin must be loaded before any body exists
            try:
                prepare_renderer(self.bc, renderer)
            except Exception:
                self.close()
                raise
        bc = self.bc
        bc.resetSimulation()
        bc.setPhysicsEngineParameter(
            fixedTimeStep=TIME_STEP, numSolverIterations=SOLVER_ITERATIONS, deterministicOverlappingPairs=1,
            numSubSteps=0,
        )
        bc.setGravity(0, 0, -9.81)
        self.table = bc.loadURDF(str(ub.TABLE_URDF), useFixedBase=True)
        flags = bc.URDF_USE_SELF_COLLISION | bc.URDF_USE_SELF_COLLISION_EXCLUDE_ALL_PARENTS | bc.URDF_USE_INERTIA_FROM_FILE
        self.robot_id = bc.loadURDF(str(ub.ROBOT_URDF), useFixedBase=True, flags=flags)
        self.robot = Robot(bc, self.robot_id)
        bc.changeDynamics(self.table, -1, lateralFriction=TABLE_FRICTION)
        for j, idx in self.robot.joint_index.items():
            if j in ub.FINGER_SEGMENTS:
                # PyBullet's joint limits are soft; a finger's mechanical stop must hold against
                # an object pressed into the open hand
                bc.changeDynamics(self.robot_id, idx, lateralFriction=FINGER_FRICTION)
                bc.changeDynamics(self.robot_id, idx, jointLimitForce=FINGER_STOP_FORCE)
        self.marked_spot = np.array(
            bc.getLinkState(self.table, 0, computeForwardKinematics=1)[4], dtype=float
        ) - np.array([0.0, 0.0, 0.00025])
        self.steps = 0
        self.robot.reset(self.robot.home_pose(self.marked_spot))

    @property
    def time(self) -> float:
        """Simulated seconds since the world was created."""
        return self.steps * TIME_STEP

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.bc.stepSimulation()
        self.steps += n

    def close(self) -> None:
        global _open_worlds
        if not self._closed:
            self.bc.disconnect()
            self._closed = True
            _open_worlds -= 1

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
