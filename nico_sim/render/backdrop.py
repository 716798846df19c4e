"""The table drawn once per camera and laid under every frame: TinyRenderer's shading saved.

The table never moves and the cameras stand still during an episode (the eyes follow the
head, which holds its pose to the bit), yet TinyRenderer shades the table top again in
every frame: half the pixels of an eye frame. ``TableBackdrop`` hides the scene's table
(alpha 0: TinyRenderer then draws none of it) and keeps a second, private DIRECT client
holding only the table, posed the same. For each camera it renders that table once
(colour, depth, segmentation) and caches it by the exact view and projection; every frame
then renders only what moves and takes the table's pixel wherever the table is nearer.

Same pixels as drawing the table with the scene: TinyRenderer draws the table first (it is
the scene's first body) and a later fragment wins a depth tie, so the table shows exactly
where its depth is nearer than what the rest of the scene drew there. Its segmentation id
is the scene's table id. The one exception is a near tie: getCameraImage returns depth
rounded from the depth buffer, so where the table and something touching it (an object's
face resting on the top) lie within a few float steps of each other the returned depths
cannot tell which one TinyRenderer kept. A frame with such a pixel (``TIE_DEPTH``) is drawn
again with the table shown (``table_shown``), as before. Of three default samples with
flat objects lying on the table, 2, 20 and 204 of their 1800, 1830 and 1578 frames were
(the 204 nearly all teacher frames of the blue tissues).

A corpus then holds the pixels it held before, but for TinyRenderer's own noise: it keeps
some state between calls (the same view rendered twice in a row differs in 3-4 pixels per
500 frames by one colour step), and a frame drawn again changes what later frames inherit,
so a sample with redrawn frames may differ in a few pixels by one step from the same
sample drawn with the table shown in every frame.
Frames, boxes and segmentation of a sample without redraws are identical
(tests/test_backdrop.py, tests/test_recording_identity.py).

A room round the table (the ``room`` knob, ``nico_sim.render.room``) never moves either: the
backdrop hides it in the scene too, makes it again in its own client beside the table, and
lays the two under every frame the same way (what the scene draws of it with the table is the
same set of pixels; a near tie shows both again).

Only for the ``"tiny"`` renderer: the EGL plugin draws alpha differently.
"""
from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator

import numpy as np

from .. import urdf_builder as ub
from .._pybullet import BulletClient, c_output_silenced, p
from .room import BuiltRoom, build_room

# Returned depths (0 near .. 1 far) this close are a tie the composite cannot settle: 4 float
# steps at 1.0, 8 at 0.5-1 (measured: every differing pixel lay within 1 step)
TIE_DEPTH = 4 * float(np.spacing(np.float32(1.0)))
LAYERS_KEPT = 16  # table layers cached (a recording uses 3; a moving head makes new ones)


