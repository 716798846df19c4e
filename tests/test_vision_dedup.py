"""fc6 computed once per run of identical crops equals the per-frame fc6 bit for bit."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from collect.layout import sample_dir
from collect.vision import vgg_features as vf
from collect.vision.views import VisionSettings, dedupe_share, deduplicated_fc6, sample_fc6, view_batches

SIZE = 32  # the tiny corpus's VGG input size
BATCH = 32


@pytest.fixture(scope="module")
def fp32_model():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return vf.load_fc6_model("random", seed=0, precision="fp32")[0]


def _batched(crops: np.ndarray) -> list[np.ndarray]:
    return [crops[i:i + BATCH] for i in range(0, len(crops), BATCH)]


def _per_frame(model, batches: list[np.ndarray]) -> np.ndarray:
    return np.concatenate([vf.fc6_features(model, b, SIZE, BATCH) for b in batches])


def _still_then_moving(tiny_corpus, n_moving: int) -> np.ndarray:
    """The push sample's object crops with a still object first (its first crop held for 45
    frames, as before the hand arrives), a crop held across a batch boundary, then the
    recorded, moving frames."""
    crops = np.concatenate(list(view_batches(sample_dir(tiny_corpus, "push", 20), "object", SIZE, BATCH)))
    moving = crops[:n_moving]
    held = np.repeat(moving[10:11], 9, axis=0)
    return np.concatenate([np.repeat(moving[:1], 45, axis=0), moving[:10], held, moving[10:]])


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_deduplicated_fc6_equals_the_per_frame_fc6_bit_for_bit(tiny_corpus, fp32_model, precision):
    if precision == "bf16" and not vf.cpu_supports_bf16():
        pytest.skip("oneDNN's bf16 convolutions need AVX512-BF16 or AMX (or AVX-NE-CONVERT)")
    model = fp32_model if precision == "fp32" else vf.with_precision(vf.build_fc6_model(seed=0), "bf16")
    crops = _still_then_moving(tiny_corpus, 60 if precision == "fp32" else 20)
    assert len(crops) % BATCH  # a short last batch too
    batches = _batched(crops)
    want = _per_frame(model, batches)
    got = deduplicated_fc6(model, iter(batches), SIZE, BATCH)
    assert got.dtype == np.float32 and got.shape == want.shape
    assert got.view(np.uint32).tobytes() == want.view(np.uint32).tobytes()


def test_a_recorded_sample_gives_the_same_cached_fc6(tiny_corpus, fp32_model):
    folder = sample_dir(tiny_corpus, "push", 20)
    vision = VisionSettings("random:seed=0", "object", SIZE, "fp32")
    deduped = sample_fc6(fp32_model, folder, vision)
    assert deduped.view(np.uint16).tobytes() == sample_fc6(fp32_model, folder, vision, dedupe=False).view(np.uint16).tobytes()
    frames, computed = dedupe_share(folder, vision)
    assert frames == len(deduped) and computed <= frames + BATCH - 1


def test_runs_of_identical_crops_are_computed_once(tiny_corpus, monkeypatch):
    from collect.vision import views

    crops = _still_then_moving(tiny_corpus, 60)
    calls = []

    def counting(model, frames, size, batch_size):  # stands in for VGG: row k of a call is k
        assert batch_size == BATCH
        calls.append(len(frames))
        return np.repeat(np.arange(len(frames), dtype=np.float32)[:, None], vf.FC6_DIM, axis=1)

    monkeypatch.setattr(views, "fc6_features", counting)
    got = deduplicated_fc6(None, iter(_batched(crops)), SIZE, BATCH)
    full = len(crops) - len(crops) % BATCH
    assert calls[-1] == len(crops) % BATCH  # the short last batch, whole and at its own size
    assert all(n % BATCH == 0 for n in calls[:-1])  # the others in whole batches of BATCH
    runs = 1 + sum(not np.array_equal(crops[i], crops[i - 1]) for i in range(1, full))
    assert runs <= full - 44 - 8  # the held crops (45 and 9) are one run each
    assert sum(calls[:-1]) == BATCH * -(-runs // BATCH)  # each run computed once, padded to a batch
    assert (got[1:45] == got[0]).all() and len(got) == len(crops)
