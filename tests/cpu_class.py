"""Which class of CPU this is, for the byte-identity pins.

A recorded corpus is identical byte for byte only on CPUs that take the same vector code
paths: NumPy's SIMD dispatch (its float32 trigonometry and MFCC sums), oneDNN's
convolution kernels and the BLAS kernels differ in the last bits between an AVX-512 CPU
and an AVX2-only one (the packed streams then agree within 1e-4: tests/test_cross_isa.py).
So each class keeps its own pin, each written by the same code: ``avx512`` (the pins
without a suffix, recorded on an Intel Xeon with AVX-512 and AMX), ``avx512-noamx`` (an AMD
EPYC with AVX-512 and no AMX, 2026-12-24: its recordings, motors, audio and frames, equal the
AVX2 EPYC's (its OpenBLAS takes the Haswell kernels) and differ from the Xeon's in every motor
row; its VGG16 features, from oneDNN's AVX-512 convolutions, are its own) and ``avx2``
(an AMD EPYC with AVX2 and FMA only).
"""
from __future__ import annotations

import platform
from pathlib import Path

DATA = Path(__file__).with_name("data")


def cpu_class() -> str:
    """``avx512``, ``avx512-noamx``, ``avx2`` or the machine name where none applies (no pin then)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.machine()
    flags = next((line.split(":", 1)[1].split() for line in text.splitlines()
                  if line.startswith("flags")), [])
    if "avx512f" in flags:
        return "avx512" if "amx_tile" in flags else "avx512-noamx"
    return "avx2" if "avx2" in flags and "fma" in flags else platform.machine()


def pin(name: str, suffix: str) -> Path:
    """The pin ``name`` for this CPU class: ``data/<name><suffix>`` on AVX-512 CPUs,
    ``data/<name>.<class><suffix>`` elsewhere."""
    kind = cpu_class()
    return DATA / (f"{name}{suffix}" if kind == "avx512" else f"{name}.{kind}{suffix}")
