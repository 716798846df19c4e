"""The packed training sets of a corpus: ``packed/original.npz`` (one pair per sample) and
``packed/teacher.npz`` (12 pairs per sample: WordNet-synonym phrases with sigma 0.01
perception noise), in the format of ``collect.packed`` (its module docstring and the README describe it),
padded by ``packed.pack_rows``.

Streams: ``au`` = features.npz ``mfcc``, ``sm`` = the chosen sensorimotor key (``sm`` by
default, or one of its smoothed versions), ``vi`` = ``vi`` when the corpus has visual
features. Pair j of a sample's teacher data is phrase j of
``language.teacher_variants(words, 12, seed=derive_seed(corpus_seed, 'teacher-words', id))``
with perception j of ``preprocess.teacher_streams(streams, 12, derive_seed(corpus_seed,
'teacher-noise', id))``; pair 0 is the original. Rows follow the sample folders' order
(action, then number), so the sets do not depend on how the corpus was collected.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from collect import layout
from collect.errors import EmilFormatError
from collect.language import TEACHER_VARIANTS_PER_SAMPLE, teacher_variants
from collect.layout import packed_path
from collect.packed import pack_rows, write_packed
from collect.sample import features_file, sample_manifest
from collect.sample.preprocess import derive_seed, teacher_streams


def sample_rows(sample_dirs: Sequence[Path], sm_key: str, with_vi: bool) -> list[dict]:
    """Per sample folder: its streams (au, sm = `sm_key`, vi), words, length, id and annotations,
    as the packed sets hold them (unpadded)."""
    rows = []
    for d in sample_dirs:
        manifest = sample_manifest.read_manifest(d)
        feats = features_file.read_features(d)
        if with_vi and "vi" not in feats:
            raise EmilFormatError(f"{d}: features.npz has no 'vi' (run the corpus's vision step)")
        streams = {"au": feats["mfcc"], "sm": feats[sm_key]}
        if with_vi:
            streams["vi"] = feats["vi"]
        obj = manifest.get("object", {})
        rows.append(dict(
            streams=streams, words=list(manifest["words"]), length=int(feats["mfcc"].shape[0]),
            sample_id=f"{manifest['action']}/{manifest['sample_number']}", action=manifest["action"],
            object_name=manifest["object_name"], object_shape=obj.get("category", ""),
            object_color=obj.get("color_word", ""), object_mass=float(obj.get("mass", np.nan)),
            object_softness=float(obj.get("softness", np.nan)),
            scene_variant=str((manifest.get("variation") or {}).get("scene_variant", ""))))
    return rows


def _teacher_rows(rows: list[dict], corpus_seed: int, n_pairs: int) -> list[dict]:
    out = []
    for row in rows:
        sid = row["sample_id"]
        phrases = teacher_variants(row["words"], n_pairs, seed=derive_seed(corpus_seed, "teacher-words", sid))
        percepts = teacher_streams(row["streams"], n_pairs, seed=derive_seed(corpus_seed, "teacher-noise", sid))
        for words, streams in zip(phrases, percepts):
            out.append(dict(row, words=list(words), streams=streams))
    return out


def pack_corpus(corpus: Path | str, corpus_seed: int, vocabulary: Sequence[str], sm_key: str = "sm",
                with_vi: bool = True, teacher: bool = True, n_pairs: int = TEACHER_VARIANTS_PER_SAMPLE) -> dict[str, Path]:
    """Write packed/original.npz (and packed/teacher.npz) from every complete sample."""
    corpus = Path(corpus)
    dirs = layout.list_sample_dirs(corpus)
    if not dirs:
        raise EmilFormatError(f"{corpus}: no complete samples to pack")
    rows = sample_rows(dirs, sm_key, with_vi)
    out = {"original": write_packed(packed_path(corpus, False), pack_rows(rows, vocabulary))}
    teacher_file = packed_path(corpus, True)
    if teacher:
        out["teacher"] = write_packed(teacher_file, pack_rows(_teacher_rows(rows, corpus_seed, n_pairs),
                                                              vocabulary))
    else:
        teacher_file.unlink(missing_ok=True)
    return out
