"""Physics step cost of the NICO scene, as a ratio to a floor measured in the same run.

Floor: PyBullet's own small arm scene (pybullet_data's KUKA iiwa on a plane), DIRECT,
1/240 s steps. Prints figures; asserts nothing.
"""
from __future__ import annotations

import time

import pybullet as p
import pybullet_data
from cpu_info import print_header
from pybullet_utils import bullet_client

from nico_sim.world import World

STEPS = 2000


def _time_steps(step, n=STEPS) -> float:
    step()
    t = time.perf_counter()
    for _ in range(n):
        step()
    return (time.perf_counter() - t) / n


def floor_us() -> float:
    bc = bullet_client.BulletClient(connection_mode=p.DIRECT)
    bc.setAdditionalSearchPath(pybullet_data.getDataPath())
    bc.setGravity(0, 0, -9.81)
    bc.loadURDF("plane.urdf")
    bc.loadURDF("kuka_iiwa/model.urdf", useFixedBase=True)
    dt = _time_steps(bc.stepSimulation)
    bc.disconnect()
    return dt * 1e6


def scene_us() -> float:
    with World(seed=0) as w:
        return _time_steps(w.bc.stepSimulation) * 1e6


if __name__ == "__main__":
    print_header({"physics": f"PyBullet {p.getAPIVersion()} DIRECT stepSimulation (one code path, no ISA dispatch)"})
    f = floor_us()
    s = scene_us()
    print(f"floor (KUKA iiwa + plane) stepSimulation: {f:8.1f} us/step")
    print(f"NICO scene (robot + table)  stepSimulation: {s:8.1f} us/step   ratio {s / f:5.2f}x")
    print(f"-> physics for a 25 s episode (6000 steps): {s * 6000 / 1e6:.2f} s")
