"""Contact sheet of the 30 objects on the table, and a table of their rest poses.

    .venv/bin/python scripts/object_sheet.py [--out out/objects_contact_sheet.png] [--seed 0]

For every object: spawn it on the marked spot (seeded placement), let it settle, print
its rest position, yaw, mass and the number of contact points with the table, and render
it from a camera above the table's edge; the 30 views are tiled into one labelled image.
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path

import cv2
import numpy as np

from nico_sim.objects import catalog, spawn
from nico_sim.world import World

TILE = 160


def render_object(world, size: int = TILE) -> np.ndarray:
    bc = world.bc
    target = world.marked_spot + np.array([0.0, 0.0, 0.025])
    eye = target + np.array([-0.14, 0.10, 0.14])
    view = bc.computeViewMatrix(eye.tolist(), target.tolist(), [0, 0, 1])
    proj = bc.computeProjectionMatrixFOV(50, 1.0, 0.01, 2.0)
    _, _, rgb, _, _ = bc.getCameraImage(size, size, view, proj, renderer=bc.ER_TINY_RENDERER,
                                        flags=bc.ER_NO_SEGMENTATION_MASK)
    return np.asarray(rgb, np.uint8).reshape(size, size, 4)[..., :3]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/objects_contact_sheet.png"))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    tiles = []
    print(f"{'object':20s} {'x':>7s} {'y':>7s} {'z':>7s} {'yaw':>6s} {'mass':>6s} contacts")
    for name, spec in catalog().items():
        with World(seed=args.seed) as w:
            obj = spawn(w, name, seed=args.seed)
            pos, orn = w.bc.getBasePositionAndOrientation(obj.body)
            yaw = math.degrees(w.bc.getEulerFromQuaternion(orn)[2])
            contacts = len(w.bc.getContactPoints(obj.body, w.table))
            print(f"{name:20s} {pos[0]:7.4f} {pos[1]:7.4f} {pos[2]:7.4f} {yaw:6.1f} {spec.mass:6.3f} {contacts:4d}")
            img = np.ascontiguousarray(render_object(w))
        cv2.putText(img, name, (4, TILE - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (0, 0, 0), 1, cv2.LINE_AA)
        tiles.append(img)
    rows = [np.hstack(tiles[i : i + 6]) for i in range(0, len(tiles), 6)]
    sheet = np.vstack(rows)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    print(f"wrote {args.out} ({sheet.shape[1]}x{sheet.shape[0]})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
