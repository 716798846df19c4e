"""The robot's eye cameras and the teacher's camera, rendered offscreen, with ground truth.

Cameras
    ``EyeCameras`` puts a pinhole camera on each of the head's eye links (``left_eye``,
    ``right_eye``): it looks along the link's +x axis with +z up, so it follows head_z and
    head_y. ``TeacherCamera`` stands on the caregiver's side of the table, opposite the
    robot, at a seated adult's eye height, looking at the robot and the marked spot.
    ``CameraSettings.fov_deg`` is the *horizontal* field of view (EMIL's cameras: 90 degrees);
    PyBullet's projection takes the vertical one, derived here from the aspect ratio.
    Frames are meant to be taken every ``steps_per_frame`` physics steps (30 fps).

Renderers
    ``"tiny"`` (PyBullet's TinyRenderer, CPU, the default) or ``"egl"`` (the eglRenderer
    plugin, ER_BULLET_HARDWARE_OPENGL). They draw different pixels, so a corpus uses one and
    records it (``EyeCameras.renderer_info``). The plugin draws only bodies created after it
    is loaded, and once loaded it draws every image of its client, so ``"egl"`` needs
    ``prepare_renderer(bc, "egl")`` on the fresh client before the scene is built; asking for
    a renderer the client cannot give raises ``RendererUnavailableError``, never a silent
    fallback. Lighting is fixed (``LIGHT``), shadows off by default: same scene, same pixels.
    PyBullet 3.2.7's eglRenderer cannot draw meshes built from vertices (the object
    catalogue's ellipsoids: apples, tomatoes, animals); such objects are invisible there.

Ground truth
    ``EyeCameras.object_box`` gives the interacted object's box in a right-eye frame from the
    segmentation mask (EMIL labelled boxes in the right eye), with flags from the object's
    unoccluded silhouette, which is its visual shapes projected with the frame's camera
    matrices (see ``object_box`` for the marking).

Table crop
    A fixed rectangle per eye: the table-top region around the marked spot
    (``TABLE_CROP_REGION``) projected into the image at the home head pose. It is part of
    the settings (``table_crops``) so every frame of a corpus uses the same crop.

Use::

    eyes = EyeCameras(world.bc, world.robot, CameraSettings(), world.marked_spot)
    frames = eyes.render_all()                      # {"left": Frame, "right": Frame}
    box = eyes.object_box(frames["right"], body_id)  # Box, see its docstring
    table = eyes.table_view(frames["right"])         # the fixed table crop
    teacher = TeacherCamera(world.bc).render()
"""
from __future__ import annotations

import ctypes
import importlib.util
import math
import os
import sys
import tempfile
import weakref
from contextlib import contextmanager
from dataclasses import dataclass, replace
from typing import Iterator, Sequence

import cv2
import numpy as np
from . import urdf_builder as ub
from ._pybullet import bullet_client, c_output_silenced, p

RENDERERS = ("tiny", "egl")
EYES = ("left", "right")
DEFAULT_WIDTH, DEFAULT_HEIGHT = 192, 144
EYE_FOV_DEG = 90.0
FPS = 30.0
NEAR, FAR = 0.02, 4.0  # m; the eye sits just inside the head's shell, so near clears it
MAX_SIZE = 2048
# Fixed lighting: a lamp above the table, a little to the robot's left; PyBullet's
# coefficients. lightDirection is the lamp's position (PyBullet lights towards the origin).
LIGHT = dict(
    lightDirection=(0.6, 0.5, 2.0), lightColor=(1.0, 1.0, 1.0), lightDistance=2.0,
    lightAmbientCoeff=0.6, lightDiffuseCoeff=0.35, lightSpecularCoeff=0.05,
)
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
# An object counts as occluded when more interior pixels of its silhouette are hidden than
# both of these (the silhouette's one-pixel rim is left out: rasterisers disagree there).
OCCLUSION_MIN_PIXELS = 3
OCCLUSION_MIN_FRACTION = 0.02

Rect = tuple[int, int, int, int]
NO_BOX: Rect = (-1, -1, -1, -1)


class RendererUnavailableError(RuntimeError):
    """The requested renderer cannot draw in this client or on this machine."""


