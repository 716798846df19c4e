"""A corpus as a Hugging Face ``datasets`` dataset (``python -m collect export --format hf``;
needs the ``hf`` extra), one row per sample (COLUMNS says what each column holds).

OUT holds the same rows twice, for the two ways of loading them:

    OUT/data-0000k-of-0000N.arrow, dataset_info.json, state.json   datasets.load_from_disk(OUT)
    OUT/data/train-0000k-of-0000N.parquet        load_dataset("parquet", data_files=...), the Hub
    OUT/README.md                                the dataset card (its YAML points at data/*.parquet)

Audio and videos are the files' own bytes: an ``Audio`` feature (the wav) and ``Video`` features
(the mp4v eye videos), stored with ``decode=False``. datasets 5 decodes both only through
torchcodec (and FFmpeg), which the project does not install: a row then gives
``{"bytes", "path"}``, read by soundfile (audio) or OpenCV (video); with torchcodec installed,
``ds.cast_column("audio", Audio())`` decodes. The export is written into a temporary folder next
to OUT and renamed when complete.
"""
from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from typing import Callable

import numpy as np

from collect import atomic, layout
from collect.corpus.corpus_manifest import read_corpus_manifest
from collect.corpus.info import corpus_info, format_info
from collect.corpus.packing import sample_rows
from collect.errors import EmilFormatError
from collect.extras import require
from collect.language import encode_phonemes
from collect.plan.corpus_plan import PlanError, read_settings
from collect.sample import features_file, motor_columns, sample_manifest, synced_csv, wav_file
from collect.sample.boxes_file import read_boxes

FORMATS = ("hf",)
SHARD_BYTES = 256 << 20  # about this many bytes of wav + video per shard
PARQUET_DIR = "data"
SPLIT = "train"
LICENSE_FILE = "WORDNET_LICENSE"
BOX_FIELDS = ("x0", "y0", "x1", "y1", "visible_pixels", "occluded", "truncated", "out_of_view")

COLUMNS: dict[str, str] = {
    "sample_id": "`<action>/<sample_number>`, as in the packed sets",
    "action": "push, pull, lift or scoot", "sample_number": "EMIL's sample number",
    "object_name": "catalog name", "object_shape": "object category (the label noun)",
    "object_color": "colour word", "trial": "trial of (object, action)", "seed": "the sample's seed",
    "label": "the caregiver's utterance", "words": "its words (action, then object words)",
    "phonemes": "ARPAbet + SIL + '.'", "phoneme_ids": "indices into the 44-symbol inventory",
    "success": "the action achieved", "outcome": "the episode's outcome (JSON)",
    "phases": "the action's phases", "meta": "the sample's whole manifest metadata (JSON)",
    "frame_isotime": "stamp of each right-eye frame (sample clock)",
    "positions": "[T, 10] motor positions, degrees (right_cam_synced_data.csv)",
    "currents": "[T, 10] motor currents (mA; hand board units for the SR-SEED56)",
    "touch": "[T, 3] fingertip sensor", "touch_count": "[T] touch readings so far",
    "boxes": "[T, 8] right-eye ground-truth box: " + ", ".join(BOX_FIELDS),
    "audio": "the stereo 48 kHz wav (Audio, decode=False)",
    "audio_start_isotime": "stamp of the wav's first sample (before frame 0)",
    "left_video": "left_cam_vision_full.mp4 (Video, decode=False)",
    "right_video": "right_cam_vision_full.mp4 (Video, decode=False)",
    "au": "[T, 13] MFCC (packed `au`)", "sm": "[T, 16] sensorimotor stream (packed `sm`)",
    "vi": "[T, 19] VGG16 fc6 -> PCA 19 (packed `vi`; only with visual features)",
}


class ExportError(ValueError):
    """Bad input for an export (the message is one line)."""


@dataclass(frozen=True)
class ExportSummary:
    out: Path
    rows: int
    shards: int
    bytes: int
    seconds: float

    def line(self) -> str:
        return (f"exported {self.rows} samples to {self.out} ({self.bytes / 1e6:.1f} MB, {self.shards} shard(s), "
                f"{self.seconds:.1f} s): datasets.load_from_disk({str(self.out)!r})")


