"""The import of a real recorder folder into a project corpus (``python -m collect
import-emil SRC --out CORPUS``).

``plan_import`` makes every check of bad input before anything is written (``PlanError``,
one line: exit 2). ``import_emil`` then writes, per db row in folder order, one sample
folder ``CORPUS/<action>/<sample_number>/`` (numbers and actions as in SRC) inside
``atomic.atomic_dir``, checks it with the project's sample rules
(``collect.sample.checks.verify_sample``: EMIL's rules and the project's) and EMIL's touch
rule (``rules``), and keeps it only when all pass; a failing sample is reported (each rule
and detail) and left out. Then the project's finishing steps
(``collect.plan.finishing.finish_corpus``): database, VGG16 fc6 + corpus PCA of the right
eye's ``table`` (or ``full``) view, packed sets (labels and phonemes from the db's object
name and action through ``collect.language``), the corpus manifest.

A sample folder holds the rewritten synced CSVs and their recomputed ``_norm`` twins, the
wav (copied; re-encoded to 16-bit when it is another PCM/float encoding), the four eye
videos (``frames``), ``features.npz`` (``preprocess.sample_features``), a
``right_cam_boxes.csv`` of unknown boxes (-1 corners: real data have no ground-truth boxes;
the project's verifier and exports want the file), ``meta.json`` and ``manifest.json`` with a ``source`` record: the SRC folder,
the db's object name and every source file's sha256.

Resuming: a sample folder appears complete or not at all, and the finishing steps are
redone on every run; the same command after a kill finishes the corpus.
"""
from __future__ import annotations

import fcntl
import json
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

from collect import atomic
from collect.emil_import.frames import write_eye_videos
from collect.emil_import.rules import touch_failures
from collect.emil_import.source import EmilSource, SourceSample, read_recorder_csv, read_source
from collect.errors import EmilFormatError
from collect.language import ACTIONS, VocabularyError, check_catalog, label_text, label_words, phonemes
from collect.layout import (
    BOXES_FILE,
    CORPUS_MANIFEST,
    EYES,
    META_FILE,
    PNG_FOLDERS,
    RUN_LOCK,
    SETTINGS_FILE,
    list_sample_dirs,
    sample_dir,
    state_path,
)
from collect.plan.corpus_plan import DEFAULT_WORKERS, CorpusPlan, PlanError, check_vgg_weights, read_settings
from collect.plan.finishing import finish_corpus
from collect.provenance import code_fingerprint, software_version
from collect.sample.boxes_file import BOX_COLUMNS
from collect.sample.checks import Failure, verify_sample
from collect.sample.features_file import write_features
from collect.sample.preprocess import sample_features
from collect.sample.sample_manifest import read_manifest, sha256_file, write_manifest
from collect.sample.sim_clock import FPS
from collect.sample.synced_csv import write_camera_csvs
from collect.sample.wav_file import WAV_CHANNELS, WAV_SAMPLE_RATE, audio_offset_s, read_wav, wav_info, write_wav
from collect.sample.writer import object_properties
from collect.vision.vgg_features import PRECISIONS, VisionWeightsError, resolve_vgg_precision, resolve_weights
from nico_sim.objects import object_names

IMPORT_VIEWS = ("table", "full")  # the `object` view needs ground-truth boxes, which real data lack
DEFAULT_IMPORT_VIEW = "table"
SOURCE_KIND = "NICO multimodal recorder (EMIL)"
RENDERER = "emil-recorder"  # the settings' `renderer` of an imported corpus


@dataclass(frozen=True)
class ImportPlan:
    """A checked import: the source folder read, the corpus settings to finish it with."""

    source: EmilSource
    corpus: CorpusPlan

    @property
    def out(self) -> Path:
        return self.corpus.out


