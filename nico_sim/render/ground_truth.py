"""Ground truth of a body in a camera frame: its box, and its unoccluded silhouette.

``box_in_mask`` gives a body's box in a frame's segmentation mask, marked with flags from
the body's unoccluded silhouette (``project_silhouette``): its visual shapes, as convex
parts, projected with the frame's camera matrices and rasterised the way PyBullet's
renderers sample pixels. See ``Box`` for the marking. ``cameras.EyeCameras.object_box``
puts the two together for a right-eye frame.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import cv2
import numpy as np

from .._pybullet import p
from .camera_geometry import NEAR, NO_BOX, CameraView, Rect, rotation_matrix

# An object counts as occluded when more interior pixels of its silhouette are hidden than
# both of these (the silhouette's one-pixel rim is left out: rasterisers disagree there).
OCCLUSION_MIN_PIXELS = 3
OCCLUSION_MIN_FRACTION = 0.02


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


def box_in_mask(seg: np.ndarray, body_id: int, silhouette: Silhouette | None = None) -> Box:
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
            import trimesh  # on demand: only a body with a mesh file needs it

            mesh = trimesh.load(name, force="mesh")
            return np.asarray(mesh.vertices, float) * np.asarray(dims[:3])
    return None


def _body_parts(bc, body: int, shapes) -> tuple[_Part, ...]:
    parts = []
    for s in shapes:
        link, geom, dims, filename, pos, orn = s[1], s[2], s[3], s[4], s[5], s[6]
        pts = _shape_points(geom, dims, filename)
        if pts is not None:
            parts.append(_Part(link, "link", pts @ rotation_matrix(orn).T + np.asarray(pos)))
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


class OutlineCache:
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
        entry = (shapes, _body_parts(bc, body, shapes), (np.asarray(dyn[3], float), rotation_matrix(dyn[4])))
        self._cache[body] = entry
        return entry[1], entry[2]


def _part_frame(bc, body: int, part: _Part, base_inertial) -> tuple[np.ndarray, np.ndarray]:
    """World position and rotation of the frame a part's points are given in."""
    if part.link >= 0:
        st = bc.getLinkState(body, part.link, computeForwardKinematics=1)
        pos, orn = (st[4], st[5]) if part.frame == "link" else (st[0], st[1])
        return np.asarray(pos, float), rotation_matrix(orn)
    com, orn = bc.getBasePositionAndOrientation(body)
    r_com = rotation_matrix(orn)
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
                       cache: OutlineCache | None = None) -> Silhouette:
    """The body's unoccluded outline in the camera, from its visual shapes (convex parts).

    With a ``cache``, a body that the same camera sees with the same parts in the same
    place, bit for bit, as at the last call gets that call's silhouette (the frames are
    read in the order a fresh computation reads them)."""
    cache = OutlineCache() if cache is None else cache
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
