"""The robot's eye cameras and the teacher's camera, rendered offscreen.

Cameras
    ``EyeCameras`` puts a pinhole camera on each of the head's eye links (``left_eye``,
    ``right_eye``): it looks along the link's +x axis with +z up, so it follows head_z and
    head_y. ``TeacherCamera`` stands on the caregiver's side of the table, opposite the
    robot, at a seated adult's eye height, looking at the robot and the marked spot.
    ``CameraSettings.fov_deg`` is the *horizontal* field of view (EMIL's cameras: 90 degrees);
    PyBullet's projection takes the vertical one, derived here from the aspect ratio.
    Frames are taken every ``nico_sim.rates.STEPS_PER_FRAME`` physics steps (30 fps).
    ``CameraSettings.renderer`` is one of ``RENDERERS`` (see ``nico_sim.render.renderers``).

Ground truth
    ``EyeCameras.object_box`` gives the interacted object's box in a right-eye frame
    (EMIL labelled boxes in the right eye); how it is marked is in ``nico_sim.render.ground_truth``.

Table crop
    A fixed rectangle per eye: the table-top region around the marked spot
    (``TABLE_CROP_REGION``) projected into the image at the home head pose. It is part of
    the settings (``table_crops``; ``table_crop_rect(eye)`` looks one up) so every frame of
    a corpus uses the same crop.

Use::

    eyes = EyeCameras(world.bc, world.robot, CameraSettings(), world.marked_spot)
    frames = eyes.render_all()                      # {"left": Frame, "right": Frame}
    box = eyes.object_box(frames["right"], body_id)  # ground_truth.Box, see its docstring
    table = eyes.table_view(frames["right"])         # the fixed table crop
    teacher = TeacherCamera(world.bc).render()
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Sequence

import cv2
import numpy as np

from .. import urdf_builder as ub
from .._pybullet import p
from ..rates import FPS
from ..variation import Light
from .backdrop import TableBackdrop
from .camera_geometry import FAR, NEAR, CameraView, Rect, check_rect, crop, eye_pose, eye_pose_at
from .eyes import EYES, check_eye, check_image_size
from .ground_truth import Box, OutlineCache, box_in_mask, project_silhouette
from .renderers import LIGHT, PYBULLET_RENDERER, check_renderer_name, renderer_in_use

DEFAULT_WIDTH, DEFAULT_HEIGHT = 192, 144
EYE_FOV_DEG = 90.0
# The caregiver sits across the table from the robot, a little beyond its far edge, eyes
# about 1.2 m above the floor (an adult on an ordinary chair), looking at the point halfway
# between the robot's chest and the marked spot.
_TABLE_FAR_EDGE_X = ub.TABLE_CENTER_XY[0] + ub.TABLE_TOP_SIZE[0] / 2
TEACHER_EYE = (_TABLE_FAR_EDGE_X + 0.36, ub.TABLE_CENTER_XY[1], 1.20)
TEACHER_TARGET = (ub.MARKED_SPOT_XY[0] / 2, ub.MARKED_SPOT_XY[1] / 2,
                  (ub.SEAT_HEIGHT + 0.25 + ub.TABLE_HEIGHT) / 2)
TEACHER_FOV_DEG = 60.0
# Table-top region (metres, relative to the marked spot) that the table crop must show:
# x towards the table, y to the robot's left, z up from the table top.
TABLE_CROP_REGION = ((-0.14, 0.16), (-0.16, 0.16), (0.0, 0.10))


# ----------------------------------------------------------------------------------------
# Settings
# ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class CameraSettings:
    """Image size (pixels), renderer and horizontal field of view of a camera (frames come at
    ``nico_sim.rates.FPS``).

    ``table_crops``: the eyes' crop rectangles as (("left", (x0, y0, x1, y1)), ("right", ...)),
    half-open pixels (a mapping is accepted too); None until computed for a scene
    (``with_table_crops``; ``EyeCameras`` does it). ``table_crop_rect(eye)`` looks one up.
    Width and height must be even (EMIL's mp4 videos need even sizes).
    """

    width: int = DEFAULT_WIDTH
    height: int = DEFAULT_HEIGHT
    renderer: str = "tiny"
    fov_deg: float = EYE_FOV_DEG
    shadow: bool = False
    near: float = NEAR
    far: float = FAR
    table_crops: tuple[tuple[str, Rect], ...] | None = None
    light: Light | None = None  # a varied lamp (nico_sim.variation); None: the fixed LIGHT

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            check_image_size(f"camera {name}", int(v) if isinstance(v, np.integer) else v)
        check_renderer_name(self.renderer)
        if not (0.0 < float(self.fov_deg) < 170.0):
            raise ValueError(f"fov_deg {self.fov_deg!r}: must be a horizontal field of view in (0, 170) degrees")
        if not (0.0 < self.near < self.far):
            raise ValueError(f"near {self.near!r}, far {self.far!r}: need 0 < near < far")
        if self.table_crops is not None:
            given = dict(self.table_crops)
            if set(given) != set(EYES):
                raise ValueError(f"table_crops for {sorted(given)}: need exactly 'left' and 'right'")
            crops = tuple((eye, check_rect(given[eye], self.width, self.height)) for eye in EYES)
            object.__setattr__(self, "table_crops", crops)

    def light_kw(self) -> dict:
        """The lamp's getCameraImage arguments."""
        return dict(LIGHT) if self.light is None else self.light.render_kw(LIGHT)

    def table_crop_rect(self, eye: str) -> Rect:
        """The eye's table crop rectangle (x0, y0, x1, y1)."""
        check_eye(eye)
        if self.table_crops is None:
            raise ValueError("these camera settings carry no table crops yet; use with_table_crops(robot, marked_spot)")
        return dict(self.table_crops)[eye]

    @property
    def vertical_fov_deg(self) -> float:
        """The vertical field of view PyBullet's projection takes, from the horizontal one."""
        half = math.radians(self.fov_deg) / 2.0
        return math.degrees(2.0 * math.atan(math.tan(half) * self.height / self.width))

    def projection(self) -> np.ndarray:
        """OpenGL projection matrix (4x4, acting on column vectors)."""
        m = p.computeProjectionMatrixFOV(self.vertical_fov_deg, self.width / self.height, self.near, self.far)
        return np.array(m, dtype=float).reshape(4, 4, order="F")

    def view(self, name: str, eye, forward, up) -> CameraView:
        """The view of a camera with these settings at ``eye`` looking along ``forward``."""
        eye = np.asarray(eye, float)
        view = p.computeViewMatrix(eye.tolist(), (eye + np.asarray(forward, float)).tolist(),
                                   np.asarray(up, float).tolist())
        return CameraView(name, self.width, self.height,
                          np.array(view, dtype=float).reshape(4, 4, order="F"), self.projection(), self.renderer)

    def with_table_crops(self, robot, marked_spot: Sequence[float] | None = None) -> "CameraSettings":
        """A copy carrying both eyes' table crops for this robot and marked spot."""
        crops = {eye: compute_table_crop_rect(self, robot, eye, marked_spot) for eye in EYES}
        return replace(self, table_crops=crops)

    def as_record(self) -> dict:
        """Plain-data description for a corpus manifest."""
        return {
            "width": self.width, "height": self.height, "renderer": self.renderer,
            "fov_deg_horizontal": float(self.fov_deg), "fov_deg_vertical": self.vertical_fov_deg,
            "fps": FPS, "shadow": bool(self.shadow), "near": self.near, "far": self.far,
            "light": {k: list(v) if isinstance(v, tuple) else v for k, v in self.light_kw().items()},
            "table_crops": None if self.table_crops is None else {k: list(v) for k, v in self.table_crops},
        }


# ----------------------------------------------------------------------------------------
# Table crop
# ----------------------------------------------------------------------------------------

def _default_spot(marked_spot) -> np.ndarray:
    if marked_spot is None:
        return np.array([*ub.MARKED_SPOT_XY, ub.TABLE_HEIGHT], dtype=float)
    spot = np.asarray(marked_spot, float)
    if spot.shape != (3,) or not np.isfinite(spot).all():
        raise ValueError(f"marked_spot {marked_spot!r}: need a finite (x, y, z) point")
    return spot


def compute_table_crop_rect(settings: CameraSettings, robot, which: str, marked_spot: Sequence[float] | None = None,
                            region=TABLE_CROP_REGION) -> Rect:
    """Crop rectangle (x0, y0, x1, y1), half-open, even-sized, of an eye's table view.

    The corners of ``region`` (metres around the marked spot) are projected from the eye
    at the home head pose (eyes on the marked spot); the rectangle bounds them, clipped to
    the image. ``marked_spot`` defaults to the table's marked spot in urdf_builder.
    """
    spot = _default_spot(marked_spot)
    head = robot.head_goal_towards(spot)
    pos, rot = eye_pose_at(robot, which, head["head_z"], head["head_y"])
    cam = settings.view(which, pos, rot[:, 0], rot[:, 2])
    corners = np.array([[x, y, z] for x in region[0] for y in region[1] for z in region[2]]) + spot
    xy, depth = cam.project(corners)
    if (depth <= settings.near).any():
        raise ValueError(f"table crop region {region!r} reaches behind the {which} eye")
    x0, y0 = np.floor(xy.min(axis=0)).astype(int)
    x1, y1 = np.ceil(xy.max(axis=0)).astype(int) + 1
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, settings.width), min(y1, settings.height)
    if x1 - x0 < 2 or y1 - y0 < 2:
        raise ValueError(f"table crop region {region!r} falls outside the {which} eye's image")
    # even sizes for mp4: grow by one pixel where there is room, else shrink
    if (x1 - x0) % 2:
        x1, x0 = (x1 + 1, x0) if x1 < settings.width else (x1, x0 + 1) if x0 > 0 else (x1 - 1, x0)
    if (y1 - y0) % 2:
        y1, y0 = (y1 + 1, y0) if y1 < settings.height else (y1, y0 + 1) if y0 > 0 else (y1 - 1, y0)
    return (int(x0), int(y0), int(x1), int(y1))


