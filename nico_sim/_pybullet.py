"""PyBullet, imported quietly.

PyBullet's C code prints its build time (stderr) on import and "argv[0]=" (stdout) on every
connect; in a corpus run that is two lines per worker and sample in the middle of the
progress bar. Every module of nico_sim imports pybullet from here.
"""
from __future__ import annotations

import ctypes
import os
import sys
from contextlib import contextmanager


@contextmanager
def c_output_silenced():
    """Send C-level stdout and stderr to /dev/null meanwhile (Python's own output is flushed
    first; an exception's traceback is printed after both are restored)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
            os.dup2(null.fileno(), 2)
        yield
    finally:
        ctypes.CDLL(None).fflush(None)
        for fd, copy in zip((1, 2), saved):
            os.dup2(copy, fd)
            os.close(copy)


with c_output_silenced():
    import pybullet as p
from pybullet_utils import bullet_client  # noqa: E402 - after pybullet, whose banner is silenced above


class BulletClient(bullet_client.BulletClient):
    """pybullet_utils' client with its bound functions kept: the stock one builds a new
    ``functools.partial`` on every attribute access (a few microseconds, ~50k times a sample)."""

    def __getattr__(self, name):
        attribute = super().__getattr__(name)
        if name != "disconnect":  # disconnect marks the client closed each time it is fetched
            self.__dict__[name] = attribute
        return attribute


__all__ = ["BulletClient", "bullet_client", "c_output_silenced", "p"]