# ----------------------------------------------------------------------------------------
# Settings
# ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class CameraSettings:
    """Image size (pixels), renderer, horizontal field of view and frame rate of a camera.

    ``table_crops``: the eyes' crop rectangles as (("left", (x0, y0, x1, y1)), ("right", ...)),
    half-open pixels (a mapping is accepted too); None until computed for a scene
    (``with_table_crops``; ``EyeCameras`` does it). ``table_crop(eye)`` looks one up.
    Width and height must be even (EMIL's mp4 videos need even sizes).
    """

    width: int = DEFAULT_WIDTH
    height: int = DEFAULT_HEIGHT
    renderer: str = "tiny"
    fov_deg: float = EYE_FOV_DEG
    fps: float = FPS
    shadow: bool = False
    near: float = NEAR
    far: float = FAR
    table_crops: tuple[tuple[str, Rect], ...] | None = None

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or not 16 <= v <= MAX_SIZE or v % 2:
                raise ValueError(f"camera {name} {v!r}: must be an even integer in [16, {MAX_SIZE}]")
        if self.renderer not in RENDERERS:
            raise ValueError(f"renderer {self.renderer!r}: allowed are {', '.join(map(repr, RENDERERS))}")
        if not (0.0 < float(self.fov_deg) < 170.0):
            raise ValueError(f"fov_deg {self.fov_deg!r}: must be a horizontal field of view in (0, 170) degrees")
        if not (float(self.fps) > 0.0 and math.isfinite(self.fps)):
            raise ValueError(f"fps {self.fps!r}: must be a positive number")
        if not (0.0 < self.near < self.far):
            raise ValueError(f"near {self.near!r}, far {self.far!r}: need 0 < near < far")
        if self.table_crops is not None:
            given = dict(self.table_crops)
            if set(given) != set(EYES):
                raise ValueError(f"table_crops for {sorted(given)}: need exactly 'left' and 'right'")
            crops = tuple((eye, _check_rect(given[eye], self.width, self.height)) for eye in EYES)
            object.__setattr__(self, "table_crops", crops)

    def table_crop(self, eye: str) -> Rect:
        """The eye's table crop rectangle (x0, y0, x1, y1)."""
        _check_eye(eye)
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

    def steps_per_frame(self, time_step: float) -> int:
        """Physics steps between two frames (1/240 s steps at 30 fps: 8)."""
        n = 1.0 / (float(time_step) * self.fps)
        if abs(n - round(n)) > 1e-6 or round(n) < 1:
            raise ValueError(f"fps {self.fps} is not a whole divisor of the physics rate {1.0 / time_step:g} Hz")
        return int(round(n))

    def with_table_crops(self, robot, marked_spot: Sequence[float] | None = None) -> "CameraSettings":
        """A copy carrying both eyes' table crops for this robot and marked spot."""
        crops = {eye: table_crop_rect(self, robot, eye, marked_spot) for eye in EYES}
        return replace(self, table_crops=crops)

    def as_record(self) -> dict:
        """Plain-data description for a corpus manifest."""
        return {
            "width": self.width, "height": self.height, "renderer": self.renderer,
            "fov_deg_horizontal": float(self.fov_deg), "fov_deg_vertical": self.vertical_fov_deg,
            "fps": float(self.fps), "shadow": bool(self.shadow), "near": self.near, "far": self.far,
            "light": {k: list(v) if isinstance(v, tuple) else v for k, v in LIGHT.items()},
            "table_crops": None if self.table_crops is None else {k: list(v) for k, v in self.table_crops},
        }


def _check_rect(rect: Sequence[int], width: int, height: int) -> Rect:
    try:
        x0, y0, x1, y1 = (int(v) for v in rect)
    except (TypeError, ValueError):
        raise ValueError(f"crop rectangle {rect!r}: need four integers (x0, y0, x1, y1)") from None
    if not (0 <= x0 < x1 <= width and 0 <= y0 < y1 <= height):
        raise ValueError(f"crop rectangle {tuple(rect)}: need 0 <= x0 < x1 <= {width} and 0 <= y0 < y1 <= {height}")
    return (x0, y0, x1, y1)


# ----------------------------------------------------------------------------------------
# Renderers
# ----------------------------------------------------------------------------------------

_EGL_CLIENTS: "weakref.WeakKeyDictionary[object, dict]" = weakref.WeakKeyDictionary()
_EGL_PROBE: dict | RendererUnavailableError | None = None


def _egl_plugin_path() -> str | None:
    spec = importlib.util.find_spec("eglRenderer")
    return None if spec is None else spec.origin


@contextmanager
def _captured_output(out: list[str]) -> Iterator[None]:
    """Collect what C code writes to stdout/stderr (the EGL plugin's driver report)."""
    libc = ctypes.CDLL(None)
    sys.stdout.flush()
    sys.stderr.flush()
    libc.fflush(None)
    saved = [os.dup(1), os.dup(2)]
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 1)
        os.dup2(tmp.fileno(), 2)
        try:
            yield
        finally:
            libc.fflush(None)
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            tmp.seek(0)
            out.append(tmp.read().decode(errors="replace"))


def _gl_strings(text: str) -> dict:
    info = {}
    for line in text.splitlines():
        for key in ("GL_VENDOR", "GL_RENDERER", "GL_VERSION"):
            if line.startswith(key + "="):
                info[key.lower()] = line.split("=", 1)[1].strip()
    return info


def _load_egl(bc, path: str) -> tuple[int, str]:
    out: list[str] = []
    with _captured_output(out):
        plugin = bc.loadPlugin(path, "_eglRendererPlugin")
    return plugin, out[0]


