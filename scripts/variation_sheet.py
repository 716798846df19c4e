"""Contact sheets of the scene variation: the right eye's view of the placed object for a
row of drawn values per knob, and the four scene variants.

    .venv/bin/python scripts/variation_sheet.py [--object "red car"] [--out docs/images/variation.png]

Each tile is the scene an episode starts from (the object put down and settled, before the
arm moves), rendered as the corpus's right eye renders it (192x144, TinyRenderer), with the
values drawn for seeds 1..N (``nico_sim.variation.draw_variation``) or a variant's preset.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from nico_sim.episode import varied_color, varied_placement
from nico_sim.objects.spawn import SETTLE_STEPS, spawn
from nico_sim.recording import varied_camera, vary_scene
from nico_sim.render.cameras import CameraSettings, EyeCameras
from nico_sim.variation import SCENE_VARIANTS, draw_variation
from nico_sim.world import World

KNOBS_SHOWN = ("placement", "lighting", "camera", "texture")


def first_view(object_name: str, variation, seed: int = 0) -> np.ndarray:
    """The right eye's RGB frame of the settled object in the varied scene."""
    camera = varied_camera(CameraSettings(), variation)
    with World(seed=0) as world:
        vary_scene(world, variation)
        spawn(world, object_name, seed, settle=False, placement=varied_placement(variation, seed),
              color=varied_color(object_name, variation))
        world.step(SETTLE_STEPS)
        eyes = EyeCameras(world.bc, world.robot, camera, world.marked_spot)
        return eyes.render("right").rgb.copy()


def _label(img: np.ndarray, text: str) -> np.ndarray:
    img = np.ascontiguousarray(img)
    cv2.putText(img, text, (3, img.shape[0] - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--object", default="red car")
    ap.add_argument("--values", type=int, default=5, help="drawn values per knob (default 5)")
    ap.add_argument("--out", type=Path, default=Path("docs/images/variation.png"))
    args = ap.parse_args()
    rows = []
    for knob in KNOBS_SHOWN:
        tiles = [_label(first_view(args.object, draw_variation([], 0)), f"{knob}: none")]
        for seed in range(1, args.values + 1):
            tiles.append(_label(first_view(args.object, draw_variation([knob], seed)), f"{knob} #{seed}"))
        rows.append(np.hstack(tiles))
    variants = [_label(first_view(args.object, v), f"variant {name}") for name, v in SCENE_VARIANTS.items()]
    blank = np.full_like(variants[0], 255)
    rows.append(np.hstack(variants + [blank] * (args.values + 1 - len(variants))))
    sheet = np.vstack(rows)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    print(f"wrote {args.out} ({sheet.shape[1]}x{sheet.shape[0]})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
