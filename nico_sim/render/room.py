"""A room around the table for the ``room`` knob (``nico_sim.variation``): a floor, four walls
and a window in the wall the robot faces, instead of the white void.

Every part is a visual-only box (no collision shape: nothing can touch it, and the physics
is the unvaried one), made with ``build_room`` before any camera renders. The walls stand
beyond the arm's reach (``check_room``) and the far wall behind the caregiver's camera. The
walls wear a flat colour from ``WALL_COLORS``, the floor one of the procedural textures of
``FLOOR_TEXTURES`` (256 px, numpy and OpenCV, deterministic from the name). The window is a
pale-blue pane in a white frame, a few millimetres in front of the far wall. The room never
moves, so the table backdrop (``nico_sim.render.backdrop``) draws it with the table once per
camera.

What the cameras see of it: the eyes look down at the table, so they see the far wall up to
about 0.65 m above the floor, beside and beyond the table (a window whose sill is higher
stays out of their view), and the floor and side walls at the edges; the caregiver's camera
sees the floor and the wall behind the robot.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

from .. import urdf_builder as ub
from ..objects.textures import cached_png

WALL_COLORS: dict[str, tuple[float, float, float]] = {
    "cream": (0.93, 0.89, 0.78), "sage": (0.69, 0.76, 0.64), "sky": (0.66, 0.78, 0.88),
    "blush": (0.90, 0.74, 0.72), "grey": (0.70, 0.70, 0.72), "butter": (0.95, 0.88, 0.58),
}
FLOOR_TEXTURES = ("oak", "tiles", "carpet", "lino")
SIZE = 256
WALL_HEIGHT = 2.4  # m
WALL_THICKNESS = 0.02
WINDOW_HEIGHT = 1.1
FRAME_BAR = 0.04  # m, the width of the window frame's bars
FLOOR_TOP = -0.001  # m: a hair under the chair's and table's feet, so no depth ties with them
PANE_RGB = (0.72, 0.86, 0.97)
FRAME_RGB = (0.96, 0.96, 0.95)


@dataclass(frozen=True)
class Room:
    """One drawn room: metres in the world frame (x from the robot to the table, y to its left)."""

    wall: str  # a key of WALL_COLORS
    floor: str  # one of FLOOR_TEXTURES
    far_wall_m: float  # x of the wall the robot faces (beyond the caregiver)
    back_wall_m: float  # how far behind the robot (x = -back_wall_m) the wall behind it stands
    side_wall_m: float  # the side walls at y = +-side_wall_m
    window_y_m: float  # the window's centre along the far wall
    window_width_m: float
    sill_m: float  # the window's lower edge above the floor

    def as_record(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class BuiltRoom:
    """A room made in one client: what was drawn and the ids of its bodies."""

    room: Room
    bodies: tuple[int, ...]


def check_room(room: Room) -> None:
    """A ValueError unless the palette names exist and every wall stands beyond the arm's
    reach, the table and the caregiver's camera, with the window on its wall."""
    if room.wall not in WALL_COLORS:
        raise ValueError(f"room wall colour {room.wall!r}: allowed {', '.join(WALL_COLORS)}")
    if room.floor not in FLOOR_TEXTURES:
        raise ValueError(f"room floor {room.floor!r}: allowed {', '.join(FLOOR_TEXTURES)}")
    shoulder_y = ub.SHOULDER_XYZ_IN_TORSO[1]
    table_x = ub.TABLE_CENTER_XY[0] + ub.TABLE_TOP_SIZE[0] / 2
    table_y = max(abs(ub.TABLE_CENTER_XY[1] + s * ub.TABLE_TOP_SIZE[1] / 2) for s in (-1, 1))
    if (room.back_wall_m <= ub.ARM_REACH or room.side_wall_m - abs(shoulder_y) <= ub.ARM_REACH
            or room.side_wall_m <= table_y or room.far_wall_m <= max(table_x, ub.ARM_REACH)):
        raise ValueError(f"room {room}: a wall within the arm's reach ({ub.ARM_REACH:.3f} m) or the table")
    if abs(room.window_y_m) + room.window_width_m / 2 > room.side_wall_m:
        raise ValueError(f"room window at y {room.window_y_m}, {room.window_width_m} m wide: off its wall")