# ----------------------------------------------------------------------------------------
# Frames and rendering
# ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Frame:
    """One rendered image: rgb uint8 [H, W, 3]; seg int32 [H, W] of body ids (-1: nothing),
    or None where the segmentation mask was not rendered; the camera it was taken with."""

    rgb: np.ndarray
    seg: np.ndarray | None
    camera: CameraView


def backdrop_allowed(settings: CameraSettings) -> bool:
    """Whether a table backdrop draws the same pixels under these settings (TinyRenderer, no
    shadows: the table's pixels must not depend on the rest of the scene)."""
    return settings.renderer == "tiny" and not settings.shadow


def check_backdrop(backdrop: TableBackdrop | None, settings: CameraSettings) -> None:
    """A ValueError unless a table backdrop (if any) draws the same pixels under these settings."""
    if backdrop is not None and not backdrop_allowed(settings):
        raise ValueError(f"a table backdrop needs renderer 'tiny' without shadows (the table's pixels must not depend "
                         f"on the rest of the scene); got renderer {settings.renderer!r}, shadow {settings.shadow}")


def render_frame(bc, camera: CameraView, settings: CameraSettings, segmentation: bool = False,
                 out: np.ndarray | None = None, backdrop: TableBackdrop | None = None) -> Frame:
    """Render one frame with the settings' renderer and lamp (the fixed one unless varied).

    ``out``: a C-contiguous uint8 [H, W, 3] array to write the colour image into (say one
    slot of a clip being recorded); the frame's ``rgb`` is then that array. ``backdrop``:
    the scene's table is drawn from it instead (same pixels, see ``nico_sim.render.backdrop``).
    """
    view, proj = camera.pybullet_matrices()
    flags = 0 if segmentation else p.ER_NO_SEGMENTATION_MASK
    render_kw = dict(shadow=int(settings.shadow), renderer=PYBULLET_RENDERER[settings.renderer], **settings.light_kw())

    def draw():
        w, h, rgba, depth, seg = bc.getCameraImage(camera.width, camera.height, view, proj, flags=flags, **render_kw)
        rgba = np.ascontiguousarray(np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4))
        return w, h, rgba, np.asarray(depth), np.array(seg, dtype=np.int32).reshape(h, w) if segmentation else None

    w, h, rgba, depth, seg = draw()
    if backdrop is not None and not backdrop.lay_under(view, proj, w, h, render_kw, rgba, depth, seg):
        with backdrop.table_shown():
            w, h, rgba, depth, seg = draw()
    rgb = cv2.cvtColor(rgba, cv2.COLOR_RGBA2RGB, dst=out)  # drops alpha, 40x faster than a numpy slice copy
    if out is not None and rgb is not out:
        raise ValueError(f"out of shape {out.shape}, {out.dtype}: need a C-contiguous uint8 array of shape {(h, w, 3)}")
    return Frame(rgb, seg, camera)


