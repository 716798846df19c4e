"""``python -m collect verify``: every rule of a corpus, the one verifier.

Each sample folder is checked by ``collect.sample.checks.verify_sample`` (EMIL's rules and ours),
then the corpus rules: the database rows and the sample folders match one to one; no
temporary files or folders of dead writers; samples with ``vi`` come with a vision_pca.npz
of the right shape; ``manifest.json`` exists (the run finished) and its checksums match the
sample manifests and the corpus files; the packed sets load (``packed.load_packed``) and
hold exactly the corpus's samples (the teacher set 12 pairs each). ``collect.sample.checks.RULES`` names them all.

A folder that is no corpus at all is bad input, not a failing corpus
(``corpus.check_corpus_dir`` raises PlanError: exit 2, not 1).
"""
from __future__ import annotations

from pathlib import Path

from collect import atomic
from collect.corpus.corpus_manifest import corpus_checksums, read_corpus_manifest
from collect.corpus.sample_db import read_samples
from collect.errors import EmilFormatError
from collect.language import TEACHER_VARIANTS_PER_SAMPLE
from collect.layout import DB_FILE, FEATURES_FILE, VISION_PCA_FILE, db_path, list_sample_dirs, packed_path
from collect.packed import CorpusError, load_packed
from collect.plan.corpus_plan import check_corpus_dir, read_settings
from collect.sample.checks import Failure, _Collector, verify_sample
from collect.sample.features_file import read_features
from collect.sample.sample_manifest import read_manifest
from collect.vision.vgg_features import FC6_DIM, VI_DIM, load_pca


def _check_db(out: _Collector, corpus: Path, dirs: list[Path]) -> None:
    rows = out.attempt(DB_FILE, lambda: read_samples(corpus))
    if not db_path(corpus).is_file():
        out.add("missing_file", DB_FILE)
        return
    if rows is None:
        return
    by_key = {(r.action, r.sample_number): r for r in rows}
    folders = {(d.parent.name, int(d.name)): d for d in dirs}
    for key in sorted(set(folders) - set(by_key)):
        out.add("db", f"sample folder {key[0]}/{key[1]} has no db row")
    for key in sorted(set(by_key) - set(folders)):
        out.add("db", f"db row {key[0]}/{key[1]} has no sample folder")
    for key in sorted(set(by_key) & set(folders)):
        try:
            manifest = read_manifest(folders[key])
        except EmilFormatError:
            continue
        if manifest.get("object_name") != by_key[key].object_name:
            out.add("db", f"{key[0]}/{key[1]}: db object {by_key[key].object_name!r}, "
                          f"manifest {manifest.get('object_name')!r}")


def _check_pca(out: _Collector, corpus: Path) -> None:
    pca_path = corpus / VISION_PCA_FILE
    if not pca_path.is_file():
        out.add("vision_pca", f"samples store 'vi' but {VISION_PCA_FILE} is missing")
        return
    stored = out.attempt(VISION_PCA_FILE, lambda: load_pca(pca_path))
    if stored is not None and stored.pca.components.shape != (VI_DIM, FC6_DIM):
        out.add("vision_pca", f"components have shape {stored.pca.components.shape}, "
                              f"expected {(VI_DIM, FC6_DIM)}")


def _check_corpus_manifest(out: _Collector, corpus: Path, manifest: dict | None) -> None:
    if manifest is None:
        out.add("corpus_manifest", "manifest.json is missing: the run did not finish (run the same command again)")
        return
    actual = corpus_checksums(corpus)
    listed = manifest.get("files", {})
    for rel in sorted(set(listed) | set(actual)):
        if rel not in actual:
            out.add("corpus_manifest", f"{rel} is listed but missing")
        elif rel not in listed:
            out.add("corpus_manifest", f"{rel} is not listed")
        elif listed[rel] != actual[rel]:
            out.add("corpus_manifest", f"{rel}: checksum differs from manifest.json")
    if manifest.get("missing_samples"):
        out.add("corpus_manifest", "planned samples failed and are missing: " + ", ".join(manifest["missing_samples"]))


def _check_packed(out: _Collector, corpus: Path, ids: list[str], teacher_pairs: int | None) -> None:
    for teacher in (False, True):
        if teacher and teacher_pairs is None:
            continue
        name = packed_path(corpus, teacher).relative_to(corpus).as_posix()
        try:
            packed = load_packed(corpus, teacher=teacher)
        except CorpusError as exc:
            out.add("packed", str(exc))
            continue
        per = teacher_pairs if teacher else 1
        got = sorted(str(s) for s in packed.sample_id)
        want = sorted(i for i in ids for _ in range(per))
        if got != want:
            missing = sorted(set(want) - set(got))[:3]
            extra = sorted(set(got) - set(want))[:3]
            out.add("packed", f"{name}: {len(got)} pairs, expected {len(want)} (missing {missing}, "
                              f"unexpected {extra})")


def verify_corpus(corpus: Path | str, decode_videos: bool = True) -> tuple[list[Failure], int]:
    """All failures of a corpus (every sample's, then the corpus rules) and its number of
    samples. PlanError for a folder that is no corpus (``corpus.check_corpus_dir``)."""
    corpus = check_corpus_dir(corpus)
    manifest = read_corpus_manifest(corpus)
    vocabulary = manifest.get("vocabulary") if manifest else None
    dirs = list_sample_dirs(corpus)
    failures: list[Failure] = []
    has_vi = False
    for d in dirs:
        failures.extend(verify_sample(d, decode_videos, vocabulary))
        if (d / FEATURES_FILE).is_file():
            try:
                has_vi = has_vi or "vi" in read_features(d)
            except EmilFormatError:
                pass  # already reported by verify_sample
    out = _Collector("")
    _check_db(out, corpus, dirs)
    for tmp in atomic.stale_temps(corpus):
        out.add("stale_tmp", str(tmp.relative_to(corpus)))
    if has_vi:
        _check_pca(out, corpus)
    _check_corpus_manifest(out, corpus, manifest)
    if manifest is not None and dirs:
        settings = read_settings(corpus) or manifest.get("settings", {})
        teacher_pairs = TEACHER_VARIANTS_PER_SAMPLE if settings.get("teacher_data", True) else None
        _check_packed(out, corpus, [f"{d.parent.name}/{d.name}" for d in dirs], teacher_pairs)
    return failures + out.failures, len(dirs)
