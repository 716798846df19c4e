"""Eye and teacher cameras: geometry, ground-truth boxes, table crop, determinism, renderers."""
from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

from nico_sim import rates
from nico_sim.render import camera_geometry as geo
from nico_sim.render import cameras as cam
from nico_sim.render import ground_truth as gt
from nico_sim.render import renderers
from nico_sim.render.eyes import EYES
from nico_sim.world import World

HALF = 0.025  # the test box: a 5 cm cube


def add_box(bc, position, half=HALF, rgba=(0.1, 0.3, 0.9, 1.0), mass=0.05) -> int:
    """A coloured box body (the object catalogue is not used here)."""
    ext = [half] * 3
    col = bc.createCollisionShape(bc.GEOM_BOX, halfExtents=ext) if mass > 0 else -1
    vis = bc.createVisualShape(bc.GEOM_BOX, halfExtents=ext, rgbaColor=list(rgba))
    return bc.createMultiBody(mass, col, vis, basePosition=list(map(float, position)))


def box_on_spot(w: World, dx: float = 0.0, dy: float = 0.0) -> int:
    return add_box(w.bc, w.marked_spot + np.array([dx, dy, HALF]))


def move(w: World, body: int, position) -> None:
    w.bc.resetBasePositionAndOrientation(body, list(map(float, position)), (0, 0, 0, 1))


@pytest.fixture
def scene(world):
    """The world, its eye cameras at the default settings and a box on the marked spot."""
    box = box_on_spot(world)
    return world, cam.EyeCameras(world.bc, world.robot, cam.CameraSettings(), world.marked_spot), box


# --- settings ---------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, word", [
    (dict(width=191), "width 191"), (dict(height=0), "height 0"), (dict(renderer="opengl"), "'opengl'"),
    (dict(fov_deg=180.0), "fov_deg 180"), (dict(near=0.0), "near 0"),
])
def test_bad_settings_name_the_value(kwargs, word):
    with pytest.raises(ValueError, match=word):
        cam.CameraSettings(**kwargs)


def test_field_of_view_is_horizontal_and_frames_come_every_8_steps():
    s = cam.CameraSettings(192, 144, fov_deg=90.0)
    assert s.vertical_fov_deg == pytest.approx(math.degrees(2 * math.atan(144 / 192)))
    view = s.view("x", (0, 0, 0), (1, 0, 0), (0, 0, 1))
    # points 45 degrees to the left/right of the view axis land on the image's side edges
    xy, depth = view.project(np.array([[1.0, 1.0, 0.0], [1.0, -1.0, 0.0], [1.0, 0.0, 0.0]]))
    assert xy[0, 0] == pytest.approx(0.0, abs=1.0) and xy[1, 0] == pytest.approx(192, abs=1.0)
    assert xy[2, 0] == pytest.approx(96, abs=1.0) and np.allclose(depth, 1.0)
    assert rates.STEPS_PER_FRAME == 8 and rates.STEPS_PER_FRAME * rates.TIME_STEP == pytest.approx(1 / rates.FPS)


# --- frames -----------------------------------------------------------------------------

def test_frames_have_the_set_size_and_segmentation_only_in_the_right_eye(world):
    eyes = cam.EyeCameras(world.bc, world.robot, cam.CameraSettings(160, 128))
    frames = eyes.render_all()
    assert frames["left"].rgb.shape == (128, 160, 3) and frames["left"].rgb.dtype == np.uint8
    assert frames["left"].seg is None
    assert frames["right"].seg.shape == (128, 160) and frames["right"].seg.dtype == np.int32
    with pytest.raises(ValueError, match="no segmentation mask"):
        eyes.object_box(frames["left"], world.table)
    assert eyes.record()["renderer_info"] == {"renderer": "tiny"}