class EyeCameras:
    """The left and right eye cameras of the robot's head.

    Only the right eye renders a segmentation mask by default (the ground-truth boxes are
    labelled there); the left renders colour only, which is cheaper.
    """

    def __init__(self, bc, robot, settings: CameraSettings | None = None,
                 marked_spot: Sequence[float] | None = None, backdrop: TableBackdrop | None = None):
        settings = CameraSettings() if settings is None else settings
        check_backdrop(backdrop, settings)
        self.bc = bc
        self.robot = robot
        self.backdrop = backdrop
        self.renderer_info = renderer_in_use(bc, settings.renderer)
        if settings.table_crops is None:
            settings = settings.with_table_crops(robot, marked_spot)
        self.settings = settings
        self._outlines = OutlineCache()

    def camera(self, which: str) -> CameraView:
        """The eye's camera as the head stands now."""
        pos, rot = eye_pose(self.robot, which)
        return self.settings.view(which, pos, rot[:, 0], rot[:, 2])

    def render(self, which: str, segmentation: bool | None = None, out: np.ndarray | None = None) -> Frame:
        """One eye's frame now; segmentation defaults to True for the right eye only
        (``out``: see ``render_frame``)."""
        seg = (which == "right") if segmentation is None else bool(segmentation)
        return render_frame(self.bc, self.camera(which), self.settings, seg, out, self.backdrop)

    def render_all(self) -> dict[str, Frame]:
        """Both eyes' frames now: {"left": ..., "right": ...}."""
        return {eye: self.render(eye) for eye in EYES}

    def object_box(self, frame: Frame, body_id: int) -> Box:
        """Ground-truth box of ``body_id`` in a frame rendered at this simulation step."""
        if frame.seg is None:
            raise ValueError(f"the {frame.camera.name} frame has no segmentation mask; render it with segmentation=True")
        sil = project_silhouette(self.bc, body_id, frame.camera, self.settings.near, self._outlines)
        return box_in_mask(frame.seg, body_id, sil)

    def table_view(self, frame: Frame) -> np.ndarray:
        """The frame's colour image cropped to its eye's table rectangle."""
        return crop(frame.rgb, self.settings.table_crop_rect(frame.camera.name))

    def record(self) -> dict:
        """Settings and renderer for a corpus manifest."""
        return {**self.settings.as_record(), "renderer_info": dict(self.renderer_info)}


