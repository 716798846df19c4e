"""What a benchmark ran on: the CPU model, its vector extensions, the ISA caps in force and
the code path each stage took, printed at the top of every benchmark's output.

    from cpu_info import print_header          # bench/ is on sys.path when a script there runs
    print_header({"VGG16 fc6": "fp32, oneDNN conv brg_conv_fwd:avx2, fc6 product ATen/mkl"})

``onednn_conv_impl`` names the kernel oneDNN picks for a 3x3 convolution (read from its
verbose log), ``torch_paths`` ATen's CPU capability, oneDNN's version and the BLAS torch
calls, ``numpy_simd`` the SIMD extensions NumPy dispatches to. Nothing here imports torch
unless a function that needs it is called.
"""
from __future__ import annotations

import os
import platform
import re
import sys
import tempfile
from pathlib import Path

EXTENSIONS = ("avx2", "fma", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile")
CAPS = ("ONEDNN_MAX_CPU_ISA", "ATEN_CPU_CAPABILITY")


def _cpuinfo() -> str:
    try:
        return Path("/proc/cpuinfo").read_text()
    except OSError:
        return ""


def cpu_model() -> str:
    match = re.search(r"^model name\s*:\s*(.+)$", _cpuinfo(), re.M)
    return match.group(1).strip() if match else (platform.processor() or platform.machine())


def vector_extensions() -> dict[str, bool]:
    """Which of EXTENSIONS the CPU reports (/proc/cpuinfo flags; all False elsewhere)."""
    match = re.search(r"^flags\s*:\s*(.+)$", _cpuinfo(), re.M)
    flags = set(match.group(1).split()) if match else set()
    return {name: name in flags for name in EXTENSIONS}


def isa_caps() -> str:
    return " ".join(f"{name}={os.environ.get(name, 'unset')}" for name in CAPS)


def cpu_line() -> str:
    ext = ", ".join(f"{name} {'yes' if on else 'no'}" for name, on in vector_extensions().items())
    return f"CPU: {cpu_model()} ({os.cpu_count()} cores visible); {ext}; caps: {isa_caps()}"


def torch_paths() -> str:
    """ATen's CPU capability, oneDNN's availability and version, torch's BLAS."""
    import torch  # on demand: only benchmarks that use torch pay its import

    config = torch.__config__.show()
    blas = re.search(r"BLAS_INFO=(\w+)", config)
    onednn = re.search(r"oneDNN v([\d.]+)", config) or re.search(r"Intel\(R\) MKL-DNN v([\d.]+)", config)
    mkldnn = torch.backends.mkldnn.is_available()
    return (f"torch {torch.__version__}: ATen CPU capability {torch._C._get_cpu_capability()}; "
            f"oneDNN {'v' + onednn.group(1) if onednn else '?'} {'available' if mkldnn else 'not available'}; "
            f"BLAS {blas.group(1) if blas else '?'}; {torch.get_num_threads()} thread(s)")


def onednn_conv_impl(dtype: str = "fp32") -> str:
    """The oneDNN implementation of a small channels-last 3x3 convolution with a ReLU in
    ``dtype`` ('fp32' or 'bf16'), as oneDNN's verbose log names it (e.g. 'brg_conv_fwd:avx2'),
    through the fused operator the fc6 forward uses; why not, where it cannot run."""
    import torch  # on demand, as torch_paths

    if not torch.backends.mkldnn.is_available():
        return "no oneDNN"
    tdtype = torch.bfloat16 if dtype == "bf16" else torch.float32
    x = torch.randn(2, 64, 8, 8, dtype=tdtype).contiguous(memory_format=torch.channels_last)
    w = torch.randn(64, 64, 3, 3, dtype=tdtype).contiguous(memory_format=torch.channels_last)
    b = torch.zeros(64, dtype=tdtype)
    ops = torch.ops.mkldnn
    sys.stdout.flush()
    saved = os.dup(1)
    with tempfile.TemporaryFile(mode="w+b") as log:
        os.dup2(log.fileno(), 1)
        try:
            with torch.backends.mkldnn.verbose(torch.backends.mkldnn.VERBOSE_ON), torch.inference_mode():
                if dtype == "bf16":
                    w = ops._reorder_convolution_weight(w, [1, 1], [1, 1], [1, 1], 1, list(x.shape))
                ops._convolution_pointwise(x, w, b, [1, 1], [1, 1], [1, 1], 1, "relu", [None], "")
            error = None
        except RuntimeError as exc:
            error = str(exc).splitlines()[0]
        finally:
            os.dup2(saved, 1)
            os.close(saved)
        log.seek(0)
        text = log.read().decode(errors="replace")
    if error:
        return f"cannot run ({error})"
    impls = re.findall(r"onednn_verbose,(?:v?[\d.]+,)?(?:primitive,)?exec,cpu,convolution,([^,]+),", text)
    isa = re.search(r"onednn_verbose,(?:v?[\d.]+,)?info,cpu,isa:([^\n]+)", text)
    impl = impls[-1] if impls else "? (no verbose line)"
    return f"{impl} (oneDNN's ISA: {isa.group(1).strip()})" if isa else impl


def numpy_simd() -> str:
    """The SIMD extensions NumPy found and dispatches to (AVX2, AVX512F, ...)."""
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as features
    except ImportError:
        try:
            from numpy.core._multiarray_umath import __cpu_features__ as features
        except ImportError:
            return "?"
    wanted = ("AVX2", "FMA3", "AVX512F", "AVX512_SKX", "AVX512_SPR")
    return " ".join(name for name in wanted if features.get(name)) or "none of AVX2/AVX-512"


def print_header(paths: dict[str, str] | None = None) -> None:
    """Print the CPU line and one line per stage's code path (``paths``: stage -> path)."""
    print(cpu_line())
    for stage, path in (paths or {}).items():
        print(f"path: {stage}: {path}")
    sys.stdout.flush()


if __name__ == "__main__":
    print_header({"torch": torch_paths(), "oneDNN conv fp32": onednn_conv_impl("fp32"),
                  "oneDNN conv bf16": onednn_conv_impl("bf16"), "NumPy SIMD": numpy_simd()})
