"""The corpus PCA's covariance accumulated while samples record (``collect.plan.vision_feed``): in
folder order whatever the order samples finish in, and the vision step's result unchanged."""
from __future__ import annotations

import numpy as np

from collect.layout import VISION_PCA_FILE, fc6_cache_path, list_sample_dirs
from collect.plan.vision_feed import FC6Feed, folder_key
from collect.vision import vgg_features as vf
from collect.vision.views import VisionSettings

VISION = VisionSettings("random:seed=0", "full", 32, "fp32")
KEYS = [("push", 0), ("lift", 6), ("lift", 2), ("pull", 1), ("push", 4)]  # in plan order


def write_blocks(corpus, keys, seed: int = 0, rows: dict | None = None) -> dict:
    """Random fc6 cache files of the samples ``keys`` (``rows``: frames per key)."""
    rng = np.random.default_rng(seed)
    blocks = {}
    for action, number in keys:
        n = rows[(action, number)] if rows else int(rng.integers(3, 9))
        block = np.maximum(rng.standard_normal((n, vf.FC6_DIM)), 0).astype(np.float16)
        path = fc6_cache_path(corpus, VISION, action, number)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.save(path, block)
        blocks[folder_key(action, number)] = block
    return blocks


def in_folder_order(blocks: dict, keys) -> vf.PCAAccumulator:
    acc = vf.PCAAccumulator(vf.FC6_DIM)
    for key in sorted(folder_key(*k) for k in keys):
        acc.update(blocks[key])
    return acc


def same_state(a: vf.PCAAccumulator, b: vf.PCAAccumulator) -> bool:
    return (a.n == b.n and a._sum.tobytes() == b._sum.tobytes()
            and a._gram.tobytes(order="A") == b._gram.tobytes(order="A"))


def test_feed_adds_blocks_in_folder_order_whatever_order_they_finish_in(tmp_path):
    blocks = write_blocks(tmp_path, KEYS)
    feed = FC6Feed(tmp_path, VISION, KEYS)
    assert feed.order == [("lift", 2), ("lift", 6), ("pull", 1), ("push", 0), ("push", 4)]
    assert feed.offer("push", 0) == 0  # waits for the lift and pull folders before it
    assert feed.offer("lift", 6) == 0
    assert feed.offer("lift", 2) == 2
    assert feed.offer("pull", 1) == 2 and feed.offer("push", 4) == 1
    assert feed.fed == feed.order
    assert same_state(feed.accumulator, in_folder_order(blocks, KEYS))
    assert not same_state(feed.accumulator, in_folder_order(blocks, KEYS[:-1]))


def test_feed_stops_at_a_sample_without_cached_fc6_and_reports_its_prefix(tmp_path):
    write_blocks(tmp_path, [k for k in KEYS if k != ("pull", 1)])
    feed = FC6Feed(tmp_path, VISION, KEYS, ready=[("lift", 2)])
    for key in KEYS:
        feed.offer(*key)
    assert feed.fed == [("lift", 2), ("lift", 6)] and feed.stopped
    dirs = [tmp_path / a / str(n) for a, n in sorted(folder_key(*k) for k in KEYS)]
    assert feed.fed_prefix(dirs, VISION) == 2
    assert feed.fed_prefix(dirs[1:], VISION) == 0  # other folders than those fed
    assert feed.fed_prefix(dirs, VisionSettings("random:seed=0", "object", 32, "fp32")) == 0


def test_vision_step_from_a_feed_writes_the_same_corpus(tmp_path):
    """Two copies of a corpus: the vision step alone, and after a feed that got its samples
    out of order and one of them not at all; the PCA files and every vi are the same bytes."""
    import shutil

    from fakes import write_fake_sample

    from collect.plan.vision_step import vision_step
    from collect.sample.features_file import read_features

    plain, fed = tmp_path / "plain", tmp_path / "fed"
    rows = {key: 6 + i for i, key in enumerate(KEYS)}
    for key in KEYS:
        write_fake_sample(plain, key[1], key[0], "red car", n=rows[key], w=48, h=32, seed=rows[key])
    shutil.copytree(plain, fed)
    write_blocks(plain, KEYS, seed=5, rows=rows)
    write_blocks(fed, KEYS, seed=5, rows=rows)
    model = vf.build_fc6_model(seed=0)
    vision_step(plain, lambda: model, VISION)
    feed = FC6Feed(fed, VISION, KEYS)
    for key in reversed(KEYS[:-1]):  # ("push", 4) never offered: the vision step adds it
        feed.offer(*key)
    assert len(feed.fed) == 4
    vision_step(fed, lambda: model, VISION, feed=feed)
    assert (plain / VISION_PCA_FILE).read_bytes() == (fed / VISION_PCA_FILE).read_bytes()
    for a, b in zip(list_sample_dirs(plain), list_sample_dirs(fed)):
        assert read_features(a)["vi"].tobytes() == read_features(b)["vi"].tobytes()