class TeacherCamera:
    """The caregiver's view from across the table: robot, table and marked spot."""

    def __init__(self, bc, settings: CameraSettings | None = None, eye: Sequence[float] = TEACHER_EYE,
                 target: Sequence[float] = TEACHER_TARGET, backdrop: TableBackdrop | None = None):
        settings = CameraSettings(fov_deg=TEACHER_FOV_DEG) if settings is None else settings
        check_backdrop(backdrop, settings)
        self.bc = bc
        self.backdrop = backdrop
        self.settings = settings
        self.renderer_info = renderer_in_use(bc, settings.renderer)
        eye, target = np.asarray(eye, float), np.asarray(target, float)
        forward = target - eye
        if np.linalg.norm(forward) < 1e-6 or np.linalg.norm(np.cross(forward, (0, 0, 1))) < 1e-6:
            raise ValueError(f"teacher camera eye {tuple(eye)} and target {tuple(target)}: "
                             "need distinct points not straight above each other")
        self.eye, self.target = eye, target
        self.view = settings.view("teacher", eye, forward, (0.0, 0.0, 1.0))

    def render(self, segmentation: bool = False, out: np.ndarray | None = None) -> Frame:
        return render_frame(self.bc, self.view, self.settings, segmentation, out, self.backdrop)

    def record(self) -> dict:
        return {**self.settings.as_record(), "eye": self.eye.tolist(), "target": self.target.tolist(),
                "renderer_info": dict(self.renderer_info)}