@dataclass
class ImportSummary:
    """What an import did."""

    rows: int
    already_present: int = 0
    imported: int = 0
    skipped: list[Failure] = field(default_factory=list)  # every failure of every skipped sample
    corpus_samples: int = 0

    @property
    def skipped_samples(self) -> list[str]:
        return sorted({f.sample for f in self.skipped})

    def lines(self) -> list[str]:
        out = [f"samples: {self.rows} in the db, {self.already_present} already imported, {self.imported} "
               f"imported now, {len(self.skipped_samples)} skipped; corpus holds {self.corpus_samples}"]
        out.extend(f"  SKIPPED {f}" for f in self.skipped)
        if not self.corpus_samples:
            out.append("no sample passed the rules: the corpus has nothing to train on")
        return out


def _source_record(settings: dict | None) -> str | None:
    return (settings or {}).get("emil_source")


def _check_out(out: Path, root: Path) -> None:
    """--out must be new, empty, or an earlier import of the same SRC."""
    if out.exists() and not out.is_dir():
        raise PlanError(f"--out {out}: exists and is not a folder")
    if out.resolve() == root.resolve():
        raise PlanError(f"--out {out}: is SRC itself; choose a new or empty folder")
    if out.is_dir() and any(out.iterdir()):
        earlier = _source_record(read_settings(out))
        if earlier != str(root.resolve()):
            what = f"an import of {earlier}" if earlier else "no earlier import-emil corpus"
            raise PlanError(f"--out {out}: holds files but is not an import of {root} ({what}); "
                            "choose a new or empty folder, or the SRC it was imported from")


def plan_import(src: Path | str, out: Path | str, vgg_weights: str = "auto", vgg_size: int = CorpusPlan.vgg_size,
                vgg_view: str = DEFAULT_IMPORT_VIEW, vgg_precision: str = CorpusPlan.vgg_precision,
                workers: int | None = None) -> ImportPlan:
    """Check every input and read SRC; PlanError on the first bad value. Nothing is written
    (except, for --vgg-weights imagenet, the downloaded weights in the torch hub cache)."""
    source = read_source(src)
    out = Path(out)
    _check_out(out, source.root)
    if vgg_view not in IMPORT_VIEWS:
        raise PlanError(f"--vgg-view {vgg_view!r}: allowed are {', '.join(IMPORT_VIEWS)} for real data "
                        "(the object view follows ground-truth boxes, which the recorder does not have)")
    if vgg_size < 32:
        raise PlanError(f"--vgg-size {vgg_size}: must be an integer >= 32 (VGG16's five poolings)")
    try:
        precision = resolve_vgg_precision(vgg_precision)
    except VisionWeightsError:
        raise PlanError(f"--vgg-precision {vgg_precision!r}: allowed are auto, {', '.join(PRECISIONS)}") from None
    n_workers = DEFAULT_WORKERS if workers is None else int(workers)
    if n_workers < 1:
        raise PlanError(f"--workers {workers}: must be an integer >= 1")
    check_vgg_weights(vgg_weights)
    objects = tuple(sorted({s.object_name for s in source.samples}))
    actions = tuple(a for a in ACTIONS if any(s.action == a for s in source.samples))
    try:
        vocab = check_catalog(objects, actions)
    except (VocabularyError, ValueError) as exc:
        raise PlanError(str(exc).splitlines()[0]) from None
    corpus = CorpusPlan(out=out, objects=objects, actions=actions, trials=max(s.trial for s in source.samples),
                        workers=n_workers, width=0, height=0, renderer=RENDERER, teacher_camera=False,
                        vgg_weights=resolve_weights(vgg_weights), vgg_size=int(vgg_size), vgg_view=vgg_view,
                        vgg_precision=precision, vocabulary=tuple(vocab))
    return ImportPlan(source, corpus)


# --------------------------------------------------------------------------------------
# One sample
# --------------------------------------------------------------------------------------

class _Skip(Exception):
    def __init__(self, failures: list[Failure]):
        super().__init__(failures)
        self.failures = failures


