"""`python -m collect export --format hf`: the dataset loaded back (load_from_disk and the Parquet
shards) gives the same arrays as the corpus readers; bad input leaves nothing behind."""
from __future__ import annotations

import io
import json
import sys
from importlib.resources import files

import datasets
import numpy as np
import pytest
import soundfile as sf

from collect import layout
from collect.cli import main
from collect.export import hugging_face
from collect.packed import load_packed
from collect.sample import sample_manifest, synced_csv, wav_file
from collect.sample.boxes_file import read_boxes


@pytest.fixture(scope="module")
def exported(tiny_corpus, tmp_path_factory):
    out = tmp_path_factory.mktemp("hf") / "dataset"
    summary = hugging_face.export_hf(tiny_corpus, out, shard_bytes=1)  # one sample per shard
    assert summary.rows == 2 and summary.shards == 2
    return out


def assert_rows_match_corpus(ds, corpus) -> None:
    dirs = layout.list_sample_dirs(corpus)
    packed = load_packed(corpus)
    assert len(ds) == len(dirs) == len(packed.sample_id)
    rows = ds.with_format("numpy", dtype=None)  # keep the stored dtypes (datasets casts to float32 by default)
    for i, d in enumerate(dirs):
        row, m = rows[i], sample_manifest.read_manifest(d)
        data = synced_csv.read_synced_csv(d / layout.synced_csv_name("right"))
        assert row["sample_id"] == packed.sample_id[i] == f"{d.parent.name}/{d.name}"
        assert (row["action"], row["object_name"], row["label"]) == (m["action"], m["object_name"], m["label"])
        assert (row["object_shape"], row["object_color"]) == (packed.object_shape[i], packed.object_color[i])
        assert list(row["words"]) == m["words"] and list(row["phonemes"]) == m["phonemes"]
        assert np.array_equal(row["phoneme_ids"], packed.phonemes[i, :packed.phoneme_lengths[i]])
        assert json.loads(row["outcome"]) == m["outcome"] and list(row["phases"]) == m["phases"]
        assert row["success"] == m["outcome"]["success"] and json.loads(row["meta"])["seed"] == m["seed"]
        assert list(row["frame_isotime"]) == data.isotime
        for key, want in (("positions", data.positions), ("currents", data.currents), ("touch", data.touch_xyz),
                          ("touch_count", data.touch_count), ("boxes", read_boxes(d))):
            assert row[key].shape == want.shape and np.array_equal(row[key], want), key
        n = packed.lengths[i]
        for key in ("au", "sm", "vi"):
            assert row[key].dtype == np.float32 and np.array_equal(row[key], getattr(packed, key)[i, :n]), key
        wav = wav_file.find_wav(d)
        audio, rate = sf.read(io.BytesIO(row["audio"]["bytes"]), dtype="float32", always_2d=True)
        want_audio, want_rate = wav_file.read_wav(wav)
        assert rate == want_rate and np.array_equal(audio, want_audio)
        assert row["audio_start_isotime"] == wav_file.wav_start_isotime(wav)
        for cam in layout.EYES:
            assert row[f"{cam}_video"]["bytes"] == (d / layout.video_name(cam)).read_bytes()


def test_load_from_disk_gives_the_corpus_arrays(exported, tiny_corpus):
    ds = datasets.load_from_disk(str(exported))
    assert isinstance(ds.features["audio"], datasets.Audio) and ds.features["audio"].sampling_rate == 48000
    assert isinstance(ds.features["right_video"], datasets.Video)
    assert len(ds.cache_files) == 2
    assert_rows_match_corpus(ds, tiny_corpus)


def test_parquet_shards_give_the_same_dataset(exported, tiny_corpus, tmp_path):
    shards = sorted(str(p) for p in (exported / "data").glob("*.parquet"))
    assert [p.rsplit("/", 1)[1] for p in shards] == ["train-00000-of-00002.parquet", "train-00001-of-00002.parquet"]
    ds = datasets.load_dataset("parquet", data_files=shards, split="train", cache_dir=str(tmp_path))
    assert ds.features == datasets.load_from_disk(str(exported)).features
    assert_rows_match_corpus(ds, tiny_corpus)


def test_dataset_card(exported, tiny_corpus):
    card = (exported / "README.md").read_text("utf-8")
    assert card.startswith("---\n") and "path: data/train-*.parquet" in card
    licence = files("collect").joinpath("data", "WORDNET_LICENSE").read_text("utf-8")
    assert licence.strip() in card
    manifest = json.loads((tiny_corpus / "manifest.json").read_text())
    assert f"{manifest['n_samples']} samples" in card and manifest["vision_weights"] in card
    assert json.dumps(manifest["settings"], indent=1) in card
    assert all(f"`{c}`" in card for c in datasets.load_from_disk(str(exported)).column_names)


def test_cli_export_and_bad_input(tiny_corpus, tmp_path, capsys, cli_error, monkeypatch):
    out = tmp_path / "hf"
    assert main(["export", str(tiny_corpus), "--format", "hf", "--out", str(out), "--quiet"]) == 0
    assert "exported 2 samples" in capsys.readouterr().out
    assert len(datasets.load_from_disk(str(out))) == 2
    corpus = str(tiny_corpus)
    assert "not an empty folder" in cli_error(["export", corpus, "--out", str(out)])
    (tmp_path / "file").write_text("x")
    assert "not an empty folder" in cli_error(["export", corpus, "--out", str(tmp_path / "file")])
    assert "unknown --format 'csv'" in cli_error(["export", corpus, "--format", "csv", "--out", str(tmp_path / "a")])
    assert "does not exist" in cli_error(["export", str(tmp_path / "nope"), "--out", str(tmp_path / "b")])
    (tmp_path / "empty").mkdir()
    assert "holds no samples" in cli_error(["export", str(tmp_path / "empty"), "--out", str(tmp_path / "c")])
    assert "does not exist" in cli_error(["export", corpus, "--out", str(tmp_path / "no" / "d")])
    monkeypatch.setitem(sys.modules, "datasets", None)  # as if datasets were not installed
    assert "pip install -e '.[hf]'" in cli_error(["export", corpus, "--out", str(tmp_path / "e")])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "file", "hf"]


def test_a_failed_export_leaves_nothing(tiny_corpus, tmp_path, monkeypatch):
    real = hugging_face.sample_record
    calls = []

    def fail_second(*args):
        calls.append(1)
        if len(calls) == 2:
            raise OSError("disk full")
        return real(*args)

    monkeypatch.setattr(hugging_face, "sample_record", fail_second)
    (tmp_path / "out").mkdir()  # an empty --out is allowed, and stays as it was
    with pytest.raises(OSError, match="disk full"):
        hugging_face.export_hf(tiny_corpus, tmp_path / "out", shard_bytes=1)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"] and list((tmp_path / "out").iterdir()) == []
