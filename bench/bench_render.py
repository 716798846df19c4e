"""Rendering cost of the cameras per 30 fps frame, as a ratio to a floor measured in the same run.

Per resolution: both eyes (right with its segmentation mask) plus the teacher camera, and
the ground-truth box of a test object in the right eye. Floor: one bare
``getCameraImage`` call of the same size on the same scene with the renderer under test
(default arguments, segmentation included), so "ratio" says how far a frame's three
images cost above three bare calls; "backdrop": the same frame with the table drawn once and
laid under it, as record_sample does (tiny only). In an "egl" client the plugin draws every image.
Prints figures; asserts nothing.

    python bench/bench_render.py [--renderer tiny|egl] [--frames N]
"""
from __future__ import annotations

import argparse
import time
from contextlib import contextmanager

import pybullet as p
from cpu_info import print_header

from nico_sim.rates import STEPS_PER_FRAME
from nico_sim.render import cameras as cam
from nico_sim.render import renderers
from nico_sim.render.backdrop import TableBackdrop
from nico_sim.world import World

SIZES = ((64, 48), (128, 96), (160, 128), (cam.DEFAULT_WIDTH, cam.DEFAULT_HEIGHT), (256, 192), (320, 240))


@contextmanager
def scene(renderer: str):
    """A World with a 5 cm box on the marked spot; for "egl" the plugin is loaded first."""
    w = World(seed=0, renderer=renderer)
    try:
        half = [0.025] * 3
        box = w.bc.createMultiBody(
            0.05, w.bc.createCollisionShape(p.GEOM_BOX, halfExtents=half),
            w.bc.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=[0.1, 0.3, 0.9, 1]),
            basePosition=(w.marked_spot + [0, 0, 0.025]).tolist())
        yield w, box
    finally:
        w.close()


def _ms(fn, n: int) -> float:
    fn()
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--renderer", choices=renderers.RENDERERS, default="tiny")
    ap.add_argument("--frames", type=int, default=30)
    args = ap.parse_args()
    with scene(args.renderer) as (w, box):
        bc = w.bc
        pb_renderer = p.ER_TINY_RENDERER if args.renderer == "tiny" else p.ER_BULLET_HARDWARE_OPENGL
        print_header({"renderer": f"{args.renderer} (PyBullet {'ER_TINY_RENDERER' if args.renderer == 'tiny' else 'EGL plugin'})"})
        print(f"renderer {args.renderer}; floor: bare getCameraImage of the same size, same renderer, defaults")
        totals = {}
        print(f"{'size':>9} {'floor ms':>9} {'left':>7} {'right+seg':>9} {'teacher':>8} {'box':>6} "
              f"{'frame ms':>9} {'ratio':>6} {'backdrop':>9} {'ratio':>6}")
        for width, height in SIZES:
            settings = cam.CameraSettings(width, height, renderer=args.renderer)
            eyes = cam.EyeCameras(bc, w.robot, settings, w.marked_spot)
            teacher = cam.TeacherCamera(bc, cam.CameraSettings(width, height, renderer=args.renderer,
                                                               fov_deg=cam.TEACHER_FOV_DEG))
            view, proj = eyes.camera("right").pybullet_matrices()
            floor = _ms(lambda: bc.getCameraImage(width, height, view, proj, renderer=pb_renderer), args.frames)
            left = _ms(lambda: eyes.render("left"), args.frames)
            right = _ms(lambda: eyes.render("right"), args.frames)
            tea = _ms(teacher.render, args.frames)
            frame = eyes.render("right")
            box_ms = _ms(lambda: eyes.object_box(frame, box), args.frames)

            def one_frame():
                frames = eyes.render_all()
                eyes.object_box(frames["right"], box)
                teacher.render()

            total = _ms(one_frame, args.frames)
            totals[(width, height)] = total
            laid = float("nan")
            if args.renderer == "tiny":  # the table drawn once and laid under each frame, as record_sample does
                with TableBackdrop(bc, w.table) as bd:
                    eyes = cam.EyeCameras(bc, w.robot, settings, w.marked_spot, bd)
                    teacher = cam.TeacherCamera(bc, teacher.settings, backdrop=bd)
                    laid = _ms(one_frame, args.frames)
            print(f"{width:>4}x{height:<4} {floor:9.2f} {left:7.2f} {right:9.2f} {tea:8.2f} {box_ms:6.2f} "
                  f"{total:9.2f} {total / (3 * floor):6.2f} {laid:9.2f} {laid / (3 * floor):6.2f}")
        settings = cam.CameraSettings(renderer=args.renderer, shadow=True)
        eyes = cam.EyeCameras(bc, w.robot, settings, w.marked_spot)
        plain = cam.EyeCameras(bc, w.robot, cam.CameraSettings(renderer=args.renderer), w.marked_spot)
        with_shadow = _ms(lambda: eyes.render("left"), args.frames)
        without = _ms(lambda: plain.render("left"), args.frames)
        print(f"shadow at the default size: left eye {with_shadow:.2f} ms with, {without:.2f} ms without "
              f"({with_shadow / without:.2f}x)")
        n_steps = STEPS_PER_FRAME
        t = _ms(lambda: w.step(n_steps), 20)
        print(f"for scale: the {n_steps} physics steps between two frames take {t:.2f} ms")
        default = totals[(cam.DEFAULT_WIDTH, cam.DEFAULT_HEIGHT)]
        print(f"-> cameras for a 25 s sample (750 frames) at the default {cam.DEFAULT_WIDTH}x{cam.DEFAULT_HEIGHT}: "
              f"{default * 750 / 1e3:.1f} s")


if __name__ == "__main__":
    main()