def _missing(s: SourceSample) -> list[Failure]:
    if not s.folder.is_dir():
        return [Failure(s.sample_id, "missing_file", f"the db lists it but SRC has no folder {s.sample_id}/")]
    out = [Failure(s.sample_id, "missing_file", f"{s.sample_id}/{p}") for p in
           (f"{c}_cam_synced_data.csv" for c in EYES if c not in s.csvs)]
    if len(s.wavs) != 1:
        out.append(Failure(s.sample_id, "missing_file", f"expected exactly one <isotime>.wav, found {len(s.wavs)}"))
    return out


def _copy_wav(src: Path, tmp: Path) -> None:
    """The wav under its own name; a stereo 48 kHz wav in another encoding as 16-bit PCM."""
    stamp = src.stem
    info = wav_info(src)
    if (info.channels, info.sample_rate) == (WAV_CHANNELS, WAV_SAMPLE_RATE) and info.subtype != "PCM_16":
        write_wav(tmp, read_wav(src)[0], stamp)
    else:
        shutil.copyfile(src, tmp / src.name)  # another rate or channel count: the wav_format rule reports it


def _placeholder_boxes(n: int) -> bytes:
    """Every frame's box unknown: the no-box corners (-1, -1, -1, -1), no pixels, no flags."""
    rows = [",".join(BOX_COLUMNS)] + [f"{k},-1,-1,-1,-1,0,0,0,0" for k in range(n)]
    return ("\n".join(rows) + "\n").encode("utf-8")


def _object_record(name: str) -> dict:
    return object_properties(name) if name in object_names() else {"name": name}


def _source_files(s: SourceSample) -> dict[str, str]:
    used = [*s.csvs.values(), *s.wavs, *s.videos.values(), *(p for frames in s.pngs.values() for p in frames)]
    return {p.relative_to(s.folder).as_posix(): sha256_file(p) for p in sorted(set(used))}


def _meta(s: SourceSample, tmp: Path, rows: int, videos: dict, root: Path) -> dict:
    words = label_words(s.action, s.object_name)
    return {
        "sample_number": s.sample_number, "action": s.action, "object_name": s.object_name, "trial": s.trial,
        "seed": None, "corpus_seed": None, "label": label_text(words), "words": words, "phonemes": phonemes(words),
        "object": _object_record(s.object_name), "outcome": None, "placement": None, "phases": [],
        "n_frames": rows, "duration_s": rows / FPS, "audio_lead_s": audio_offset_s(tmp),
        "renderer": RENDERER, "resolution": videos["right"]["size"], "camera": None,
        "table_crops": {c: videos[c]["table_crop"] for c in EYES}, "teacher_camera": False,
        "software_version": software_version(), "code_fingerprint": code_fingerprint(),
        "timecode": s.timecode or s.wavs[0].stem,
        "source": {"kind": SOURCE_KIND, "root": str(root.resolve()), "folder": s.sample_id,
                   "db_object_name": s.db_object_name, "videos": {c: videos[c]["from"] for c in EYES},
                   "boxes": f"{BOXES_FILE} holds no boxes (-1 corners): the recorder has no ground-truth boxes",
                   "files": _source_files(s)},
    }


def _checked(s: SourceSample, tmp: Path, decode: bool, videos: dict) -> list[Failure]:
    """The project's sample rules on the folder being written, named by the sample's id
    (the folder's own name is temporary, so its address rule does not apply yet); a video
    made from PNG frames names them."""
    out = []
    for f in verify_sample(tmp, decode_videos=decode):
        if f.rule == "address" or (f.rule == "missing_file" and f.detail == "manifest.json"):
            continue
        detail = f.detail
        camera = detail.split("_cam_vision_", 1)[0] if "_cam_vision_" in detail else None
        if f.rule == "camera_csv_rows" and camera in videos and videos[camera]["from"] == "png":
            detail += f" (made from {PNG_FOLDERS[camera]}/: {len(s.pngs[camera])} picture-*.png)"
        out.append(Failure(s.sample_id, f.rule, detail))
    return out