class TableBackdrop:
    """The scene's table hidden in ``bc`` and drawn from a private client instead.

    ``lay_under(view, proj, width, height, render_kw, rgba, depth, seg)`` puts the table into
    a frame rendered without it, or says the frame must be drawn with the table
    (``table_shown()``). ``laid`` and ``redrawn`` count the frames of each kind. ``close()``
    shows the scene's table again and drops the private client; the backdrop is also a
    context manager. ``texture``: the table's texture (the ``texture`` knob); ``room``: the
    scene's room (the ``room`` knob), laid under with the table.
    """

    def __init__(self, bc, table: int, texture: str | None = None, room: BuiltRoom | None = None):
        self.bc = bc
        self.table = int(table)
        with c_output_silenced():
            self._own = BulletClient(connection_mode=p.DIRECT)
        self._own_table = self._own.loadURDF(str(ub.TABLE_URDF), useFixedBase=True)
        if texture is not None:  # the scene's table wears it too (the `texture` knob)
            from .table_textures import apply_table_texture

            apply_table_texture(self._own, self._own_table, texture)
        pos, orn = bc.getBasePositionAndOrientation(self.table)
        self._own.resetBasePositionAndOrientation(self._own_table, pos, orn)
        pairs = [(self.table, self._own_table)]  # (scene body, its twin in the own client)
        if room is not None:
            pairs += zip(room.bodies, build_room(self._own, room.room).bodies)
        self._colours = [(body, self._shape_colours(bc, body)) for body, _ in pairs]
        for (body, colours), (_, twin) in zip(self._colours, pairs):
            if self._shape_colours(self._own, twin) != colours:
                self._own.disconnect()
                what = "the table of " + ub.TABLE_URDF.name if body == self.table else "a part of the room"
                raise ValueError(f"body {body} is not {what} as loaded (its visual shapes differ)")
        # the own client's segmentation ids (and -1, nothing) to the scene's
        self._scene_id = np.full(self._own.getNumBodies() + 1, -1, dtype=np.int32)
        for body, twin in pairs:
            self._scene_id[twin + 1] = body
        self._cache: dict[tuple, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._set_alpha(hidden=True)
        self._closed = False
        self.laid = 0
        self.redrawn = 0

    @staticmethod
    def _shape_colours(bc, body: int) -> list[tuple[int, int, tuple[float, ...]]]:
        """(link, shape index within the link, rgba) of each visual shape."""
        out, seen = [], {}
        for shape in bc.getVisualShapeData(body):
            link = shape[1]
            out.append((link, seen.get(link, 0), tuple(shape[7])))
            seen[link] = seen.get(link, 0) + 1
        return out

    def _set_alpha(self, hidden: bool) -> None:
        for body, colours in self._colours:
            for link, index, rgba in colours:
                colour = [*rgba[:3], 0.0] if hidden else list(rgba)
                self.bc.changeVisualShape(body, link, shapeIndex=index, rgbaColor=colour)

    def layer(self, view: list[float], proj: list[float], width: int, height: int,
              render_kw: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The table (and room) alone from this camera: rgba uint8 [H, W, 4], depth float32
        [H, W], segmentation int32 [H, W] (the scene's ids of the table and room, -1
        elsewhere); cached."""
        if self._closed:
            raise RuntimeError("this TableBackdrop is closed")
        key = (width, height, tuple(view), tuple(proj), tuple(sorted(render_kw.items())))
        hit = self._cache.get(key)
        if hit is None:
            w, h, rgba, depth, seg = self._own.getCameraImage(width, height, view, proj, flags=0, **render_kw)
            rgba = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)
            depth = np.asarray(depth, dtype=np.float32).reshape(h, w)
            seg = self._scene_id[np.asarray(seg).reshape(h, w) + 1]
            for a in (rgba, depth, seg):
                a.flags.writeable = False
            if len(self._cache) >= LAYERS_KEPT:
                del self._cache[next(iter(self._cache))]  # the oldest
            hit = self._cache[key] = (rgba, depth, seg)
        return hit

    def lay_under(self, view: list[float], proj: list[float], width: int, height: int, render_kw: dict,
                  rgba: np.ndarray, depth: np.ndarray, seg: np.ndarray | None) -> bool:
        """Put the table into a frame rendered without it, in place: rgba [H, W, 4] uint8,
        depth [H, W] and, if given, seg [H, W], all as getCameraImage returned them. False
        (nothing changed) where a near tie leaves the frame to be drawn with the table."""
        t_rgba, t_depth, t_seg = self.layer(view, proj, width, height, render_kw)
        depth = depth.reshape(height, width)
        gap = t_depth - depth
        if ((np.abs(gap) <= TIE_DEPTH) & (depth < 1.0)).any():  # where both are empty (1.0) nothing is tied
            self.redrawn += 1
            return False
        nearer = gap < 0
        np.copyto(rgba, t_rgba, where=nearer[..., None])
        if seg is not None:
            np.copyto(seg, t_seg, where=nearer)
        self.laid += 1
        return True

    @contextmanager
    def table_shown(self) -> Iterator[None]:
        """The scene's table (and room) drawn again meanwhile (for a frame with a near tie)."""
        self._set_alpha(hidden=False)
        try:
            yield
        finally:
            self._set_alpha(hidden=True)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._cache.clear()
            try:
                self._set_alpha(hidden=False)
            except p.error:  # the scene's client is already gone
                pass
            self._own.disconnect()

    def __enter__(self) -> "TableBackdrop":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
