"""Pinhole camera geometry: a camera at one instant, the eyes' poses, pixel rectangles.

``CameraView`` holds a camera's OpenGL view and projection matrices and projects world
points into its image (pixel indices: x the column, y the row from the top, shifted to
where the renderer samples a pixel). ``eye_pose`` and ``eye_pose_at`` give an eye link's
pose now and at another head pose. A ``Rect`` is (x0, y0, x1, y1), half-open pixels.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .._pybullet import p
from .eyes import check_eye
from .renderers import PIXEL_SAMPLE_OFFSET

NEAR, FAR = 0.02, 4.0  # m, the clipping planes; the eye sits just inside the head's shell, so near clears it

Rect = tuple[int, int, int, int]
NO_BOX: Rect = (-1, -1, -1, -1)


def check_rect(rect: Sequence[int], width: int, height: int) -> Rect:
    """The rectangle as four ints, checked to lie inside a width x height image."""
    try:
        x0, y0, x1, y1 = (int(v) for v in rect)
    except (TypeError, ValueError):
        raise ValueError(f"crop rectangle {rect!r}: need four integers (x0, y0, x1, y1)") from None
    if not (0 <= x0 < x1 <= width and 0 <= y0 < y1 <= height):
        raise ValueError(f"crop rectangle {tuple(rect)}: need 0 <= x0 < x1 <= {width} and 0 <= y0 < y1 <= {height}")
    return (x0, y0, x1, y1)


def crop(image: np.ndarray, rect: Sequence[int]) -> np.ndarray:
    """The part of an image [H, W] or [H, W, C] inside rect (x0, y0, x1, y1), half-open."""
    image = np.asarray(image)
    if image.ndim not in (2, 3):
        raise ValueError(f"image of shape {image.shape}: expected [H, W] or [H, W, C]")
    x0, y0, x1, y1 = check_rect(rect, image.shape[1], image.shape[0])
    return image[y0:y1, x0:x1]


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

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Image coordinates [N, 2] of world points [N, 3] and their depth [N] along the view axis (m)."""
        pts = np.asarray(points, float).reshape(-1, 3)
        cam = pts @ self.view[:3, :3].T + self.view[:3, 3]
        clip = cam @ self.projection[:2, :3].T + self.projection[:2, 3]
        w = cam @ self.projection[3, :3] + self.projection[3, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            ndc = clip / w[:, None]
        dx, dy = PIXEL_SAMPLE_OFFSET[self.renderer]
        x = (ndc[:, 0] + 1.0) * 0.5 * self.width + dx
        y = (1.0 - ndc[:, 1]) * 0.5 * self.height + dy
        return np.column_stack([x, y]), -cam[:, 2]

    def pybullet_matrices(self) -> tuple[list[float], list[float]]:
        return self.view.ravel(order="F").tolist(), self.projection.ravel(order="F").tolist()


def rotation_matrix(quat) -> np.ndarray:
    """3x3 rotation matrix of a PyBullet quaternion (x, y, z, w)."""
    return np.array(p.getMatrixFromQuaternion(quat), dtype=float).reshape(3, 3)


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def eye_pose(robot, which: str) -> tuple[np.ndarray, np.ndarray]:
    """World position and rotation matrix (columns: view direction, left, up) of an eye now."""
    check_eye(which)
    pos, quat = robot.link_pose(f"{which}_eye")
    return pos, rotation_matrix(quat)


def eye_pose_at(robot, which: str, head_z: float, head_y: float) -> tuple[np.ndarray, np.ndarray]:
    """An eye's world pose if the head stood at (head_z, head_y) rad, without moving it.

    The head link's frame sits on the neck pivot and turns by Rz(head_z) Ry(head_y) (the
    URDF's head_z then head_y joints), so the pose follows from the current one.
    """
    check_eye(which)
    qz, qy = robot.joint_angles(("head_z", "head_y"))
    p_head, q_head = robot.link_pose("head")
    r_head = rotation_matrix(q_head)
    p_eye, r_eye = eye_pose(robot, which)
    offset, r_rel = r_head.T @ (p_eye - p_head), r_head.T @ r_eye
    r_torso = r_head @ (_rot_z(qz) @ _rot_y(qy)).T
    r_new = r_torso @ _rot_z(float(head_z)) @ _rot_y(float(head_y))
    return p_head + r_new @ offset, r_new @ r_rel