def features(with_vi: bool):
    """The dataset's `datasets.Features` (COLUMNS, in that order)."""
    datasets = require("datasets", "datasets", "hf")
    from datasets import Array2D, Audio, List, Value, Video  # the hf extra, checked by require()

    text, i32 = Value("string"), Value("int32")
    spec = {
        "sample_id": text, "action": text, "sample_number": i32, "object_name": text, "object_shape": text,
        "object_color": text, "trial": i32, "seed": Value("int64"), "label": text, "words": List(text),
        "phonemes": List(text), "phoneme_ids": List(Value("int16")), "success": Value("bool"),
        "outcome": text, "phases": List(text), "meta": text, "frame_isotime": List(text),
        "positions": Array2D((None, len(motor_columns.MOTORS)), "float64"),
        "currents": Array2D((None, len(motor_columns.MOTORS)), "float64"), "touch": Array2D((None, 3), "float64"),
        "touch_count": List(Value("int64")), "boxes": Array2D((None, len(BOX_FIELDS)), "int32"),
        "audio": Audio(sampling_rate=wav_file.WAV_SAMPLE_RATE, decode=False), "audio_start_isotime": text,
        "left_video": Video(decode=False), "right_video": Video(decode=False),
        "au": Array2D((None, 13), "float32"), "sm": Array2D((None, 16), "float32"),
        "vi": Array2D((None, 19), "float32"),
    }
    if not with_vi:
        del spec["vi"]
    return datasets.Features(spec)


def _storage_features(feats):
    """`feats` with Audio as its plain storage struct (datasets 5 needs torchcodec to encode an
    Audio value, even bytes; the cast to Audio afterwards does not)."""
    from datasets import Audio, Features, Value  # the hf extra

    return Features({k: {"bytes": Value("binary"), "path": Value("string")} if isinstance(v, Audio) else v
                     for k, v in feats.items()})


def sample_record(sample_dir: Path, streams: dict) -> dict:
    """One row of the dataset from a sample folder and its `collect.corpus.packing.sample_rows` entry."""
    m = sample_manifest.read_manifest(sample_dir)
    right = synced_csv.read_synced_csv(sample_dir / layout.synced_csv_name("right"))
    wav = wav_file.find_wav(sample_dir)
    if wav_file.wav_info(wav).sample_rate != wav_file.WAV_SAMPLE_RATE:
        raise EmilFormatError(f"{wav}: sample rate is not {wav_file.WAV_SAMPLE_RATE} Hz")
    meta = {k: v for k, v in m.items() if k not in ("files", "format_version")}
    row = {
        "sample_id": streams["sample_id"], "action": m["action"], "sample_number": int(m["sample_number"]),
        "object_name": m["object_name"], "object_shape": streams["object_shape"],
        "object_color": streams["object_color"], "trial": int(m.get("trial") or 0),
        "seed": int(m.get("seed") or 0), "label": m["label"], "words": list(m["words"]),
        "phonemes": list(m["phonemes"]), "phoneme_ids": encode_phonemes(m["phonemes"]),
        "success": bool((m.get("outcome") or {}).get("success")), "outcome": json.dumps(m.get("outcome")),
        "phases": list(m.get("phases") or []), "meta": json.dumps(meta), "frame_isotime": right.isotime,
        "positions": right.positions, "currents": right.currents, "touch": right.touch_xyz,
        "touch_count": right.touch_count, "boxes": read_boxes(sample_dir).astype(np.int32),
        "audio": {"bytes": wav.read_bytes(), "path": wav.name}, "audio_start_isotime": wav_file.wav_start_isotime(wav),
    }
    for cam in layout.EYES:
        video = sample_dir / layout.video_name(cam)
        row[f"{cam}_video"] = {"bytes": video.read_bytes(), "path": video.name}
    row.update(streams["streams"])
    return row


def check_export(corpus: Path | str, out: Path | str, fmt: str = "hf") -> list[Path]:
    """Validate an export's input before any work; returns the sample folders."""
    corpus, out = Path(corpus), Path(out)
    if fmt not in FORMATS:
        raise ExportError(f"unknown --format {fmt!r}: allowed are {', '.join(FORMATS)}")
    if not corpus.is_dir():
        raise ExportError(f"corpus folder {corpus} does not exist")
    dirs = layout.list_sample_dirs(corpus)
    if not dirs:
        raise ExportError(f"{corpus} holds no samples (no <action>/<number>/ folders)")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ExportError(f"--out {out} exists and is not an empty folder: choose a new one")
    if not out.parent.is_dir():
        raise ExportError(f"--out {out}: its folder {out.parent} does not exist")
    if out.resolve() == corpus.resolve() or corpus.resolve() in out.resolve().parents:
        raise ExportError(f"--out {out} is inside the corpus {corpus}: choose a folder outside it")
    return dirs


def _stream_settings(corpus: Path, dirs: list[Path]) -> tuple[str, bool]:
    """(sensorimotor key of the packed sets, whether every sample has `vi`)."""
    settings = read_settings(corpus) or (read_corpus_manifest(corpus) or {}).get("settings") or {}
    with_vi = all("vi" in features_file.read_features(d) for d in dirs)
    return settings.get("packed_sm", "sm"), with_vi