def _fill(s: SourceSample, tmp: Path, root: Path) -> None:
    cams = {c: read_recorder_csv(s.csvs[c]) for c in EYES}
    for c in EYES:
        write_camera_csvs(tmp, c, cams[c])
    _copy_wav(s.wavs[0], tmp)
    videos = {c: write_eye_videos(s, c, tmp) for c in EYES}
    atomic.write_bytes(tmp / BOXES_FILE, _placeholder_boxes(cams["right"].n_rows))
    failures = _checked(s, tmp, True, videos) + touch_failures(s.sample_id, cams)
    if failures:
        raise _Skip(failures)
    write_features(tmp, sample_features(tmp))
    meta = _meta(s, tmp, cams["right"].n_rows, videos, root)
    atomic.write_text(tmp / META_FILE, json.dumps(meta, indent=1) + "\n")
    write_manifest(tmp, meta)
    failures = _checked(s, tmp, False, videos)
    if failures:
        raise _Skip(failures)


def import_sample(out: Path, s: SourceSample, root: Path) -> list[Failure]:
    """Write one sample folder of ``out`` from ``s``; [] when written, else its failures
    (nothing written)."""
    problems = _missing(s)
    if problems:
        return problems
    try:
        with atomic.atomic_dir(sample_dir(out, s.action, s.sample_number), replace=True) as tmp:
            _fill(s, tmp, root)
    except _Skip as skip:
        return skip.failures
    except (EmilFormatError, ValueError) as exc:
        return [Failure(s.sample_id, "unreadable", str(exc))]
    return []


def _is_done(out: Path, s: SourceSample) -> bool:
    d = sample_dir(out, s.action, s.sample_number)
    if not d.is_dir():
        return False
    try:
        m = read_manifest(d)
    except EmilFormatError:
        return False
    return m.get("object_name") == s.object_name and (m.get("source") or {}).get("folder") == s.sample_id


# --------------------------------------------------------------------------------------
# The corpus
# --------------------------------------------------------------------------------------

def _lock(out: Path):
    state_path(out).mkdir(parents=True, exist_ok=True)
    fh = open(state_path(out, RUN_LOCK), "a")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.close()
        raise PlanError(f"--out {out}: another collect command is writing this corpus") from None
    return fh


def _write_settings(plan: ImportPlan, resolution: list[int] | None = None) -> None:
    doc = {**plan.corpus.settings_record(), "source": SOURCE_KIND, "emil_source": str(plan.source.root.resolve())}
    if resolution:
        doc["width"], doc["height"] = int(resolution[0]), int(resolution[1])
    atomic.write_text(state_path(plan.out, SETTINGS_FILE), json.dumps(doc, indent=1) + "\n")


def import_emil(plan: ImportPlan, quiet: bool = False) -> ImportSummary:
    """Import every sample of ``plan`` not yet in the corpus, then finish the corpus;
    returns the summary (``skipped`` lists every failure of every sample left out)."""
    out = plan.out
    out.mkdir(parents=True, exist_ok=True)
    say = (lambda m: None) if quiet else (lambda m: print(m, file=sys.stderr))
    lock = _lock(out)
    try:
        _write_settings(plan)
        (out / CORPUS_MANIFEST).unlink(missing_ok=True)  # rewritten when the corpus is finished
        atomic.remove_stale_temps(out)
        samples = sorted(plan.source.samples, key=lambda s: (s.action, s.sample_number))
        summary = ImportSummary(rows=len(samples))
        for s in samples:
            if _is_done(out, s):
                summary.already_present += 1
                continue
            failures = import_sample(out, s, plan.source.root)
            if failures:
                summary.skipped.extend(failures)
            else:
                summary.imported += 1
            say(f"import {s.sample_id}: {'skipped' if failures else 'ok'}")
        summary.skipped.extend(Failure(o, "db", f"SRC folder {o}/ has no row in the db") for o in plan.source.orphans)
        dirs = list_sample_dirs(out)
        if dirs:
            _write_settings(plan, read_manifest(dirs[0]).get("resolution"))
        finish_corpus(plan.corpus, quiet=quiet)
        summary.corpus_samples = len(list_sample_dirs(out))
        return summary
    finally:
        lock.close()
