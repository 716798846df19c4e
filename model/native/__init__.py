"""The fused recurrence compiled: ``model/native/recurrence.cpp`` with its AVX-512, AVX2 and AMX
tiers (``tiles_avx512.h``, ``tiles_avx2.h``, ``tiles_amx.h``; see README.md beside this file)
and the encoder input block, ``inputs.cpp``, as a torch C++ extension.

Built on first use with the machine's C++ compiler (torch.utils.cpp_extension, ninja) into
``$NICO_EXTENSIONS_DIR`` (default ``~/.cache/nico_emil_sim/extensions``), in a folder named
by the source, torch's version and this CPU's instruction-set flags (the code is compiled for
the CPU it runs on; checkouts with different sources never share a build). :func:`load`
returns the module, or None (with the reason in :func:`build_error`) where no compiler is
found or the build fails; ``model.fused`` then falls back to its Python loop.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import sys
import warnings
from pathlib import Path

import torch

_SOURCES = (Path(__file__).with_name("recurrence.cpp"), Path(__file__).with_name("inputs.cpp"))
_HEADERS = tuple(Path(__file__).with_name(name) for name in ("tiles_avx512.h", "tiles_avx2.h", "tiles_amx.h"))
_state: dict = {}


def _cpu_flags() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return os.uname().machine


def _build_dir() -> Path:
    root = Path(os.environ.get("NICO_EXTENSIONS_DIR",
                               Path.home() / ".cache" / "nico_emil_sim" / "extensions"))
    source = hashlib.sha1(b"".join(p.read_bytes() for p in (*_SOURCES, *_HEADERS))).hexdigest()
    key = f"{torch.__version__} {sys.version} {_cpu_flags()} {source}"
    return root / f"recurrence-{hashlib.sha1(key.encode()).hexdigest()[:12]}"


def load():
    """The compiled module (built once per source, torch, Python and CPU), or None."""
    if "module" in _state:
        return _state["module"]
    module = None
    try:
        from torch.utils import cpp_extension  # on demand: only a first use builds (it loads setuptools)

        bin_dir = str(Path(sys.executable).parent)  # a venv's ninja, where pip put one
        if bin_dir not in os.environ.get("PATH", "").split(os.pathsep):
            os.environ["PATH"] = bin_dir + os.pathsep + os.environ.get("PATH", "")
        if shutil.which("ninja") is None or shutil.which(os.environ.get("CXX", "c++")) is None:
            raise RuntimeError("no ninja or C++ compiler on PATH")
        build = _build_dir()
        build.mkdir(parents=True, exist_ok=True)
        flags = ["-O3", "-march=native", "-fopenmp-simd"]
        module = cpp_extension.load(name="nico_recurrence", sources=[str(p) for p in _SOURCES],
                                    extra_cflags=flags, build_directory=str(build), verbose=False)
    except Exception as exc:  # noqa: BLE001 - any build failure means: use the Python loop
        lines = str(exc).strip().splitlines()
        _state["error"] = f"{type(exc).__name__}: {lines[-1] if lines else ''}"
        warnings.warn(f"the compiled recurrence is not available ({_state['error']}); "
                      "training uses the slower Python loop", RuntimeWarning, stacklevel=2)
    _state["module"] = module
    return module


def build_error() -> str | None:
    """Why :func:`load` gave None (None if it has not failed)."""
    return _state.get("error")
