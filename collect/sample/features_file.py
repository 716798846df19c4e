"""A sample's ``features.npz``: the preprocessed streams, one row per right-camera frame
(key -> dimension in FEATURE_DIMS; ``vi`` is added by the corpus's vision step), written
as a deterministic npz (`write_npz`: the bytes depend only on the arrays)."""
from __future__ import annotations

import io
import zipfile
from pathlib import Path
from typing import Mapping

import numpy as np

from collect import atomic
from collect.errors import EmilFormatError
from collect.layout import FEATURES_FILE

# features.npz: key -> feature dimension; all share the row count T (right-camera rows).
FEATURE_DIMS: dict[str, int] = {
    "mfcc": 13, "sm": 16, "sm_smooth3": 16, "sm_smooth5": 16, "sm_smooth7": 16,
    "sm_smooth9": 16, "vi": 19,
}
REQUIRED_FEATURE_KEYS: tuple[str, ...] = (
    "mfcc", "sm", "sm_smooth3", "sm_smooth5", "sm_smooth7", "sm_smooth9",
)
OPTIONAL_FEATURE_KEYS: tuple[str, ...] = ("vi",)  # added after the corpus-level PCA


def write_npz(path: Path | str, arrays: Mapping[str, np.ndarray]) -> Path:
    """An uncompressed .npz (np.load reads it) whose bytes depend only on the arrays
    (fixed zip timestamps, sorted keys), written atomically."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as zf:
        for key in sorted(arrays):
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            with zf.open(info, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asarray(arrays[key]),
                                          allow_pickle=False)
    return atomic.write_bytes(path, buf.getvalue())


def check_features(arrays: Mapping[str, np.ndarray]) -> int:
    """Validate a features mapping (known keys, [T, dim] float, finite, one T); returns T."""
    unknown = sorted(set(arrays) - set(FEATURE_DIMS))
    missing = [k for k in REQUIRED_FEATURE_KEYS if k not in arrays]
    if unknown or missing:
        raise ValueError(f"features keys: unknown {unknown}, missing {missing}; allowed are "
                         f"{', '.join(FEATURE_DIMS)}")
    lengths = set()
    for key, arr in arrays.items():
        arr = np.asarray(arr)
        if arr.ndim != 2 or arr.shape[1] != FEATURE_DIMS[key] or arr.dtype.kind != "f":
            raise ValueError(f"feature {key!r} must be float [T, {FEATURE_DIMS[key]}], "
                             f"got {arr.dtype} {arr.shape}")
        if not np.isfinite(arr).all():
            raise ValueError(f"feature {key!r} contains NaN or infinite values")
        lengths.add(arr.shape[0])
    if len(lengths) != 1:
        raise ValueError(f"features have different row counts {sorted(lengths)}")
    return lengths.pop()


def write_features(sample_dir: Path | str, arrays: Mapping[str, np.ndarray]) -> Path:
    """Write `features.npz` (float32, keys of FEATURE_DIMS) after checking it."""
    check_features(arrays)
    return write_npz(Path(sample_dir) / FEATURES_FILE,
                     {k: np.asarray(v, dtype=np.float32) for k, v in arrays.items()})


def read_features(sample_dir: Path | str) -> dict[str, np.ndarray]:
    path = Path(sample_dir) / FEATURES_FILE
    try:
        with np.load(path, allow_pickle=False) as npz:
            return {k: npz[k] for k in npz.files}
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise EmilFormatError(f"cannot read {path}: {exc}") from None
