"""``python -m collect verify``: ``collect.verify``'s per-sample and corpus rules, plus the
rules of a corpus written by ``collect run``:

- corpus_manifest: ``manifest.json`` exists (the run finished) and its checksums match the
  sample manifests and the corpus files;
- packed: the packed sets load (``collect.packed.load_packed``) and hold exactly the
  corpus's samples (the teacher set 12 pairs each);
- boxes: ``right_cam_boxes.csv`` has one row per right-camera frame.
"""
from __future__ import annotations

from pathlib import Path

from collect import emil_files as ef
from collect.verify import Failure, verify_corpus

CORPUS_RULES = {
    "corpus_manifest": "manifest.json exists and its checksums match",
    "packed": "the packed sets load and hold exactly the corpus's samples",
    "boxes": "right_cam_boxes.csv has one row per right-camera frame",
}


def _check_packed(corpus: Path, ids: list[str], teacher_pairs: int | None) -> list[Failure]:
    from collect.packed import CorpusError, load_packed, packed_path

    out = []
    for teacher in (False, True):
        if teacher and teacher_pairs is None:
            continue
        name = packed_path(corpus, teacher).relative_to(corpus).as_posix()
        try:
            packed = load_packed(corpus, teacher=teacher)
        except CorpusError as exc:
            out.append(Failure("", "packed", str(exc)))
            continue
        per = teacher_pairs if teacher else 1
        got = sorted(str(s) for s in packed.sample_id)
        want = sorted(i for i in ids for _ in range(per))
        if got != want:
            missing = sorted(set(want) - set(got))[:3]
            extra = sorted(set(got) - set(want))[:3]
            out.append(Failure("", "packed", f"{name}: {len(got)} pairs, expected {len(want)} "
                                             f"(missing {missing}, unexpected {extra})"))
    return out


def verify_corpus_dir(corpus: Path | str, decode_videos: bool = True) -> tuple[list[Failure], int]:
    """All failures of a corpus and its number of samples."""
    from collect.corpus import TEACHER_PAIRS, read_settings
    from collect.finalize import corpus_checksums, read_corpus_manifest
    from collect.sample_writer import BOXES_FILE

    corpus = Path(corpus)
    manifest = read_corpus_manifest(corpus)
    vocabulary = manifest.get("vocabulary") if manifest else None
    failures = verify_corpus(corpus, decode_videos=decode_videos, vocabulary=vocabulary)
    dirs = ef.list_sample_dirs(corpus)
    ids = [f"{d.parent.name}/{d.name}" for d in dirs]
    for d, sid in zip(dirs, ids):
        boxes = d / BOXES_FILE
        if not boxes.is_file():
            failures.append(Failure(sid, "boxes", f"{BOXES_FILE} is missing"))
            continue
        n_boxes = len(boxes.read_text("utf-8").splitlines()) - 1
        try:
            n_rows = ef.read_synced_csv(d / ef.synced_csv_name("right")).n_rows
        except ef.EmilFormatError:
            continue  # reported by verify_sample
        if n_boxes != n_rows:
            failures.append(Failure(sid, "boxes", f"{n_boxes} box rows, {n_rows} right-camera rows"))
    if manifest is None:
        failures.append(Failure("", "corpus_manifest", "manifest.json is missing: the run did not finish "
                                                       "(run the same command again)"))
    else:
        actual = corpus_checksums(corpus)
        listed = manifest.get("files", {})
        for rel in sorted(set(listed) | set(actual)):
            if rel not in actual:
                failures.append(Failure("", "corpus_manifest", f"{rel} is listed but missing"))
            elif rel not in listed:
                failures.append(Failure("", "corpus_manifest", f"{rel} is not listed"))
            elif listed[rel] != actual[rel]:
                failures.append(Failure("", "corpus_manifest", f"{rel}: checksum differs from manifest.json"))
        if manifest.get("missing_samples"):
            failures.append(Failure("", "corpus_manifest", "planned samples failed and are missing: "
                                    + ", ".join(manifest["missing_samples"])))
        settings = read_settings(corpus) or manifest.get("settings", {})
        teacher_pairs = TEACHER_PAIRS if settings.get("teacher_data", True) else None
        if dirs:
            failures.extend(_check_packed(corpus, ids, teacher_pairs))
    return failures, len(dirs)