def _probe_egl() -> dict:
    """Once per process: load the plugin in a scratch client and check it draws a box."""
    global _EGL_PROBE
    if isinstance(_EGL_PROBE, RendererUnavailableError):
        raise _EGL_PROBE
    if _EGL_PROBE is not None:
        return _EGL_PROBE
    path = _egl_plugin_path()
    if path is None:
        _EGL_PROBE = RendererUnavailableError(
            "renderer 'egl': PyBullet's eglRenderer plugin is not installed; use renderer='tiny'")
        raise _EGL_PROBE
    with c_output_silenced():
        scratch = bullet_client.BulletClient(connection_mode=p.DIRECT)
    try:
        plugin, text = _load_egl(scratch, path)
        if plugin < 0:
            last = text.strip().splitlines()[-1:] or ["no message"]
            _EGL_PROBE = RendererUnavailableError(
                f"renderer 'egl': the eglRenderer plugin did not load on this machine ({last[0]}); "
                "it needs a working EGL/GPU driver; use renderer='tiny'")
            raise _EGL_PROBE
        vis = scratch.createVisualShape(p.GEOM_BOX, halfExtents=(0.5, 0.5, 0.5), rgbaColor=(1, 0, 0, 1))
        box = scratch.createMultiBody(0.0, -1, vis)
        view = p.computeViewMatrix((3.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
        proj = p.computeProjectionMatrixFOV(40.0, 1.0, 0.1, 10.0)
        out: list[str] = []
        with _captured_output(out):
            img = scratch.getCameraImage(16, 16, view, proj, renderer=p.ER_BULLET_HARDWARE_OPENGL)
        seg = np.asarray(img[4]).reshape(16, 16)
        if not (seg == box).any():
            _EGL_PROBE = RendererUnavailableError(
                "renderer 'egl': the eglRenderer plugin loaded but draws nothing on this machine; "
                "use renderer='tiny'")
            raise _EGL_PROBE
        _EGL_PROBE = {"renderer": "egl", **_gl_strings(text)}
        return _EGL_PROBE
    finally:
        scratch.disconnect()


def prepare_renderer(bc, renderer: str) -> dict:
    """Make ``renderer`` available in a fresh client; returns what to record about it.

    For "egl" call this right after connecting, before any body is created (the plugin
    draws only bodies created after it loads); it raises ``RendererUnavailableError`` where
    the plugin is missing or cannot draw. "tiny" needs nothing.
    """
    if renderer not in RENDERERS:
        raise ValueError(f"renderer {renderer!r}: allowed are {', '.join(map(repr, RENDERERS))}")
    if renderer == "tiny":
        return _renderer_info(bc, "tiny")
    if bc in _EGL_CLIENTS:
        return dict(_EGL_CLIENTS[bc])
    if bc.getNumBodies() > 0:
        raise RendererUnavailableError(
            f"renderer 'egl': this client already holds {bc.getNumBodies()} bodies; call "
            "prepare_renderer(bc, 'egl') before creating any (the plugin draws only later bodies)")
    info = dict(_probe_egl())
    plugin, text = _load_egl(bc, _egl_plugin_path())
    if plugin < 0:
        raise RendererUnavailableError("renderer 'egl': the eglRenderer plugin did not load in this client")
    info.update(_gl_strings(text))
    _EGL_CLIENTS[bc] = info
    return dict(info)


def _renderer_info(bc, renderer: str) -> dict:
    """What this client renders with, checked against what is asked for."""
    if renderer == "tiny":
        if bc in _EGL_CLIENTS:
            raise RendererUnavailableError(
                "renderer 'tiny': this client has the eglRenderer plugin loaded, which then draws "
                "every image; use renderer='egl' here or a client without the plugin")
        return {"renderer": "tiny"}
    if renderer == "egl":
        if bc not in _EGL_CLIENTS:
            raise RendererUnavailableError(
                "renderer 'egl': not prepared in this client; call nico_sim.cameras.prepare_renderer(bc, 'egl') "
                "right after connecting, before the scene's bodies are created")
        return dict(_EGL_CLIENTS[bc])
    raise ValueError(f"renderer {renderer!r}: allowed are {', '.join(map(repr, RENDERERS))}")


_PYBULLET_RENDERER = {"tiny": p.ER_TINY_RENDERER, "egl": p.ER_BULLET_HARDWARE_OPENGL}
# Where each renderer samples pixel (column j, row i), in continuous image coordinates
# (0..width from the left, 0..height from the top): TinyRenderer at (j, i + 1) (measured),
# OpenGL at the pixel centre (j + 1/2, i + 1/2). Projected points are shifted by minus that.
_PIXEL_SAMPLE_OFFSET = {"tiny": (0.0, -1.0), "egl": (-0.5, -0.5)}


# ----------------------------------------------------------------------------------------
# Camera geometry
# ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class CameraView:
    """One camera at one instant: name, image size and the OpenGL view/projection matrices.

    Image coordinates are pixel indices: x the column, y the row (0 at the top), so that
    ``seg[int(y), int(x)]`` is the pixel a projected point lands on.
    """

    name: str
    width: int
    height: int
    view: np.ndarray  # 4x4, world -> camera (OpenGL: camera looks along -z)
    projection: np.ndarray  # 4x4
    renderer: str = "tiny"

    @classmethod
    def looking(cls, name: str, settings: CameraSettings, eye, forward, up) -> "CameraView":
        eye = np.asarray(eye, float)
        view = p.computeViewMatrix(eye.tolist(), (eye + np.asarray(forward, float)).tolist(),
                                   np.asarray(up, float).tolist())
        return cls(name, settings.width, settings.height,
                   np.array(view, dtype=float).reshape(4, 4, order="F"), settings.projection(), settings.renderer)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Image coordinates [N, 2] of world points [N, 3] and their depth [N] along the view axis (m)."""
        pts = np.asarray(points, float).reshape(-1, 3)
        cam = pts @ self.view[:3, :3].T + self.view[:3, 3]
        clip = cam @ self.projection[:2, :3].T + self.projection[:2, 3]
        w = cam @ self.projection[3, :3] + self.projection[3, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            ndc = clip / w[:, None]
        dx, dy = _PIXEL_SAMPLE_OFFSET[self.renderer]
        x = (ndc[:, 0] + 1.0) * 0.5 * self.width + dx
        y = (1.0 - ndc[:, 1]) * 0.5 * self.height + dy
        return np.column_stack([x, y]), -cam[:, 2]

    def pybullet_matrices(self) -> tuple[list[float], list[float]]:
        return self.view.ravel(order="F").tolist(), self.projection.ravel(order="F").tolist()


def _rotation(quat) -> np.ndarray:
    return np.array(p.getMatrixFromQuaternion(quat), dtype=float).reshape(3, 3)


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def eye_pose(robot, which: str) -> tuple[np.ndarray, np.ndarray]:
    """World position and rotation matrix (columns: view direction, left, up) of an eye now."""
    _check_eye(which)
    pos, quat = robot.link_pose(f"{which}_eye")
    return pos, _rotation(quat)


def eye_pose_at(robot, which: str, head_z: float, head_y: float) -> tuple[np.ndarray, np.ndarray]:
    """An eye's world pose if the head stood at (head_z, head_y) rad, without moving it.

    The head link's frame sits on the neck pivot and turns by Rz(head_z) Ry(head_y) (the
    URDF's head_z then head_y joints), so the pose follows from the current one.
    """
    _check_eye(which)
    qz, qy = robot.joint_angles(("head_z", "head_y"))
    p_head, q_head = robot.link_pose("head")
    r_head = _rotation(q_head)
    p_eye, r_eye = eye_pose(robot, which)
    offset, r_rel = r_head.T @ (p_eye - p_head), r_head.T @ r_eye
    r_torso = r_head @ (_rot_z(qz) @ _rot_y(qy)).T
    r_new = r_torso @ _rot_z(float(head_z)) @ _rot_y(float(head_y))
    return p_head + r_new @ offset, r_new @ r_rel


def _check_eye(which: str) -> None:
    if which not in EYES:
        raise ValueError(f"eye {which!r}: allowed are 'left', 'right'")


def _default_spot(marked_spot) -> np.ndarray:
    if marked_spot is None:
        return np.array([*ub.MARKED_SPOT_XY, ub.TABLE_HEIGHT], dtype=float)
    spot = np.asarray(marked_spot, float)
    if spot.shape != (3,) or not np.isfinite(spot).all():
        raise ValueError(f"marked_spot {marked_spot!r}: need a finite (x, y, z) point")
    return spot


def table_crop_rect(settings: CameraSettings, robot, which: str, marked_spot: Sequence[float] | None = None,
                    region=TABLE_CROP_REGION) -> Rect:
    """Crop rectangle (x0, y0, x1, y1), half-open, even-sized, of an eye's table view.

    The corners of ``region`` (metres around the marked spot) are projected from the eye
    at the home head pose (eyes on the marked spot); the rectangle bounds them, clipped to
    the image. ``marked_spot`` defaults to the table's marked spot in urdf_builder.
    """
    spot = _default_spot(marked_spot)
    head = robot.head_goal_towards(spot)
    pos, rot = eye_pose_at(robot, which, head["head_z"], head["head_y"])
    cam = CameraView.looking(which, settings, pos, rot[:, 0], rot[:, 2])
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


def crop(image: np.ndarray, rect: Sequence[int]) -> np.ndarray:
    """The part of an image [H, W] or [H, W, C] inside rect (x0, y0, x1, y1), half-open."""
    image = np.asarray(image)
    if image.ndim not in (2, 3):
        raise ValueError(f"image of shape {image.shape}: expected [H, W] or [H, W, C]")
    x0, y0, x1, y1 = _check_rect(rect, image.shape[1], image.shape[0])
    return image[y0:y1, x0:x1]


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


def render_frame(bc, camera: CameraView, settings: CameraSettings, segmentation: bool = False,
                 out: np.ndarray | None = None) -> Frame:
    """Render one frame with the settings' renderer and the fixed lighting.

    ``out``: a C-contiguous uint8 [H, W, 3] array to write the colour image into (say one
    slot of a clip being recorded); the frame's ``rgb`` is then that array.
    """
    view, proj = camera.pybullet_matrices()
    flags = 0 if segmentation else p.ER_NO_SEGMENTATION_MASK
    w, h, rgba, _depth, seg = bc.getCameraImage(
        camera.width, camera.height, view, proj, shadow=int(settings.shadow),
        renderer=_PYBULLET_RENDERER[settings.renderer], flags=flags, **LIGHT,
    )
    rgba = np.ascontiguousarray(np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4))
    rgb = cv2.cvtColor(rgba, cv2.COLOR_RGBA2RGB, dst=out)  # drops alpha, 40x faster than a numpy slice copy
    if out is not None and rgb is not out:
        raise ValueError(f"out of shape {out.shape}, {out.dtype}: need a C-contiguous uint8 array of shape {(h, w, 3)}")
    mask = np.array(seg, dtype=np.int32).reshape(h, w) if segmentation else None
    return Frame(rgb, mask, camera)


class EyeCameras:
    """The left and right eye cameras of the robot's head.

    Only the right eye renders a segmentation mask by default (the ground-truth boxes are
    labelled there); the left renders colour only, which is cheaper.
    """

    def __init__(self, bc, robot, settings: CameraSettings | None = None,
                 marked_spot: Sequence[float] | None = None):
        settings = CameraSettings() if settings is None else settings
        self.bc = bc
        self.robot = robot
        self.renderer_info = _renderer_info(bc, settings.renderer)
        if settings.table_crops is None:
            settings = settings.with_table_crops(robot, marked_spot)
        self.settings = settings
        self._outlines = _OutlineCache()

    def camera(self, which: str) -> CameraView:
        """The eye's camera as the head stands now."""
        pos, rot = eye_pose(self.robot, which)
        return CameraView.looking(which, self.settings, pos, rot[:, 0], rot[:, 2])

    def render(self, which: str, segmentation: bool | None = None, out: np.ndarray | None = None) -> Frame:
        """One eye's frame now; segmentation defaults to True for the right eye only
        (``out``: see ``render_frame``)."""
        seg = (which == "right") if segmentation is None else bool(segmentation)
        return render_frame(self.bc, self.camera(which), self.settings, seg, out)

    def render_all(self) -> dict[str, Frame]:
        """Both eyes' frames now: {"left": ..., "right": ...}."""
        return {eye: self.render(eye) for eye in EYES}

    def object_box(self, frame: Frame, body_id: int) -> "Box":
        """Ground-truth box of ``body_id`` in a frame rendered at this simulation step."""
        if frame.seg is None:
            raise ValueError(f"the {frame.camera.name} frame has no segmentation mask; render it with segmentation=True")
        sil = project_silhouette(self.bc, body_id, frame.camera, self.settings.near, self._outlines)
        return object_box(frame.seg, body_id, sil)

    def table_view(self, frame: Frame) -> np.ndarray:
        """The frame's colour image cropped to its eye's table rectangle."""
        return crop(frame.rgb, self.settings.table_crop(frame.camera.name))

    def record(self) -> dict:
        """Settings and renderer for a corpus manifest."""
        return {**self.settings.as_record(), "renderer_info": dict(self.renderer_info)}


class TeacherCamera:
    """The caregiver's view from across the table: robot, table and marked spot."""

    def __init__(self, bc, settings: CameraSettings | None = None, eye: Sequence[float] = TEACHER_EYE,
                 target: Sequence[float] = TEACHER_TARGET):
        settings = CameraSettings(fov_deg=TEACHER_FOV_DEG) if settings is None else settings
        self.bc = bc
        self.settings = settings
        self.renderer_info = _renderer_info(bc, settings.renderer)
        eye, target = np.asarray(eye, float), np.asarray(target, float)
        forward = target - eye
        if np.linalg.norm(forward) < 1e-6 or np.linalg.norm(np.cross(forward, (0, 0, 1))) < 1e-6:
            raise ValueError(f"teacher camera eye {tuple(eye)} and target {tuple(target)}: "
                             "need distinct points not straight above each other")
        self.eye, self.target = eye, target
        self.view = CameraView.looking("teacher", settings, eye, forward, (0.0, 0.0, 1.0))

    def render(self, segmentation: bool = False, out: np.ndarray | None = None) -> Frame:
        return render_frame(self.bc, self.view, self.settings, segmentation, out)

    def record(self) -> dict:
        return {**self.settings.as_record(), "eye": self.eye.tolist(), "target": self.target.tolist(),
                "renderer_info": dict(self.renderer_info)}


# ----------------------------------------------------------------------------------------
# Ground-truth boxes
# ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Silhouette:
    """A body's unoccluded outline projected into a camera.

    ``mask``: bool [H, W], the outline's pixels inside the image; ``pixels``: its area in
    pixels including the part outside the image; ``box``: (x0, y0, x1, y1) half-open pixels,
    may reach beyond the image; ``center``: the body's base (centre of mass) in image
    coordinates. ``known`` is False where part of the body is at or behind the camera's
    near plane (then only ``center`` may be set).
    """

    known: bool
    mask: np.ndarray | None = None
    pixels: int = 0
    box: Rect = NO_BOX
    center: tuple[float, float] | None = None


@dataclass(frozen=True)
class Box:
    """Ground-truth box of one body in one frame.

    ``x0, y0, x1, y1``: the visible part, half-open pixel coordinates (x columns, y rows,
    origin top left); (-1, -1, -1, -1) when no pixel of the body is visible.
    ``visible_pixels``: pixels of the body in the segmentation mask.
    ``full_box``: the unoccluded silhouette's box, which may reach past the image border
    (NO_BOX when unknown). ``center``: the body's projected centre of mass (None if behind).
    ``out_of_view``: no pixel visible (outside the field of view, or hidden entirely).
    ``occluded``: something in front hides part of the body's in-image silhouette (also set
    for a body in the field of view that is hidden entirely).
    ``truncated``: the silhouette reaches past the image border.
    ``visible_fraction``: visible pixels over the silhouette's whole area (0 when out of
    view, 1 when fully seen; NaN when the silhouette is unknown).
    """

    x0: int
    y0: int
    x1: int
    y1: int
    visible_pixels: int
    silhouette_pixels: int
    hidden_pixels: int
    full_box: Rect
    center: tuple[float, float] | None
    occluded: bool
    truncated: bool
    out_of_view: bool

    @property
    def rect(self) -> Rect:
        return (self.x0, self.y0, self.x1, self.y1)

    @property
    def visible_fraction(self) -> float:
        if self.silhouette_pixels < 0:
            return float("nan")
        if self.silhouette_pixels == 0:
            return 0.0
        return min(1.0, self.visible_pixels / self.silhouette_pixels)

    @property
    def box_center(self) -> tuple[float, float] | None:
        """Centre of the visible box in image coordinates (None when out of view)."""
        if self.out_of_view:
            return None
        return ((self.x0 + self.x1 - 1) / 2.0, (self.y0 + self.y1 - 1) / 2.0)


def visible_rect(seg: np.ndarray, body_id: int) -> tuple[Rect, int]:
    """Box (x0, y0, x1, y1), half-open, of the body's pixels in a mask, and their count."""
    mask = np.asarray(seg) == int(body_id)
    rows, cols = np.any(mask, axis=1), np.any(mask, axis=0)
    if not rows.any():
        return NO_BOX, 0
    y0, y1 = np.flatnonzero(rows)[[0, -1]]
    x0, x1 = np.flatnonzero(cols)[[0, -1]]
    return (int(x0), int(y0), int(x1) + 1, int(y1) + 1), int(mask.sum())


def object_box(seg: np.ndarray, body_id: int, silhouette: Silhouette | None = None) -> Box:
    """The body's ground-truth box in a segmentation mask (see ``Box`` for the marking).

    Without a silhouette only the visible part is known: occluded and truncated stay False
    and the silhouette fields are -1 / NO_BOX.
    """
    seg = np.asarray(seg)
    rect, n = visible_rect(seg, body_id)
    if silhouette is None or not silhouette.known:
        center = None if silhouette is None else silhouette.center
        return Box(*rect, n, -1, -1, NO_BOX, center, False, False, n == 0)
    mask = silhouette.mask
    inside = int(mask.sum())
    interior = cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE) > 0
    hidden = int(np.count_nonzero(interior & (seg != int(body_id))))
    occluded = hidden > max(OCCLUSION_MIN_PIXELS, OCCLUSION_MIN_FRACTION * inside)
    truncated = silhouette.pixels > inside
    return Box(*rect, n, silhouette.pixels, hidden, silhouette.box, silhouette.center, occluded, truncated, n == 0)


# ----------------------------------------------------------------------------------------
# Outlines of bodies (their visual shapes as point sets)
# ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Part:
    """A convex visual shape as points in a frame of its link.

    frame: "link" (the URDF link frame), "inertial" (the link's centre-of-mass frame) or
    "world" (fixed world points).
    """

    link: int
    frame: str
    points: np.ndarray


def _bullet_hull_directions() -> np.ndarray:
    """The 42 directions Bullet's btShapeHull samples a convex shape's support in.

    An icosahedron (poles on z, upper ring at azimuths 0, 72, ... degrees, lower ring
    offset by 36) and its 30 edge midpoints pushed out to the unit sphere. PyBullet's
    renderers tessellate spheres, cylinders and capsules this way, so the outline computed
    here is the one they draw.
    """
    z = 1.0 / math.sqrt(5.0)
    r = 2.0 / math.sqrt(5.0)
    verts = [(0.0, 0.0, -1.0), (0.0, 0.0, 1.0)]
    for k in range(5):
        up, down = math.radians(72.0 * k), math.radians(36.0 + 72.0 * k)
        verts.append((r * math.cos(up), r * math.sin(up), z))
        verts.append((r * math.cos(down), r * math.sin(down), -z))
    v = np.array(verts)
    d = np.linalg.norm(v[:, None] - v[None], axis=-1)
    edge = d[d > 1e-9].min()
    i, j = np.nonzero(np.triu(np.abs(d - edge) < 1e-6))
    mid = (v[i] + v[j]) / 2.0
    return np.vstack([v, mid / np.linalg.norm(mid, axis=1, keepdims=True)])


_HULL_DIRECTIONS = _bullet_hull_directions()
_RIM_STEPS = 32  # PyBullet's cylinder and capsule rims
_HULL_MARGIN = 0.001  # m, the margin PyBullet's renderers give those hulls


def _support_points(points: np.ndarray, margin: float) -> np.ndarray:
    """The points a shape hull keeps: the support of ``points`` in each hull direction."""
    best = np.argmax(points @ _HULL_DIRECTIONS.T, axis=0)
    return points[best] + margin * _HULL_DIRECTIONS


def _shape_points(geom: int, dims, filename: bytes) -> np.ndarray | None:
    """Points whose convex hull is the shape as PyBullet draws it, in the shape's own frame
    (None for a mesh without a file and for other geometry)."""
    if geom == p.GEOM_SPHERE:
        return _HULL_DIRECTIONS * dims[0]
    if geom == p.GEOM_BOX:
        half = np.asarray(dims[:3]) / 2.0
        return np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    if geom in (p.GEOM_CYLINDER, p.GEOM_CAPSULE):
        length, radius = dims[0], dims[1]
        a = 2.0 * math.pi * np.arange(_RIM_STEPS) / _RIM_STEPS
        ring = np.column_stack([radius * np.sin(a), radius * np.cos(a), np.zeros(_RIM_STEPS)])
        pts = [ring + (0, 0, length / 2), ring - (0, 0, length / 2)]
        if geom == p.GEOM_CAPSULE:  # PyBullet draws a capsule as a rimmed hull with two poles
            pts.append(np.array([[0, 0, length / 2 + radius], [0, 0, -length / 2 - radius]]))
        return _support_points(np.vstack(pts), _HULL_MARGIN)
    if geom == p.GEOM_MESH:
        name = filename.decode(errors="replace") if filename else ""
        if name and name != "unknown_file" and os.path.isfile(name):
            import trimesh

            mesh = trimesh.load(name, force="mesh")
            return np.asarray(mesh.vertices, float) * np.asarray(dims[:3])
    return None


def _body_parts(bc, body: int, shapes) -> tuple[_Part, ...]:
    parts = []
    for s in shapes:
        link, geom, dims, filename, pos, orn = s[1], s[2], s[3], s[4], s[5], s[6]
        pts = _shape_points(geom, dims, filename)
        if pts is not None:
            parts.append(_Part(link, "link", pts @ _rotation(orn).T + np.asarray(pos)))
            continue
        if geom == p.GEOM_MESH:
            # a mesh built from vertices: its collision mesh (the same vertices, as the
            # object builders make them) stands in; PyBullet gives it in the inertial frame
            _n, verts = bc.getMeshData(body, link)
            if len(verts):
                parts.append(_Part(link, "inertial", np.asarray(verts, float)))
                continue
        # anything else: the link's bounding box now, in world coordinates
        lo, hi = (np.asarray(v) for v in bc.getAABB(body, link))
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        parts.append(_Part(link, "world", corners))
    return tuple(parts)


class _OutlineCache:
    """Outline parts per body, rebuilt when the body's visual shapes change; and each body's
    last silhouette with what it was computed from (``project_silhouette``)."""

    def __init__(self):
        self._cache: dict[int, tuple[tuple, tuple[_Part, ...], tuple]] = {}
        self.last: dict[int, tuple] = {}

    def parts(self, bc, body: int) -> tuple[tuple[_Part, ...], tuple[np.ndarray, np.ndarray]]:
        """The body's parts and its base's inertial frame in the base link frame."""
        shapes = tuple(bc.getVisualShapeData(body))
        hit = self._cache.get(body)
        if hit is not None and hit[0] == shapes and all(part.frame != "world" for part in hit[1]):
            return hit[1], hit[2]
        dyn = bc.getDynamicsInfo(body, -1)
        entry = (shapes, _body_parts(bc, body, shapes), (np.asarray(dyn[3], float), _rotation(dyn[4])))
        self._cache[body] = entry
        return entry[1], entry[2]


def _part_frame(bc, body: int, part: _Part, base_inertial) -> tuple[np.ndarray, np.ndarray]:
    """World position and rotation of the frame a part's points are given in."""
    if part.link >= 0:
        st = bc.getLinkState(body, part.link, computeForwardKinematics=1)
        pos, orn = (st[4], st[5]) if part.frame == "link" else (st[0], st[1])
        return np.asarray(pos, float), _rotation(orn)
    com, orn = bc.getBasePositionAndOrientation(body)
    r_com = _rotation(orn)
    if part.frame == "inertial":
        return np.asarray(com, float), r_com
    off, r_off = base_inertial  # the base's inertial frame in its link frame
    r_link = r_com @ r_off.T
    return np.asarray(com, float) - r_link @ off, r_link


def _fill_convex(canvas: np.ndarray, xy: np.ndarray, origin: np.ndarray) -> None:
    """Set the canvas pixels whose sample point lies in the convex hull of ``xy``.

    The pixel at canvas [r, c] samples image point (origin + (c, r)), the rule PyBullet's
    rasterisers follow (a pixel is drawn when its sample point is covered).
    """
    hull = xy[cv2.convexHull(xy.astype(np.float32), returnPoints=False)[:, 0]] - origin
    if len(hull) < 3:
        return
    c0, r0 = np.maximum(np.ceil(hull.min(axis=0)).astype(int), 0)
    c1, r1 = np.minimum(np.floor(hull.max(axis=0)).astype(int), (canvas.shape[1] - 1, canvas.shape[0] - 1))
    if c1 < c0 or r1 < r0:
        return
    cols = np.arange(c0, c1 + 1, dtype=float)[None, :]
    rows = np.arange(r0, r1 + 1, dtype=float)[:, None]
    a, b = hull, np.roll(hull, -1, axis=0)
    sign = np.sign(np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1])) or 1.0
    # every edge's half-plane test at once ([edge, row, column]), element for element the
    # arithmetic of one edge at a time
    (ax, ay), (bx, by) = (v.T[:, :, None, None] for v in (a, b))
    side = sign * ((bx - ax) * (rows - ay) - (by - ay) * (cols - ax))
    canvas[r0:r1 + 1, c0:c1 + 1] |= (side >= -1e-9).all(axis=0)


