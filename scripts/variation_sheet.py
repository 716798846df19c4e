"""Contact sheets of the scene variation: the right eye's view of the placed object for a
row of drawn values per knob, the caregiver's (teacher) view for the room and the
distractors, and the four scene variants.

    .venv/bin/python scripts/variation_sheet.py [--object "red car"] [--out docs/images/variation.png] [--seen 3]

Each tile is the scene an episode starts from (the object and any distractors put down and
settled, before the arm moves), rendered as the corpus's right eye or teacher camera renders
it (192x144, TinyRenderer), with the values drawn for seeds 1..N
(``nico_sim.variation.draw_variation``) or a variant's preset. ``--seen N`` also counts, for
every catalog object and N draws each, the distractors that an eye and the teacher camera
see there (their ids in the segmentation masks, at 96x72).
"""
from __future__ import annotations

import argparse
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from nico_sim.episode import put_objects, varied_placement
from nico_sim.objects import object_names
from nico_sim.objects.spawn import SETTLE_STEPS
from nico_sim.recording import varied_camera, vary_scene
from nico_sim.render.cameras import CameraSettings, EyeCameras, TeacherCamera
from nico_sim.variation import SCENE_VARIANTS, draw_variation
from nico_sim.world import World

# (knob, view) per row
ROWS = (("placement", "right"), ("lighting", "right"), ("camera", "right"), ("texture", "right"),
        ("room", "right"), ("room", "teacher"), ("distractors", "right"), ("distractors", "teacher"))


@contextmanager
def settled_scene(object_name: str, variation, seed: int = 0) -> Iterator[World]:
    """A world of the varied scene with the object (and distractors) put down and settled."""
    with World(seed=0) as world:
        vary_scene(world, variation)
        put_objects(world, object_name, varied_placement(variation, seed), variation)
        world.step(SETTLE_STEPS)
        yield world


def first_view(object_name: str, variation, seed: int = 0, view: str = "right") -> np.ndarray:
    """The right eye's (or the teacher camera's) RGB frame of the settled object in the varied scene."""
    camera = varied_camera(CameraSettings(), variation)
    with settled_scene(object_name, variation, seed) as world:
        if view == "teacher":
            return TeacherCamera(world.bc, camera).render().rgb.copy()
        eyes = EyeCameras(world.bc, world.robot, camera, world.marked_spot)
        return eyes.render("right").rgb.copy()


def distractors_seen(draws: int) -> tuple[int, int, int]:
    """(distractors drawn, seen by an eye, seen by the teacher camera) over every catalog
    object with draw seeds 0..draws-1."""
    camera = CameraSettings(width=96, height=72)
    drawn = eye = teacher = 0
    for name in object_names():
        for seed in range(draws):
            v = draw_variation(["distractors"], seed, object_name=name)
            with settled_scene(name, v) as world:
                n = world.bc.getNumBodies()
                ids = set(range(n - len(v.distractors), n))  # put down last
                eyes = EyeCameras(world.bc, world.robot, camera, world.marked_spot)
                in_eyes = set(np.unique(eyes.render("left", segmentation=True).seg)) | set(np.unique(eyes.render("right").seg))
                in_teacher = set(np.unique(TeacherCamera(world.bc, camera).render(segmentation=True).seg))
            drawn += len(ids)
            eye += len(ids & in_eyes)
            teacher += len(ids & in_teacher)
    return drawn, eye, teacher


def _label(img: np.ndarray, text: str) -> np.ndarray:
    img = np.ascontiguousarray(img)
    cv2.putText(img, text, (3, img.shape[0] - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--object", default="red car")
    ap.add_argument("--values", type=int, default=5, help="drawn values per knob (default 5)")
    ap.add_argument("--out", type=Path, default=Path("docs/images/variation.png"))
    ap.add_argument("--seen", type=int, default=0, metavar="N", help="count the distractors the cameras see (N draws per object)")
    args = ap.parse_args()
    rows = []
    for knob, view in ROWS:
        where = "" if view == "right" else f" ({view})"
        tiles = [_label(first_view(args.object, draw_variation([], 0), view=view), f"{knob}: none{where}")]
        for seed in range(1, args.values + 1):
            drawn = draw_variation([knob], seed, object_name=args.object)
            tiles.append(_label(first_view(args.object, drawn, view=view), f"{knob} #{seed}{where}"))
        rows.append(np.hstack(tiles))
    variants = [_label(first_view(args.object, v), f"variant {name}") for name, v in SCENE_VARIANTS.items()]
    blank = np.full_like(variants[0], 255)
    rows.append(np.hstack(variants + [blank] * (args.values + 1 - len(variants))))
    sheet = np.vstack(rows)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    print(f"wrote {args.out} ({sheet.shape[1]}x{sheet.shape[0]})")
    if args.seen:
        drawn, eye, teacher = distractors_seen(args.seen)
        print(f"distractors: {drawn} drawn ({len(object_names())} objects x {args.seen} draws), "
              f"{eye} seen by an eye, {teacher} by the teacher camera")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
