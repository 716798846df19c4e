"""The 3-axis fingertip touch sensor (the real NICO carries an OptoForce sensor on a finger).

The sensor sits on the tip of the upper index finger (``r_indexfinger_distal``). It samples
at 100 Hz: each sample is the sum of the contact forces (normal plus both friction
directions) that other bodies exert on that segment, expressed in the segment's frame
(x across the finger towards the palm's thumb side when curled, z along the finger), in
sensor counts of 1 mN, with 5 counts of noise. ``touch_count`` counts samples since the
start, ``touch_time`` is the simulated time of the latest sample.
"""
from __future__ import annotations

import numpy as np

TOUCH_LINK = "r_indexfinger_distal"
SAMPLE_RATE_HZ = 100.0
COUNTS_PER_NEWTON = 1000.0
NOISE_COUNTS = 5.0


class TouchSensor:
    """Samples the fingertip's contact force at 100 Hz of simulated time."""

    def __init__(self, world, seed: int):
        self.world = world
        self.rng = np.random.default_rng(seed)
        self.link = world.robot.link_index[TOUCH_LINK]
        self.count = 0
        self.last_time = 0.0
        self.last = np.zeros(3)
        self._next = 0.0

    def force_world(self) -> np.ndarray:
        """Total contact force on the fingertip now, world frame (N)."""
        bc, body = self.world.bc, self.world.robot.body
        total = np.zeros(3)
        for c in bc.getContactPoints(bodyA=body, linkIndexA=self.link):
            if c[2] == body:
                continue
            # contact normal points from B to A: the force on A (the finger) is along it
            total += c[9] * np.asarray(c[7]) + c[10] * np.asarray(c[11]) + c[12] * np.asarray(c[13])
        return total

    def update(self) -> None:
        """Call once per physics step: takes a sample whenever 10 ms have passed."""
        t = self.world.time
        if t + 1e-12 < self._next:
            return
        _, quat = self.world.robot.link_pose(TOUCH_LINK)
        R = np.array(self.world.bc.getMatrixFromQuaternion(quat)).reshape(3, 3)
        local = R.T @ self.force_world()
        self.last = np.round(local * COUNTS_PER_NEWTON + self.rng.normal(0.0, NOISE_COUNTS, 3))
        self.count += 1
        self.last_time = t
        self._next += 1.0 / SAMPLE_RATE_HZ

    def reading(self) -> tuple[float, int, np.ndarray]:
        """(time of the latest sample, samples so far, force in counts [x, y, z])."""
        return self.last_time, self.count, self.last.copy()
