"""The table drawn once and laid under each frame gives the frames of drawing it every time."""
from __future__ import annotations

import numpy as np
import pytest
from test_cameras import add_box, box_on_spot

from nico_sim import urdf_builder as ub
from nico_sim.kinematics import ARM_JOINTS
from nico_sim.render import cameras as cam
from nico_sim.render.backdrop import TableBackdrop
from nico_sim.render.table_textures import apply_table_texture
from nico_sim.world import World

SETTINGS = cam.CameraSettings(width=96, height=72)


def _frames(with_backdrop: bool, counts: dict | None = None, texture: str | None = None) -> list[np.ndarray]:
    """Both eyes and the teacher (colour and segmentation) at three arm poses, with a box
    on the marked spot, a box sunk halfway into the table top and, at the last pose, a sheet
    whose top lies 0.2 um under the table top (its pixels are near ties: those frames are drawn again)."""
    with World(seed=0) as w:
        if texture is not None:
            apply_table_texture(w.bc, w.table, texture)
        box_on_spot(w)
        add_box(w.bc, w.marked_spot + np.array([-0.08, 0.09, 0.0]), mass=0.0)  # half of it under the top
        bd = TableBackdrop(w.bc, w.table, texture) if with_backdrop else None
        eyes = cam.EyeCameras(w.bc, w.robot, SETTINGS, w.marked_spot, bd)
        teacher = cam.TeacherCamera(w.bc, SETTINGS, backdrop=bd)
        home = w.robot.joint_angles(ARM_JOINTS)
        out = []
        for lift in (0.0, -0.35, -0.7):  # the hand rises from the table and sweeps over it
            if lift == -0.7:  # the sheet, for the last pose only
                w.bc.createMultiBody(0.0, -1, w.bc.createVisualShape(w.bc.GEOM_BOX, halfExtents=[0.05, 0.04, 1e-6],
                                                                     rgbaColor=[0.9, 0.8, 0.1, 1]),
                                     basePosition=[float(w.marked_spot[0]) + 0.06, float(w.marked_spot[1]) - 0.1,
                                                   ub.TABLE_HEIGHT - 1.2e-6])
            for joint, q in zip(ARM_JOINTS, home):
                w.robot.command(joint, float(q) + (lift if joint == "r_shoulder_y" else 0.0))
            w.step(60)
            for frame in (eyes.render("left", segmentation=True), eyes.render("right"), teacher.render(segmentation=True)):
                out += [frame.rgb.copy(), frame.seg.copy()]
        if bd is not None:
            counts.update(laid=bd.laid, redrawn=bd.redrawn)
            bd.close()
        return out


def test_frames_with_the_table_laid_under_equal_frames_that_draw_it():
    counts = {}
    drawn, laid = _frames(False), _frames(True, counts)
    assert counts == {"laid": 6, "redrawn": 3}  # both ways were taken: the frames with the sheet were drawn again
    assert len(drawn) == len(laid) == 18
    for i, (a, b) in enumerate(zip(drawn, laid)):
        assert a.shape == b.shape and np.array_equal(a, b), f"image {i} differs in {int((a != b).sum())} values"
    # the scene really had the table in front of other things: the teacher sees the robot's
    # legs and the sunk box partly behind it, and the arm in front of it
    assert {0, 1, 2, 3} <= set(np.unique(drawn[5]).tolist())
    # the sheet lies a hair under the top: TinyRenderer keeps the table there, and so must the
    # backdrop, though the depths it returns are equal (a composite by depth alone shows the sheet)
    assert 4 not in set(np.unique(drawn[17]).tolist())


def test_a_textured_table_laid_under_equals_drawing_it():
    drawn, laid = _frames(False, texture="checker"), _frames(True, {}, texture="checker")
    assert not np.array_equal(drawn[0], _frames(False)[0])  # the texture shows
    for i, (a, b) in enumerate(zip(drawn, laid)):
        assert np.array_equal(a, b), f"image {i} differs in {int((a != b).sum())} values"


def test_the_scene_table_is_hidden_while_the_backdrop_is_open_and_shown_after():
    with World(seed=0) as w:
        eyes = cam.EyeCameras(w.bc, w.robot, SETTINGS, w.marked_spot)
        assert w.table in np.unique(eyes.render("right").seg)
        with TableBackdrop(w.bc, w.table) as bd:
            assert w.table not in np.unique(eyes.render("right").seg)  # the scene alone
            laid = cam.EyeCameras(w.bc, w.robot, SETTINGS, w.marked_spot, bd).render("right")
            assert w.table in np.unique(laid.seg)
        assert w.table in np.unique(eyes.render("right").seg)
        with pytest.raises(RuntimeError, match="closed"):
            bd.layer(*eyes.camera("right").pybullet_matrices(), 96, 72, {})


def test_a_backdrop_is_refused_where_it_would_change_pixels():
    with World(seed=0) as w:
        with pytest.raises(ValueError, match="not the table"):
            TableBackdrop(w.bc, w.robot_id)
        with TableBackdrop(w.bc, w.table) as bd:
            for settings in (cam.CameraSettings(shadow=True), cam.CameraSettings(renderer="egl")):
                with pytest.raises(ValueError, match="renderer 'tiny' without shadows"):
                    cam.EyeCameras(w.bc, w.robot, settings, w.marked_spot, bd)
                with pytest.raises(ValueError, match="renderer 'tiny' without shadows"):
                    cam.TeacherCamera(w.bc, settings, backdrop=bd)