class _PartFrames:
    """The world frames of a body's parts now, each link's read once, in the order asked."""

    def __init__(self, bc, body: int, base_inertial):
        self.bc, self.body, self.base_inertial = bc, body, base_inertial
        self._frames: dict[tuple[int, str], tuple[np.ndarray, np.ndarray]] = {}

    def get(self, part: _Part) -> tuple[np.ndarray, np.ndarray]:
        key = (part.link, part.frame)
        if key not in self._frames:
            self._frames[key] = _part_frame(self.bc, self.body, part, self.base_inertial)
        return self._frames[key]

    def fingerprint(self, part: _Part) -> bytes:
        """The part's frame (or fixed world points) as bytes, to tell whether it moved."""
        if part.frame == "world":
            return part.points.tobytes()
        pos, rot = self.get(part)
        return pos.tobytes() + rot.tobytes()


def project_silhouette(bc, body_id: int, camera: CameraView, near: float = NEAR,
                       cache: _OutlineCache | None = None) -> Silhouette:
    """The body's unoccluded outline in the camera, from its visual shapes (convex parts).

    With a ``cache``, a body that the same camera sees with the same parts in the same
    place, bit for bit, as at the last call gets that call's silhouette (the frames are
    read in the order a fresh computation reads them)."""
    cache = _OutlineCache() if cache is None else cache
    body = int(body_id)
    parts, base_inertial = cache.parts(bc, body)
    com = np.asarray(bc.getBasePositionAndOrientation(body)[0], float)
    frames = _PartFrames(bc, body, base_inertial)
    scene = (camera.view.tobytes(), camera.projection.tobytes(), camera.width, camera.height, camera.renderer,
             float(near), com.tobytes())
    last = cache.last.get(body)
    if (last is not None and last[0] is parts and last[1] == scene
            and all(frames.fingerprint(part) == seen for part, seen in zip(parts, last[2]))):
        return last[3]
    sil, visited = _silhouette(parts, frames, com, camera, near)
    cache.last[body] = (parts, scene, [frames.fingerprint(part) for part in parts[:visited]], sil)
    return sil


