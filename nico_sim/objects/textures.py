"""Procedural object textures (numpy + OpenCV), deterministic from the object's name.

Each texture is an RGB image with the object's base colour and a pattern of its kind:
dots of a die face, plush fuzz, sponge pores, wood grain, printed tissue pack, fruit
speckles, a car's windows and stripe, banana ridges, an animal's eye. PyBullet needs a
file to load a texture, so images go to a per-user cache folder, written atomically.
"""
from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import cv2
import numpy as np

from .catalog import ObjectSpec, name_seed, rgb255

SIZE = 128


def _noise(rng: np.random.Generator, sigma: float, blur: int) -> np.ndarray:
    n = rng.normal(0.0, 1.0, (SIZE, SIZE)).astype(np.float32)
    if blur > 1:
        n = cv2.GaussianBlur(n, (0, 0), blur)
        n /= max(float(n.std()), 1e-6)
    return n * sigma


def texture_image(spec: ObjectSpec) -> np.ndarray:
    """The object's texture, uint8 RGB [SIZE, SIZE, 3]; the same name gives the same pixels."""
    rng = np.random.default_rng(name_seed(spec.name))
    base = rgb255(spec).astype(np.float32)
    img = np.ones((SIZE, SIZE, 3), np.float32) * base
    kind = spec.texture
    if kind == "plain":
        img *= 1.0 + _noise(rng, 0.02, 2)[..., None]
    elif kind == "plush":
        img *= 1.0 + _noise(rng, 0.12, 1)[..., None] + _noise(rng, 0.06, 6)[..., None]
    elif kind == "pores":
        img *= 1.0 + _noise(rng, 0.04, 3)[..., None]
        for _ in range(160):
            c = tuple(int(v) for v in rng.integers(0, SIZE, 2))
            cv2.circle(img, c, int(rng.integers(1, 4)), tuple(float(v) * 0.55 for v in base), -1)
    elif kind == "wood_grain":
        y = np.arange(SIZE, dtype=np.float32)[:, None]
        grain = np.sin(y * 0.35 + 3.0 * _noise(rng, 1.0, 8)) * 0.06
        img *= (1.0 + grain)[..., None]
    elif kind == "dots":
        # a die face with five dots (every face of a box shows the whole texture)
        img *= 1.0 + _noise(rng, 0.015, 2)[..., None]
        r = SIZE // 10
        for cx, cy in ((0.25, 0.25), (0.75, 0.25), (0.5, 0.5), (0.25, 0.75), (0.75, 0.75)):
            cv2.circle(img, (int(cx * SIZE), int(cy * SIZE)), r, (20.0, 20.0, 25.0), -1, lineType=cv2.LINE_AA)
        cv2.rectangle(img, (0, 0), (SIZE - 1, SIZE - 1), tuple(float(v) * 0.8 for v in base), 2)
    elif kind == "print":
        img *= 1.0 + _noise(rng, 0.02, 2)[..., None]
        for _ in range(10):
            c = tuple(int(v) for v in rng.integers(8, SIZE - 8, 2))
            cv2.circle(img, c, int(rng.integers(5, 11)), (250.0, 250.0, 250.0), -1, lineType=cv2.LINE_AA)
        cv2.rectangle(img, (SIZE // 3, SIZE // 3), (2 * SIZE // 3, 2 * SIZE // 3), (255.0, 255.0, 255.0), 3)
    elif kind == "speckle":
        img *= 1.0 + _noise(rng, 0.05, 4)[..., None]
        for _ in range(90):
            c = tuple(int(v) for v in rng.integers(0, SIZE, 2))
            cv2.circle(img, c, 1, tuple(float(min(v * 1.25, 255.0)) for v in base), -1)
    elif kind == "car":
        img *= 1.0 + _noise(rng, 0.02, 2)[..., None]
        cv2.rectangle(img, (0, SIZE // 2 - 6), (SIZE - 1, SIZE // 2 + 6), (245.0, 245.0, 245.0), -1)
        for x0 in (SIZE // 8, 5 * SIZE // 8):
            cv2.rectangle(img, (x0, SIZE // 8), (x0 + SIZE // 4, SIZE // 3), (40.0, 60.0, 80.0), -1)
    elif kind == "banana":
        x = np.arange(SIZE, dtype=np.float32)[None, :]
        img *= (1.0 + 0.08 * np.sin(x * 0.3))[..., None] * np.ones((SIZE, 1, 1), np.float32)
        img[:, : SIZE // 12] = (70.0, 50.0, 25.0)
        img[:, -SIZE // 12 :] = (70.0, 50.0, 25.0)
    elif kind == "animal":
        img *= 1.0 + _noise(rng, 0.03, 3)[..., None]
        for cx in (SIZE // 3, 2 * SIZE // 3):
            cv2.circle(img, (cx, SIZE // 3), SIZE // 14, (15.0, 15.0, 15.0), -1, lineType=cv2.LINE_AA)
    else:
        raise ValueError(f"unknown texture {kind!r} for {spec.name!r}")
    return np.clip(img, 0, 255).astype(np.uint8)


def texture_dir() -> Path:
    d = Path(os.environ.get("NICO_SIM_TEXTURE_CACHE", Path(tempfile.gettempdir()) / f"nico_sim_textures_{os.getuid()}"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def texture_file(spec: ObjectSpec) -> Path:
    """PNG file of the object's texture (cached by content; safe with parallel workers)."""
    return cached_png(texture_image(spec), spec.texture)


def cached_png(img: np.ndarray, stem: str) -> Path:
    """An RGB image as a PNG file PyBullet can load, cached by content in ``texture_dir``
    (written atomically: safe with parallel workers)."""
    digest = hashlib.sha256(img.tobytes()).hexdigest()[:16]
    path = texture_dir() / f"{stem}-{digest}.png"
    if not path.exists():
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.png")
        cv2.imwrite(str(tmp), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        os.replace(tmp, path)
    return path
