"""How frames are drawn: the two renderers, the fixed lighting, and the EGL probe.

``"tiny"`` (PyBullet's TinyRenderer, CPU, the default) or ``"egl"`` (the eglRenderer
plugin, ER_BULLET_HARDWARE_OPENGL). They draw different pixels, so a corpus uses one and
records it (``EyeCameras.renderer_info``). The plugin draws only bodies created after it
is loaded, and once loaded it draws every image of its client, so ``"egl"`` needs
``prepare_renderer(bc, "egl")`` on the fresh client before the scene is built; asking for
a renderer the client cannot give raises ``RendererUnavailableError``, never a silent
fallback. Lighting is fixed (``LIGHT``), shadows off by default: same scene, same pixels.
PyBullet 3.2.7's eglRenderer cannot draw meshes built from vertices (the object
catalogue's ellipsoids: apples, tomatoes, animals); such objects are invisible there.
"""
from __future__ import annotations

import ctypes
import importlib.util
import os
import sys
import tempfile
import weakref
from contextlib import contextmanager
from typing import Iterator

import numpy as np

from .._pybullet import bullet_client, c_output_silenced, p

RENDERERS = ("tiny", "egl")
PYBULLET_RENDERER = {"tiny": p.ER_TINY_RENDERER, "egl": p.ER_BULLET_HARDWARE_OPENGL}
# Where each renderer samples pixel (column j, row i), in continuous image coordinates
# (0..width from the left, 0..height from the top): TinyRenderer at (j, i + 1) (measured),
# OpenGL at the pixel centre (j + 1/2, i + 1/2). Projected points are shifted by minus that.
PIXEL_SAMPLE_OFFSET = {"tiny": (0.0, -1.0), "egl": (-0.5, -0.5)}
# Fixed lighting: a lamp above the table, a little to the robot's left; PyBullet's
# coefficients. lightDirection is the lamp's position (PyBullet lights towards the origin).
LIGHT = dict(
    lightDirection=(0.6, 0.5, 2.0), lightColor=(1.0, 1.0, 1.0), lightDistance=2.0,
    lightAmbientCoeff=0.6, lightDiffuseCoeff=0.35, lightSpecularCoeff=0.05,
)


class RendererUnavailableError(RuntimeError):
    """The requested renderer cannot draw in this client or on this machine."""


def check_renderer_name(renderer: str) -> None:
    """A ValueError naming the allowed renderers unless ``renderer`` is one of them."""
    if renderer not in RENDERERS:
        raise ValueError(f"renderer {renderer!r}: allowed are {', '.join(map(repr, RENDERERS))}")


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
    check_renderer_name(renderer)
    if renderer == "tiny":
        return renderer_in_use(bc, "tiny")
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


def renderer_in_use(bc, renderer: str) -> dict:
    """What this client renders with, checked against what is asked for."""
    check_renderer_name(renderer)
    if renderer == "tiny":
        if bc in _EGL_CLIENTS:
            raise RendererUnavailableError(
                "renderer 'tiny': this client has the eglRenderer plugin loaded, which then draws "
                "every image; use renderer='egl' here or a client without the plugin")
        return {"renderer": "tiny"}
    if bc not in _EGL_CLIENTS:
        raise RendererUnavailableError(
            "renderer 'egl': not prepared in this client; call nico_sim.render.renderers.prepare_renderer(bc, 'egl') "
            "right after connecting, before the scene's bodies are created")
    return dict(_EGL_CLIENTS[bc])
