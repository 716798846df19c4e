"""The corpus's vision step (a finishing step): the VGG16 fc6 features of every sample's
right eye (cached per sample and setting by the workers, or computed here from the sample
folder the same way, in parallel worker processes) feed one PCA to 19 dims over the whole
corpus; ``vi`` is written into each features.npz, each sample manifest refreshed, and the
PCA stored in ``vision_pca.npz``. Skipped when nothing it depends on changed
(``.collect/vision.json``)."""
from __future__ import annotations

import json
import warnings
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Callable

import numpy as np

from collect import atomic
from collect.errors import EmilFormatError
from collect.layout import (
    FEATURES_FILE,
    MANIFEST_FILE,
    VISION_PCA_FILE,
    VISION_STATE,
    fc6_cache_path,
    list_sample_dirs,
    state_path,
)
from collect.sample.features_file import read_features, write_features
from collect.sample.sample_manifest import refresh_manifest, sha256_file
from collect.vision.fc6_cache import cache_fc6
from collect.vision.vgg_features import FC6_DIM, VI_DIM, PCAAccumulator, load_fc6_model, save_pca
from collect.vision.views import VisionSettings
from collect.worker_life import die_with_parent


def write_vi(sample_dir: Path, vi: np.ndarray) -> None:
    """Add (or replace) `vi` in a sample's features.npz and refresh its manifest."""
    if not (sample_dir / FEATURES_FILE).is_file():
        raise EmilFormatError(f"{sample_dir}: no {FEATURES_FILE} to add 'vi' to")
    arrays = read_features(sample_dir)
    t = arrays["sm"].shape[0] if "sm" in arrays else None
    if t is not None and vi.shape[0] != t:
        raise EmilFormatError(f"{sample_dir}: video has {vi.shape[0]} frames but the streams "
                              f"have {t} rows")
    arrays["vi"] = vi
    write_features(sample_dir, arrays)
    refresh_manifest(sample_dir)


_FC6_WORKER: dict = {}


def _fc6_worker_init(load: Callable) -> None:
    _FC6_WORKER["model"] = load()


def _fc6_pool_init(load: Callable) -> None:
    die_with_parent()  # a killed driver leaves no fc6 worker behind
    _fc6_worker_init(load)


def _fc6_job(corpus: str, folder: str, vision: VisionSettings) -> str:
    d = Path(folder)
    return str(cache_fc6(corpus, d.parent.name, int(d.name), d, _FC6_WORKER["model"], vision))


def compute_missing_fc6(corpus: Path, dirs: list[Path], vision: VisionSettings, model_loader: Callable,
                        workers: int = 1, progress: Callable[[str], None] | None = None) -> None:
    """Cache the fc6 features of the samples that lack them, in ``workers`` spawned processes
    (each loads its model with ``model_loader``, a picklable callable)."""
    missing = [d for d in dirs if not fc6_cache_path(corpus, vision, d.parent.name, int(d.name)).is_file()]
    if not missing:
        return
    if progress:
        progress(f"vision: fc6 of {len(missing)} sample(s) not cached ({vision.key}, {workers} worker(s))")
    if workers <= 1 or len(missing) == 1:
        _fc6_worker_init(model_loader)
        for d in missing:
            _fc6_job(str(corpus), str(d), vision)
        return
    with ProcessPoolExecutor(min(workers, len(missing)), mp_context=get_context("spawn"),
                             initializer=_fc6_pool_init, initargs=(model_loader,)) as pool:
        for _ in pool.map(_fc6_job, [str(corpus)] * len(missing), [str(d) for d in missing],
                          [vision] * len(missing)):
            pass


def vision_step(corpus: Path | str, model_loader: Callable, vision: VisionSettings, workers: int = 1,
                progress: Callable[[str], None] | None = None, feed=None) -> None:
    """PCA of the corpus's fc6 features and `vi` in every sample (see the module docstring).
    ``feed`` (a ``vision_feed.FC6Feed`` of this run) holds the accumulation of the leading
    folders already; the rest are added here, in the same order."""
    corpus = Path(corpus)
    dirs = list_sample_dirs(corpus)
    compute_missing_fc6(corpus, dirs, vision, model_loader, workers, progress)
    start = feed.fed_prefix(dirs, vision) if feed is not None else 0
    acc = feed.accumulator if start else PCAAccumulator(FC6_DIM)
    paths = [fc6_cache_path(corpus, vision, d.parent.name, int(d.name)) for d in dirs]
    for path in paths[start:]:
        acc.update(np.load(path))
    pca = acc.fit(min(VI_DIM, acc.n))
    for d, path in zip(dirs, paths):
        vi = pca.transform(np.load(path))
        arrays = read_features(d)
        if "vi" in arrays and np.array_equal(arrays["vi"], vi.astype(np.float32)):
            continue
        write_vi(d, vi)
    save_pca(corpus / VISION_PCA_FILE, pca, vision.weights, vision.size)


def _vision_up_to_date(corpus: Path, state: dict) -> bool:
    path = state_path(corpus, VISION_STATE)
    if not path.is_file() or not (corpus / VISION_PCA_FILE).is_file():
        return False
    try:
        old = json.loads(path.read_text())
    except ValueError:
        return False
    return old == state


def _vision_state(dirs: list[Path], vision) -> dict:
    """What the vision step's result depends on: every sample's manifest (which lists its
    features.npz and videos) and the visual features' settings."""
    return {"samples": [f"{d.parent.name}/{d.name}:{sha256_file(d / MANIFEST_FILE)[:16]}" for d in dirs],
            **vision.as_dict()}


@dataclass(frozen=True)
class FC6Loader:
    """Loads the fc6 model of a corpus in a worker process (picklable; one torch thread, the
    same thread count as the recording workers: identical fc6 values)."""

    weights: str
    precision: str

    def __call__(self):

        import torch  # on demand: seconds to import, needed only where fc6 is computed

        torch.set_num_threads(1)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return load_fc6_model(self.weights, seed=0, precision=self.precision)[0]


def run_vision_step(corpus: Path, vision: VisionSettings, weights: str, precision: str, workers: int = 1,
                    progress: Callable[[str], None] | None = None, feed=None) -> None:
    """The vision step unless its result is up to date (``.collect/vision.json``); ``feed``:
    as in ``vision_step``."""
    dirs = list_sample_dirs(corpus)
    if _vision_up_to_date(corpus, _vision_state(dirs, vision)):
        return
    if progress:
        progress(f"vision: PCA of VGG16 fc6 ({vision.view} view, {vision.size} px, {vision.precision}) "
                 f"over {len(dirs)} samples")
    vision_step(corpus, FC6Loader(weights, precision), vision, workers=workers, progress=progress, feed=feed)
    atomic.write_text(state_path(corpus, VISION_STATE), json.dumps(_vision_state(dirs, vision)))