def floor_texture_image(name: str) -> np.ndarray:
    """The floor texture ``name`` (one of FLOOR_TEXTURES) as uint8 RGB [SIZE, SIZE, 3]."""
    if name not in FLOOR_TEXTURES:
        raise ValueError(f"unknown floor texture {name!r}: allowed {', '.join(FLOOR_TEXTURES)}")
    rng = np.random.default_rng(FLOOR_TEXTURES.index(name) + 101)
    y, x = np.mgrid[0:SIZE, 0:SIZE].astype(np.float32)
    if name == "oak":  # planks along x, each its own shade, dark joints between them
        plank = (y // 16).astype(int)
        shade = rng.uniform(0.85, 1.1, plank.max() + 1)[plank]
        grain = 0.93 + 0.07 * np.sin(x * 0.25 + rng.uniform(0, 6, plank.max() + 1)[plank] + y * 0.8)
        img = np.array((176.0, 128.0, 82.0), np.float32) * (shade * grain)[..., None]
        img[(y % 16) < 1] *= 0.55
    elif name == "tiles":  # light square tiles with grey grout
        img = np.full((SIZE, SIZE, 3), (222.0, 220.0, 212.0), np.float32)
        img[((x % 32) < 2) | ((y % 32) < 2)] = (150.0, 150.0, 150.0)
    elif name == "carpet":  # a blue-grey pile
        pile = cv2.GaussianBlur(rng.normal(0, 1, (SIZE, SIZE)).astype(np.float32), (0, 0), 1.2)
        img = np.array((92.0, 104.0, 130.0), np.float32) * (1.0 + 0.25 * pile)[..., None]
    else:  # lino: beige with soft blotches
        blotch = cv2.GaussianBlur(rng.normal(0, 1, (SIZE, SIZE)).astype(np.float32), (0, 0), 9) * 8.0
        img = np.array((205.0, 190.0, 160.0), np.float32) * (1.0 + 0.08 * blotch)[..., None]
    return np.clip(img, 0, 255).astype(np.uint8)


def _box(bc, centre, half, rgb, texture: int | None = None) -> int:
    vis = bc.createVisualShape(bc.GEOM_BOX, halfExtents=list(half), rgbaColor=[*rgb, 1.0])
    body = bc.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=vis,
                              basePosition=list(centre))
    if texture is not None:
        bc.changeVisualShape(body, -1, textureUniqueId=texture, rgbaColor=[1.0, 1.0, 1.0, 1.0])
    return body


def build_room(bc, room: Room) -> BuiltRoom:
    """Make the room's visual-only bodies in client ``bc``: floor, far, back and side walls,
    then the window's pane and frame."""
    check_room(room)
    far, back, side, t = room.far_wall_m, room.back_wall_m, room.side_wall_m, WALL_THICKNESS
    wall = WALL_COLORS[room.wall]
    mid_x, half_x = (far - back) / 2, (far + back) / 2
    h = WALL_HEIGHT / 2
    floor_tex = bc.loadTexture(str(cached_png(floor_texture_image(room.floor), f"floor-{room.floor}")))
    bodies = [
        _box(bc, (mid_x, 0.0, FLOOR_TOP - t / 2), (half_x, side, t / 2), (1.0, 1.0, 1.0), floor_tex),
        _box(bc, (far + t / 2, 0.0, h), (t / 2, side, h), wall),
        _box(bc, (-back - t / 2, 0.0, h), (t / 2, side, h), wall),
        _box(bc, (mid_x, side + t / 2, h), (half_x, t / 2, h), wall),
        _box(bc, (mid_x, -side - t / 2, h), (half_x, t / 2, h), wall),
    ]
    wy, ww, sill = room.window_y_m, room.window_width_m, room.sill_m
    wz = sill + WINDOW_HEIGHT / 2
    bodies.append(_box(bc, (far - 0.004, wy, wz), (0.003, ww / 2, WINDOW_HEIGHT / 2), PANE_RGB))
    bar, x_bar = FRAME_BAR / 2, far - 0.01
    for dz in (-1, 1):  # sill and lintel
        bodies.append(_box(bc, (x_bar, wy, wz + dz * (WINDOW_HEIGHT / 2 - bar)), (0.006, ww / 2, bar), FRAME_RGB))
    for dy in (-1, 0, 1):  # the jambs and the mullion between the two casements
        bodies.append(_box(bc, (x_bar, wy + dy * (ww / 2 - bar), wz), (0.006, bar, WINDOW_HEIGHT / 2), FRAME_RGB))
    return BuiltRoom(room, tuple(bodies))