def _write_shards(dirs: list[Path], feats, sm_key: str, folder: Path, shard_bytes: int,
                  progress: Callable[[str], None] | None) -> list[Path]:
    import datasets  # the hf extra

    folder.mkdir(parents=True)
    storage = _storage_features(feats)
    with_vi = "vi" in feats
    shards, batch, size = [], [], 0

    def flush() -> None:
        part = datasets.Dataset.from_dict({k: [r[k] for r in batch] for k in storage}, features=storage).cast(feats)
        path = folder / f"{SPLIT}-{len(shards):05d}.parquet"
        part.to_parquet(str(path))
        shards.append(path)
        batch.clear()

    for k, d in enumerate(dirs):
        streams = sample_rows([d], sm_key, with_vi)[0]
        streams["streams"] = {key: streams["streams"][key] for key in ("au", "sm", "vi") if key in feats}
        row = sample_record(d, streams)
        batch.append(row)
        size += len(row["audio"]["bytes"]) + sum(len(row[f"{c}_video"]["bytes"]) for c in layout.EYES)
        if progress:
            progress(f"{k + 1}/{len(dirs)} {row['sample_id']}")
        if size >= shard_bytes:
            flush()
            size = 0
    if batch:
        flush()
    named = [folder / f"{SPLIT}-{i:05d}-of-{len(shards):05d}.parquet" for i in range(len(shards))]
    for src, dst in zip(shards, named):
        os.rename(src, dst)
    return named


def dataset_card(corpus: Path, out_name: str, n_rows: int, with_vi: bool) -> str:
    """README.md of the export: loading, columns, the corpus's summary and settings, licences."""
    try:
        info = corpus_info(corpus)
        summary = format_info(info)
    except PlanError:  # sample folders without a corpus's db, settings or manifest
        info, summary = {}, f"{n_rows} sample folders; no corpus manifest, settings or {layout.DB_FILE}"
    wordnet = files("collect").joinpath("data", LICENSE_FILE).read_text("utf-8")
    columns = "\n".join(f"| `{k}` | {v} |" for k, v in COLUMNS.items() if with_vi or k != "vi")
    return f"""---
pretty_name: NICO-EMIL-sim corpus
license: other
license_name: mit-and-wordnet
configs:
- config_name: default
  data_files:
  - split: {SPLIT}
    path: {PARQUET_DIR}/{SPLIT}-*.parquet
---
# NICO-EMIL-sim corpus ({n_rows} samples)

An EMIL-like multimodal corpus recorded by the NICO-EMIL-sim simulation (`python -m collect run`)
and exported by `python -m collect export --format hf`: one row per sample. Audio and videos are the
corpus files' own bytes (`decode=False`; datasets decodes them only through torchcodec).

```python
import datasets, io, soundfile
ds = datasets.load_from_disk("{out_name}").with_format("numpy", dtype=None)  # dtype=None: keep float64
row = ds[0]; audio, rate = soundfile.read(io.BytesIO(row["audio"]["bytes"]))  # row["positions"]: [T, 10]
```

The Parquet shards alone: `datasets.load_dataset("parquet", data_files="{out_name}/{PARQUET_DIR}/*.parquet", split="{SPLIT}")`.

## Columns

| column | content |
|---|---|
{columns}

## The corpus (manifest summary)

```
{summary}
```

Settings:

```json
{json.dumps(info.get("settings"), indent=1)}
```

## Licences

The recordings are generated by NICO-EMIL-sim (MIT licence). The teacher-data synonyms in the
corpus vocabulary come from WordNet 3.0, under this licence:

```
{wordnet.rstrip()}
```
"""


def _folder_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def export_hf(corpus: Path | str, out: Path | str, shard_bytes: int = SHARD_BYTES,
              progress: Callable[[str], None] | None = None) -> ExportSummary:
    """Export a corpus into a new folder `out` (see the module docstring). Raises ExportError
    for bad input, MissingExtra without datasets."""
    t0 = time.perf_counter()
    corpus, out = Path(corpus), Path(out)
    dirs = check_export(corpus, out)
    datasets = require("datasets", "datasets", "hf")
    datasets.disable_progress_bars()
    cache = atomic.temp_path(out.with_name(f"{out.name}-cache"))  # datasets' own cache, removed after
    shutil.rmtree(cache, ignore_errors=True)
    try:
        with atomic.atomic_dir(out) as tmp:
            sm_key, with_vi = _stream_settings(corpus, dirs)
            feats = features(with_vi)
            shards = _write_shards(dirs, feats, sm_key, tmp / PARQUET_DIR, shard_bytes, progress)
            ds = datasets.Dataset.from_parquet([str(p) for p in shards], features=feats, cache_dir=str(cache))
            ds.save_to_disk(str(tmp), num_shards=len(shards))
            del ds
            (tmp / "README.md").write_text(dataset_card(corpus, out.name, len(dirs), with_vi), "utf-8")
    finally:
        shutil.rmtree(cache, ignore_errors=True)
    return ExportSummary(out, len(dirs), len(shards), _folder_bytes(out), time.perf_counter() - t0)