def _silhouette(parts, frames: _PartFrames, com: np.ndarray, camera: CameraView,
                near: float) -> tuple[Silhouette, int]:
    """The silhouette from the parts' frames, and how many parts it looked at."""
    (c_xy,), (c_depth,) = camera.project(com[None])
    center = (float(c_xy[0]), float(c_xy[1])) if c_depth > near else None
    projected = []
    for k, part in enumerate(parts):
        if part.frame == "world":
            world = part.points
        else:
            pos, rot = frames.get(part)
            world = part.points @ rot.T + pos
        xy, depth = camera.project(world)
        if (depth <= near).any():
            return Silhouette(False, center=center), k + 1
        projected.append(xy)
    n = len(parts)
    if not projected:
        return Silhouette(False, center=center), n
    w, h = camera.width, camera.height
    allxy = np.vstack(projected)
    # rasterise on a canvas around the outline, limited to three image sizes each way
    lo = np.maximum(np.floor(allxy.min(axis=0)).astype(int) - 1, (-w, -h))
    hi = np.minimum(np.ceil(allxy.max(axis=0)).astype(int) + 2, (2 * w, 2 * h))
    if (hi <= lo).any():
        return Silhouette(True, np.zeros((h, w), bool), 0, NO_BOX, center), n
    canvas = np.zeros((hi[1] - lo[1], hi[0] - lo[0]), bool)
    for xy in projected:
        _fill_convex(canvas, xy, lo)
    ys, xs = np.nonzero(canvas)
    if len(xs) == 0:
        return Silhouette(True, np.zeros((h, w), bool), 0, NO_BOX, center), n
    box = (int(xs.min() + lo[0]), int(ys.min() + lo[1]), int(xs.max() + lo[0]) + 1, int(ys.max() + lo[1]) + 1)
    mask = np.zeros((h, w), bool)
    x0, y0 = max(0, lo[0]), max(0, lo[1])
    x1, y1 = min(w, hi[0]), min(h, hi[1])
    if x1 > x0 and y1 > y0:
        mask[y0:y1, x0:x1] = canvas[y0 - lo[1]:y1 - lo[1], x0 - lo[0]:x1 - lo[0]] > 0
    return Silhouette(True, mask, int(len(xs)), box, center), n
