"""Procedural table-top textures for the ``texture`` knob (``nico_sim.variation``): each a
256 px RGB image made with numpy and OpenCV, deterministic from its name, loaded onto the
table's visual shapes (top and legs) before any camera renders."""
from __future__ import annotations

import cv2
import numpy as np

from ..objects.textures import cached_png

TABLE_TEXTURES = ("birch", "walnut", "checker", "speckle", "cloth")
SIZE = 256


def table_texture_image(name: str) -> np.ndarray:
    """The texture ``name`` (one of TABLE_TEXTURES) as uint8 RGB [SIZE, SIZE, 3]."""
    if name not in TABLE_TEXTURES:
        raise ValueError(f"unknown table texture {name!r}: allowed {', '.join(TABLE_TEXTURES)}")
    rng = np.random.default_rng(TABLE_TEXTURES.index(name) + 1)
    y, x = np.mgrid[0:SIZE, 0:SIZE].astype(np.float32)
    if name in ("birch", "walnut"):  # wood grain: warped stripes along x
        base = np.array((214.0, 184.0, 140.0) if name == "birch" else (110.0, 72.0, 45.0), np.float32)
        warp = cv2.GaussianBlur(rng.normal(0, 1, (SIZE, SIZE)).astype(np.float32), (0, 0), 12) * 60.0
        grain = 0.5 + 0.5 * np.sin((y + warp) * 0.35)
        img = base * (0.82 + 0.18 * grain)[..., None]
    elif name == "checker":  # a play mat of 8 x 8 squares
        squares = ((x // (SIZE // 8) + y // (SIZE // 8)) % 2)[..., None]
        img = np.where(squares > 0, np.float32(235.0), np.array((70.0, 120.0, 190.0), np.float32))
    elif name == "speckle":  # laminate with flecks
        img = np.full((SIZE, SIZE, 3), (200.0, 200.0, 196.0), np.float32)
        flecks = rng.random((SIZE, SIZE)) < 0.02
        img[flecks] = (90.0, 90.0, 95.0)
        img = cv2.GaussianBlur(img, (0, 0), 0.7)
    else:  # cloth: a woven red tablecloth
        weave = 0.85 + 0.15 * (np.sin(x * 1.6) * np.sin(y * 1.6))
        img = np.array((170.0, 40.0, 45.0), np.float32) * weave[..., None]
    return np.clip(img, 0, 255).astype(np.uint8)


def apply_table_texture(bc, table: int, name: str) -> None:
    """Put the texture ``name`` on every visual shape of the table."""
    tex = bc.loadTexture(str(cached_png(table_texture_image(name), f"table-{name}")))
    for link in range(-1, bc.getNumJoints(table)):
        bc.changeVisualShape(table, link, textureUniqueId=tex, rgbaColor=[1.0, 1.0, 1.0, 1.0])
