"""The eye cameras' names and the image sizes they take. No pybullet here: collect's corpus
layout and plan use these too."""
from __future__ import annotations

EYES: tuple[str, ...] = ("left", "right")
MAX_SIZE = 2048  # pixels, the largest width or height


def check_eye(which: str) -> None:
    """A ValueError unless ``which`` names an eye."""
    if which not in EYES:
        raise ValueError(f"eye {which!r}: allowed are 'left', 'right'")


def check_image_size(name: str, value) -> None:
    """A ValueError naming ``name`` unless ``value`` is an even integer in [16, MAX_SIZE]
    (EMIL's mp4 videos need even sizes)."""
    if not isinstance(value, int) or isinstance(value, bool) or not 16 <= value <= MAX_SIZE or value % 2:
        raise ValueError(f"{name} {value!r} must be an even integer in [16, {MAX_SIZE}]")
