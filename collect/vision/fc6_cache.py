"""The corpus's fc6 cache: one sample's right-eye VGG16 fc6 features, float16, under
``<corpus>/.collect/fc6/<settings key>/<action>-<number>.npy`` (``layout.fc6_cache_path``),
written by a recording worker or by the vision step and read by the corpus PCA."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from collect import atomic
from collect.layout import fc6_cache_path
from collect.vision.views import VisionSettings, sample_fc6


def cache_fc6(corpus: Path | str, action: str, sample_number: int, folder: Path, model,
              vision: VisionSettings) -> Path:
    """Compute the fc6 features of the sample folder ``folder`` with ``model`` and store them
    in the corpus's cache; returns the cache file."""
    feats = sample_fc6(model, folder, vision)
    path = fc6_cache_path(corpus, vision, action, sample_number)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic.atomic_file(path) as tmp, open(tmp, "wb") as fh:
        np.save(fh, feats)
    return path
