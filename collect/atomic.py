"""Files and folders written atomically: everything of a corpus is written under a temporary
name in its final folder and renamed when complete, so a reader (or a resumed run) sees
either the whole file or none of it.

One temp-name scheme for files and folders alike: ``.tmp-<pid>-<final name>`` (`temp_path`).
A temporary entry whose process no longer runs is a leftover of a killed writer
(`stale_temps`); a resumed run removes them all (`remove_stale_temps`), ``verify`` reports them.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import errno
import os
import re
import shutil
import signal
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

TMP_PREFIX = ".tmp-"
# fault injection for the kill tests: a process with this variable set SIGKILLs itself just
# before it would put in place a path that contains the variable's text (its complete
# temporary entry left behind, as a real kill at that moment leaves it)
KILL_AT_ENV = "NICO_COLLECT_KILL_AT"
_TMP_RE = re.compile(r"^\.tmp-(\d+)-.+$")  # .tmp-<pid>-<final name>


def temp_path(path: Path | str) -> Path:
    """The temporary name of ``path`` for this process: ``.tmp-<pid>-<name>`` beside it."""
    path = Path(path)
    return path.with_name(f"{TMP_PREFIX}{os.getpid()}-{path.name}")


@contextmanager
def atomic_file(path: Path | str) -> Iterator[Path]:
    """Yield a temporary path to write; it replaces ``path`` when the block succeeds and is
    removed when it raises."""
    path = Path(path)
    tmp = temp_path(path)
    try:
        yield tmp
        _kill_point(path)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_bytes(path: Path | str, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    path = Path(path)
    with atomic_file(path) as tmp:
        tmp.write_bytes(data)
    return path


def write_text(path: Path | str, text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    return write_bytes(path, text.encode("utf-8"))


@contextmanager
def atomic_dir(path: Path | str, replace: bool = False) -> Iterator[Path]:
    """Yield a fresh temporary folder, renamed to ``path`` when the block succeeds and
    removed when it raises. ``path`` must not exist or be an empty folder, unless
    ``replace``: then a folder there is replaced whole (a seeded sample written again)."""
    path = Path(path)
    if not replace and path.exists() and not (path.is_dir() and not any(path.iterdir())):
        raise FileExistsError(f"folder {path} already exists")
    tmp = temp_path(path)
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    try:
        yield tmp
        _kill_point(path)
        _rename_dir(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _kill_point(path: Path) -> None:
    text = os.environ.get(KILL_AT_ENV)
    if text and text in str(path):
        os.kill(os.getpid(), signal.SIGKILL)


def _rename_dir(tmp: Path, path: Path) -> None:
    """Rename the complete folder ``tmp`` to ``path``. Where another writer put a folder at
    ``path`` meanwhile (an orphaned worker of a killed run writing the same, seeded sample),
    this one replaces it: swapped in one step where the system can (``renameat2`` with
    ``RENAME_EXCHANGE``), else the other moved aside first; ``path`` never holds a partial
    folder, and the one replaced is removed."""
    try:
        os.rename(tmp, path)
        return
    except OSError as exc:
        if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST) or not path.is_dir():
            raise
    if _exchange(tmp, path):  # tmp now holds the other writer's folder
        shutil.rmtree(tmp, ignore_errors=True)
        return
    aside = path.with_name(f"{TMP_PREFIX}{os.getpid()}-replaced-{path.name}")
    os.rename(path, aside)
    os.rename(tmp, path)
    shutil.rmtree(aside, ignore_errors=True)


_RENAME_EXCHANGE = 2  # <linux/fs.h>
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap two existing paths in one step (Linux ``renameat2``); False where unsupported."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):  # no libc, or a libc older than 2.28
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    return renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0


def _pid_alive(pid: int) -> bool:
    """Whether a process runs (a zombie, killed but not yet reaped, does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True
    return stat.rsplit(")", 1)[-1].split()[0] != "Z"


def stale_temps(root: Path | str) -> list[Path]:
    """Temporary files and folders under ``root`` (at any depth, not inside one another)
    left by a process that no longer runs, or by this one."""
    root = Path(root)
    out = []
    for folder, dirs, files in os.walk(root):
        for name in sorted(dirs + files):
            match = _TMP_RE.match(name)
            if match:
                pid = int(match.group(1))
                if pid == os.getpid() or not _pid_alive(pid):
                    out.append(Path(folder) / name)
        dirs[:] = sorted(d for d in dirs if not d.startswith(TMP_PREFIX))
    return sorted(out)


def remove_stale_temps(root: Path | str) -> list[Path]:
    """Remove the stale temporary files and folders under ``root``; returns them."""
    removed = stale_temps(root)
    for path in removed:
        if path.is_dir():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
    return removed
