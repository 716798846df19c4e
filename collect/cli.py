"""Command line of the corpus collector (``python -m collect``, ``nico-collect``)."""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def _demo(args: argparse.Namespace) -> int:
    """A short scripted episode in the headless scene: reach over the marked spot and back."""
    from nico_sim.kinematics import ARM_JOINTS, arm_kinematics
    from nico_sim.motors import EMIL_MOTORS
    from nico_sim.world import World

    t0 = time.perf_counter()
    with World(seed=args.seed) as world:
        robot = world.robot
        above = world.marked_spot + np.array([0.0, 0.0, 0.10])
        res = arm_kinematics().ik(above, forward=(1, 0, 0), down=(0, 0, -1))
        home = robot.home_pose(world.marked_spot)
        readings = []
        for goal in (dict(zip(ARM_JOINTS, res.q)), {m: home[m] for m in ARM_JOINTS}):
            robot.command_many(goal, speed=1.0)
            for _ in range(60):  # 2 s at 30 Hz, 8 physics steps per reading
                world.step(8)
                readings.append(robot.read()[0])
        tool = robot.link_pose("r_grasp_point")[0]
    pos = np.degrees(np.array(readings))
    print("DEMO ONLY: the corpus collector is not built yet; no corpus was written.")
    print(f"ran one scripted reach episode: {len(readings)} motor readings at 30 Hz "
          f"({world.time:.1f} s simulated, {time.perf_counter() - t0:.2f} s wall, headless PyBullet DIRECT)")
    for i, m in enumerate(EMIL_MOTORS):
        print(f"  {m:18s} range {pos[:, i].min():7.1f} .. {pos[:, i].max():7.1f} deg")
    print(f"hand back at {np.round(tool, 3).tolist()} m (marked spot {np.round(world.marked_spot, 3).tolist()})")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m collect", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="run one short scripted episode (no corpus is written)")
    demo.add_argument("--seed", type=int, default=0)
    demo.set_defaults(func=_demo)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