def test_box_contains_the_object_and_its_projected_centre(scene):
    w, eyes, box = scene
    frame = eyes.render("right")
    b = eyes.object_box(frame, box)
    ys, xs = np.nonzero(frame.seg == box)
    assert len(xs) == b.visible_pixels > 100
    assert (b.x0, b.y0, b.x1, b.y1) == (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
    cx, cy = b.center
    assert b.x0 <= cx < b.x1 and b.y0 <= cy < b.y1
    assert not (b.occluded or b.truncated or b.out_of_view)
    assert b.visible_fraction > 0.95
    # the projected outline agrees with what the renderer drew
    sil = gt.project_silhouette(w.bc, box, frame.camera)
    drawn = frame.seg == box
    assert (drawn & sil.mask).sum() / (drawn | sil.mask).sum() > 0.9


def test_box_moves_up_when_the_object_is_pushed_away(scene):
    w, eyes, box = scene
    before = eyes.object_box(eyes.render("right"), box)
    move(w, box, w.marked_spot + (0.05, 0.0, HALF))
    after = eyes.object_box(eyes.render("right"), box)
    assert after.box_center[1] < before.box_center[1] - 3
    assert after.y0 < before.y0 and after.center[1] < before.center[1]


def test_the_eyes_see_the_table_from_slightly_different_positions(scene):
    w, eyes, box = scene
    left = eyes.render("left", segmentation=True)
    right = eyes.render("right")
    lb, rb = eyes.object_box(left, box), eyes.object_box(right, box)
    # the left eye sits to the robot's left, so the object appears further right in it
    disparity = lb.box_center[0] - rb.box_center[0]
    assert 3 < disparity < 40
    assert abs(lb.box_center[1] - rb.box_center[1]) < 3
    assert np.abs(left.rgb.astype(int) - right.rgb.astype(int)).mean() > 1.0


def test_out_of_view_objects_are_marked(scene):
    w, eyes, box = scene
    for where in ((-0.6, 0.0, 0.8), (0.36, 1.5, 0.45)):  # behind the robot; far to its left
        move(w, box, where)
        b = eyes.object_box(eyes.render("right"), box)
        assert b.out_of_view and b.rect == geo.NO_BOX and b.visible_pixels == 0
        assert b.visible_fraction == 0.0 or math.isnan(b.visible_fraction)


def test_an_object_cut_by_the_image_border_is_truncated_not_occluded(scene):
    w, eyes, box = scene
    view = eyes.camera("right")
    for dy in np.arange(0.0, 0.6, 0.01):  # slide it to the robot's left until it meets the edge
        move(w, box, w.marked_spot + (0.0, dy, HALF))
        sil = gt.project_silhouette(w.bc, box, view)
        if sil.box[0] < 0 < sil.box[2]:
            break
    b = eyes.object_box(eyes.render("right"), box)
    assert b.truncated and not b.occluded and not b.out_of_view
    assert b.x0 == 0 and b.full_box[0] < 0 and b.visible_fraction < 1.0


def test_a_box_in_front_marks_the_object_occluded(scene):
    w, eyes, box = scene
    eye, _ = geo.eye_pose(w.robot, "right")
    target = w.marked_spot + (0.0, 0.0, HALF)
    # a small floating box a third of the way from the object to the eye, off to one side
    blocker = add_box(w.bc, target + (eye - target) / 3 + (0.0, 0.015, 0.0), half=0.012,
                      rgba=(0.9, 0.2, 0.2, 1.0), mass=0.0)
    frame = eyes.render("right")
    b = eyes.object_box(frame, box)
    assert (frame.seg == blocker).any()
    assert b.occluded and not b.out_of_view and not b.truncated
    assert b.visible_pixels < b.silhouette_pixels and b.hidden_pixels > 0
    full = np.array(b.full_box)
    assert (b.x1 - b.x0) * (b.y1 - b.y0) <= (full[2] - full[0]) * (full[3] - full[1])
    # hidden entirely behind a bigger box: out of view and occluded
    w.bc.removeBody(blocker)
    add_box(w.bc, target + (eye - target) / 3, half=0.04, mass=0.0)
    b = eyes.object_box(eyes.render("right"), box)
    assert b.out_of_view and b.occluded and b.rect == geo.NO_BOX and b.silhouette_pixels > 100


def test_moving_the_head_moves_the_view(scene):
    w, eyes, box = scene
    before = eyes.render("right")
    b0 = eyes.object_box(before, box)
    q0 = w.robot.joint_angles(("head_z", "head_y"))
    pose0 = geo.eye_pose(w.robot, "right")
    w.robot.command("head_z", float(q0[0]) + 0.3)  # turn the head to the robot's left
    w.step(240)
    after = eyes.render("right")
    b1 = eyes.object_box(after, box)
    assert w.robot.joint_angles(("head_z",))[0] > q0[0] + 0.2
    assert b1.box_center[0] > b0.box_center[0] + 10  # the scene slides to the right
    assert np.abs(after.rgb.astype(int) - before.rgb.astype(int)).mean() > 1.0
    # the eye pose at other head angles is predicted without moving the head
    pos, rot = geo.eye_pose_at(w.robot, "right", *q0)
    assert np.allclose(pos, pose0[0], atol=1e-5) and np.allclose(rot, pose0[1], atol=1e-5)


def test_table_crop_is_fixed_even_and_shows_the_marked_spot(scene):
    w, eyes, box = scene
    crops = dict(eyes.settings.table_crops)
    frame = eyes.render("right")
    b = eyes.object_box(frame, box)
    for eye in EYES:
        x0, y0, x1, y1 = crops[eye]
        assert 0 <= x0 < x1 <= 192 and 0 <= y0 < y1 <= 144
        assert (x1 - x0) % 2 == 0 and (y1 - y0) % 2 == 0 and (x1 - x0) * (y1 - y0) >= 0.25 * 192 * 144
    assert eyes.settings.table_crop_rect("right") == crops["right"]
    x0, y0, x1, y1 = crops["right"]
    assert x0 <= b.x0 and b.x1 <= x1 and y0 <= b.y0 and b.y1 <= y1
    table = eyes.table_view(frame)
    assert table.shape == (y1 - y0, x1 - x0, 3)
    assert np.array_equal(table, frame.rgb[y0:y1, x0:x1])
    # the crop belongs to the home head pose, not to wherever the head is now
    w.robot.command("head_z", 0.4)
    w.step(120)
    again = cam.EyeCameras(w.bc, w.robot, cam.CameraSettings(), w.marked_spot).settings
    assert dict(again.table_crops) == crops and hash(again) == hash(eyes.settings)
    with pytest.raises(ValueError, match="crop rectangle"):
        geo.crop(frame.rgb, (0, 0, 500, 10))


def test_teacher_sees_robot_table_and_object(scene):
    w, _eyes, box = scene
    teacher = cam.TeacherCamera(w.bc)
    frame = teacher.render(segmentation=True)
    seen = set(np.unique(frame.seg))
    assert {w.robot_id, w.table, box} <= seen
    assert teacher.eye[0] > w.marked_spot[0] + 0.4 and teacher.eye[2] > 1.0  # across the table, adult height
    assert teacher.render().seg is None


def _render_everything(seed: int) -> list[np.ndarray]:
    with World(seed) as w:
        box = box_on_spot(w)
        eyes = cam.EyeCameras(w.bc, w.robot)
        w.step(16)
        frames = eyes.render_all()
        out = [frames["left"].rgb, frames["right"].rgb, frames["right"].seg, cam.TeacherCamera(w.bc).render().rgb]
        b = eyes.object_box(frames["right"], box)
        return out + [np.array(b.rect + b.full_box + (b.visible_pixels, b.silhouette_pixels))]


def test_same_seed_renders_the_same_pixels():
    first, second = _render_everything(3), _render_everything(3)
    for a, b in zip(first, second):
        assert np.array_equal(a, b)


# --- renderers --------------------------------------------------------------------------

def world_with_renderer(renderer: str) -> World:
    """A World whose client is prepared for the renderer before its bodies are built."""
    return World(seed=0, renderer=renderer)


def test_egl_without_preparation_is_a_clear_error(world):
    with pytest.raises(renderers.RendererUnavailableError, match="prepare_renderer"):
        cam.EyeCameras(world.bc, world.robot, cam.CameraSettings(renderer="egl"))
    with pytest.raises(renderers.RendererUnavailableError, match="before creating any"):
        renderers.prepare_renderer(world.bc, "egl")


def test_egl_where_the_plugin_is_missing_is_a_clear_error(monkeypatch):
    monkeypatch.setattr(renderers, "_egl_plugin_path", lambda: None)
    monkeypatch.setattr(renderers, "_EGL_PROBE", None)
    with pytest.raises(renderers.RendererUnavailableError, match="not installed.*renderer='tiny'"):
        with world_with_renderer("egl"):
            pass


def test_egl_renders_and_is_recorded_or_refuses_clearly():
    # Loading the EGL plugin (Mesa's llvmpipe here) into a process that later runs torch
    # crashes it, so the EGL render runs in a child process of its own.
    if os.environ.get("NICO_EGL_CHILD") != "1":
        child = subprocess.run(
            [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"{__file__}::{sys._getframe().f_code.co_name}"],
            env={**os.environ, "NICO_EGL_CHILD": "1"}, capture_output=True, text=True, timeout=300,
        )
        assert child.returncode == 0, child.stdout[-3000:] + child.stderr[-2000:]
        return
    with World(0) as w:
        box_on_spot(w)
        tiny = cam.EyeCameras(w.bc, w.robot).render("left").rgb
    try:
        ctx = world_with_renderer("egl")
        w = ctx.__enter__()
    except renderers.RendererUnavailableError as err:  # a machine without a working EGL driver
        assert "renderer 'egl'" in str(err) and "tiny" in str(err)
        return
    try:
        box = box_on_spot(w)
        eyes = cam.EyeCameras(w.bc, w.robot, cam.CameraSettings(renderer="egl"))
        assert eyes.renderer_info["renderer"] == "egl" and "gl_renderer" in eyes.renderer_info
        assert eyes.record()["renderer"] == "egl"
        frame = eyes.render("right")
        b = eyes.object_box(frame, box)
        assert not b.out_of_view and not b.occluded
        left = eyes.render("left").rgb
        assert left.shape == tiny.shape and not np.array_equal(left, tiny)
        with pytest.raises(renderers.RendererUnavailableError, match="renderer 'tiny'"):
            cam.EyeCameras(w.bc, w.robot, cam.CameraSettings(renderer="tiny"))
    finally:
        ctx.__exit__(None, None, None)


def test_a_frame_rendered_into_a_given_array_is_that_array_with_the_same_pixels(scene):
    w, eyes, _box = scene
    plain = eyes.render("right")
    out = np.zeros_like(plain.rgb)
    into = eyes.render("right", out=out)
    assert into.rgb is out and np.array_equal(out, plain.rgb) and np.array_equal(into.seg, plain.seg)
    with pytest.raises(ValueError, match="out of shape"):
        eyes.render("left", out=np.zeros((4, 4, 3), np.uint8))


def test_a_box_in_a_mask_without_a_silhouette_knows_only_the_visible_part():
    seg = np.full((6, 8), -1, np.int32)
    seg[1:3, 2:5] = 7
    b = gt.box_in_mask(seg, 7)
    assert b.rect == (2, 1, 5, 3) and b.visible_pixels == 6
    assert b.full_box == geo.NO_BOX and b.silhouette_pixels == -1 and math.isnan(b.visible_fraction)
    assert not (b.occluded or b.truncated or b.out_of_view)
    assert gt.box_in_mask(seg, 8).out_of_view and gt.box_in_mask(seg, 8).rect == geo.NO_BOX
