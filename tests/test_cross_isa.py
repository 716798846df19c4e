"""The same corpus whatever the x86 CPU's instruction set: a small corpus's packed streams
``vi``, ``au`` and ``sm`` agree within ``TOLERANCE`` (max abs difference) between a run with
every kernel library free to pick its fastest kernels and one capped below this machine's
instruction set, so that the two take different kernel paths on any x86 machine:

- oneDNN (VGG16's convolutions): ``ONEDNN_MAX_CPU_ISA=SSE41``;
- ATen (the other tensor ops): ``ATEN_CPU_CAPABILITY=default``;
- MKL (the fc6 product): ``MKL_ENABLE_INSTRUCTIONS=SSE4_2``;
- NumPy (audio and sensorimotor preprocessing): every run-time dispatch target off;
- OpenCV (frame resizing, video): its dispatched features above SSE4.2 off.

The uncapped side is ``tiny_corpus`` (``conftest.TINY_CORPUS_ARGS``: fp32 VGG16 features, the
default precision). Both comparisons are heavy (capped, VGG16's fc6 product alone is over a
minute of CPU for the tiny corpus's 1200 frames): one re-derives the visual features of a copy
under the caps (``collect features``: fc6 from the recorded videos, the PCA, ``vi``, the packed
sets), the other records the whole corpus under the caps; each prints the measured
differences. The default run checks that the caps take effect.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from collect import layout

REPO = Path(__file__).resolve().parents[1]
TOLERANCE = 1e-4
STREAMS = ("vi", "au", "sm")


def capped_env() -> dict[str, str]:
    """This environment with every kernel library capped below AVX (see the module docstring)."""
    import cv2

    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__
    except ImportError:  # NumPy 1.x
        from numpy.core._multiarray_umath import __cpu_dispatch__
    # OpenCV's line: "SSE SSE2 SSE3 *SSE4.1 *SSE4.2 *AVX *FP16 *AVX2 *AVX512-SKX? ...": * dispatched, ? unavailable
    dispatched = [f.lstrip("*") for f in cv2.getCPUFeaturesLine().split() if f.startswith("*") and not f.endswith("?")]
    above_sse42 = dispatched[dispatched.index("SSE4.2") + 1:] if "SSE4.2" in dispatched else dispatched
    env = dict(os.environ)
    env.update(ONEDNN_MAX_CPU_ISA="SSE41", ATEN_CPU_CAPABILITY="default", MKL_ENABLE_INSTRUCTIONS="SSE4_2",
               NPY_DISABLE_CPU_FEATURES=" ".join(__cpu_dispatch__))
    if above_sse42:
        env["OPENCV_CPU_DISABLE"] = ",".join(above_sse42)
    return env


def test_the_caps_take_effect():
    """The capped environment does change the kernels: ATen and oneDNN report lower levels."""
    probe = ("import torch; x = torch.randn(1, 3, 16, 16).contiguous(memory_format=torch.channels_last); "
             "w = torch.randn(8, 3, 3, 3); torch.ops.mkldnn._convolution_pointwise(x, w, None, [0, 0], [1, 1], "
             "[1, 1], 1, 'none', [], ''); print(torch.backends.cpu.get_cpu_capability())")
    result = subprocess.run([sys.executable, "-c", probe], cwd=REPO, env={**capped_env(), "ONEDNN_VERBOSE": "1"},
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[-1] == "DEFAULT"
    kernels = [line.split(",")[6] for line in lines if line.startswith("onednn_verbose") and ",exec,cpu,convolution," in line]
    assert kernels and not any(isa in k for k in kernels for isa in ("avx", "amx")), kernels


def stream_differences(a: Path, b: Path) -> dict[str, float]:
    """Max abs difference of each packed stream of corpora ``a`` and ``b``, both packed sets
    ("original/vi", ..., "teacher/sm"); everything else of the packed sets must be equal."""
    out = {}
    for teacher, name in layout.PACKED_FILES.items():
        with np.load(a / layout.PACKED_DIR / name) as za, np.load(b / layout.PACKED_DIR / name) as zb:
            assert sorted(za.files) == sorted(zb.files), name
            for key in za.files:
                if key in STREAMS:
                    assert za[key].shape == zb[key].shape, f"{name}:{key}"
                    out[f"{name.removesuffix('.npz')}/{key}"] = float(np.abs(za[key] - zb[key]).max())
                else:
                    assert np.array_equal(za[key], zb[key]), f"{name}:{key}"
    return out


def _assert_within_tolerance(diffs: dict[str, float], what: str) -> None:
    print(f"\n{what}: max abs difference " + ", ".join(f"{k} {v:.3g}" for k, v in diffs.items()))
    assert max(diffs.values()) <= TOLERANCE, f"{what}: {diffs}"


@pytest.mark.heavy
def test_visual_features_agree_with_kernels_capped(tiny_corpus, tmp_path):
    """fc6, its PCA and ``vi`` of ``tiny_corpus`` computed again under the caps (the fc6
    cache and the vision step's state removed, so every frame goes through VGG16 again;
    about 2 minutes of CPU)."""
    corpus = tmp_path / "corpus"
    shutil.copytree(tiny_corpus, corpus)
    shutil.rmtree(layout.state_path(corpus, layout.FC6_DIR))
    layout.state_path(corpus, layout.VISION_STATE).unlink()
    result = subprocess.run([sys.executable, "-m", "collect", "features", str(corpus), "--vgg-weights", "random",
                             "--vgg-size", "32", "--vgg-precision", "fp32", "--workers", "1", "--quiet"],
                            cwd=REPO, env=capped_env(), capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    assert list(layout.state_path(corpus, layout.FC6_DIR).rglob("*.npy")), "no fc6 was computed"
    diffs = stream_differences(tiny_corpus, corpus)
    assert all(diffs[f"{s}/{k}"] == 0.0 for s in ("original", "teacher") for k in ("au", "sm"))  # not redone
    _assert_within_tolerance(diffs, "collect features, kernels capped vs not")


@pytest.mark.heavy
def test_a_corpus_recorded_with_kernels_capped_agrees(tiny_corpus, tmp_path):
    """The whole tiny corpus recorded under the caps (about 3 minutes of CPU)."""
    from conftest import TINY_CORPUS_ARGS

    corpus = tmp_path / "corpus"
    result = subprocess.run([sys.executable, "-m", "collect", "run", "--out", str(corpus), *TINY_CORPUS_ARGS],
                            cwd=REPO, env=capped_env(), capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stderr
    _assert_within_tolerance(stream_differences(tiny_corpus, corpus), "collect run, kernels capped vs not")
