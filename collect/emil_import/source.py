"""A folder written by NICO's real recorder (``multimodal_experiment.py``), read as it is.

    SRC/multimodal_experiment.db          sample(sample_number, object_name, action, timecode)
    SRC/<action>/<sample_number>/
        <isotime>.wav                     stereo 48 kHz
        {left,right}_cam_synced_data.csv  one row per frame (pandas' index column allowed)
        {left,right}_cam_synced_data_norm.csv
        camera1/picture-*.png             left eye (raw; convertVision.sh turns it by 180 deg)
        camera2/picture-*.png             right eye
        {left,right}_cam_vision_{full,table}.mp4   after convertVision.sh

``read_source`` checks what is bad input for the whole folder (``PlanError``, one line);
what is wrong with one sample is left to the importer, which skips and reports it.
Picture names are ``picture-<N>.png`` or ``picture-<isotime>.png`` (the recorder's
ImageRecorder names frames by their stamp); both sort by their value.
"""
from __future__ import annotations

import csv
import io
import re
import sqlite3
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path

from collect.errors import EmilFormatError
from collect.language import ACTIONS, split_object_name
from collect.layout import DB_FILE, EYES, PNG_FOLDERS, VIDEO_VIEWS, synced_csv_name, video_name
from collect.plan.corpus_plan import PlanError
from collect.sample.motor_columns import CSV_COLUMNS, MOTORS
from collect.sample.sim_clock import parse_isotime
from collect.sample.synced_csv import SyncedData
from nico_sim.objects.catalog import EMIL_OBJECT_NAMES

PANDAS_INDEX_HEADERS = ("", "Unnamed: 0")  # the first header cell of DataFrame.to_csv's index column
_PICTURE_RE = re.compile(r"^picture-(.+)\.png$")


@dataclass(frozen=True)
class SourceSample:
    """One db row of the recorder and what its folder holds (None / empty where absent)."""

    sample_number: int
    action: str
    object_name: str         # the project's catalog name
    db_object_name: str      # as the db writes it
    timecode: str
    trial: int               # rank among the rows of the same (object, action), from 1
    folder: Path
    wavs: tuple[Path, ...] = ()
    csvs: dict[str, Path] = field(default_factory=dict)        # camera -> raw synced CSV
    norm_csvs: dict[str, Path] = field(default_factory=dict)   # camera -> _norm twin
    pngs: dict[str, tuple[Path, ...]] = field(default_factory=dict)  # camera -> frames in order
    videos: dict[tuple[str, str], Path] = field(default_factory=dict)  # (camera, view) -> mp4

    @property
    def sample_id(self) -> str:
        return f"{self.action}/{self.sample_number}"


@dataclass(frozen=True)
class EmilSource:
    """A recorder folder: its samples (db order) and sample folders without a db row."""

    root: Path
    samples: tuple[SourceSample, ...]
    orphans: tuple[str, ...]  # "<action>/<n>" folders the db does not list


def catalog_object(db_name: str) -> str | None:
    """The EMIL catalog name a db object name stands for ("heavy green apple" and
    "heavy_green apple" alike), or None."""
    if db_name in EMIL_OBJECT_NAMES:
        return db_name
    try:
        words = split_object_name(db_name)
    except (TypeError, ValueError):
        return None
    for name in EMIL_OBJECT_NAMES:
        if split_object_name(name) == words:
            return name
    return None


def _picture_key(path: Path):
    value = _PICTURE_RE.match(path.name).group(1)
    if value.isdigit():
        return (0, int(value), "")
    try:
        return (1, 0, parse_isotime(value).isoformat())
    except EmilFormatError:
        return (2, 0, value)


def picture_files(folder: Path) -> tuple[Path, ...]:
    """A camera folder's ``picture-*.png`` frames in recording order (() without any)."""
    if not folder.is_dir():
        return ()
    return tuple(sorted((p for p in folder.iterdir() if p.is_file() and _PICTURE_RE.match(p.name)),
                        key=_picture_key))


def _read_rows(db: Path) -> list[tuple]:
    try:
        with closing(sqlite3.connect(f"{db.resolve().as_uri()}?mode=ro", uri=True)) as conn:
            return conn.execute("SELECT sample_number, object_name, action, timecode FROM sample "
                                "ORDER BY sample_number").fetchall()
    except sqlite3.DatabaseError as exc:
        raise PlanError(f"{db}: not the recorder's sample database ({exc}); expected a table "
                        "sample(sample_number, object_name, action, timecode)") from None


def _sample(root: Path, row: tuple, trial: int, object_name: str) -> SourceSample:
    number, db_object, action, timecode = int(row[0]), str(row[1]), str(row[2]), str(row[3] or "")
    folder = root / action / str(number)
    csvs = {c: folder / synced_csv_name(c) for c in EYES if (folder / synced_csv_name(c)).is_file()}
    norms = {c: folder / synced_csv_name(c, True) for c in EYES if (folder / synced_csv_name(c, True)).is_file()}
    videos = {(c, v): folder / video_name(c, v) for c in EYES for v in VIDEO_VIEWS
              if (folder / video_name(c, v)).is_file()}
    wavs = tuple(sorted(p for p in folder.glob("*.wav") if p.is_file())) if folder.is_dir() else ()
    return SourceSample(number, action, object_name, db_object, timecode, trial, folder, wavs, csvs, norms,
                        {c: picture_files(folder / PNG_FOLDERS[c]) for c in EYES}, videos)


def read_source(src: Path | str) -> EmilSource:
    """Read a recorder folder; PlanError (one line naming the value and what is allowed)
    for a folder that is missing, not the recorder's, or whose db names an object or action
    outside the project's vocabulary."""
    root = Path(src)
    if not root.exists():
        raise PlanError(f"SRC {root} does not exist: give a folder of NICO's multimodal recorder "
                        f"({DB_FILE} and <action>/<sample_number>/ folders)")
    if not root.is_dir():
        raise PlanError(f"SRC {root} is not a folder")
    db = root / DB_FILE
    if not db.is_file():
        raise PlanError(f"SRC {root} is not a recorder folder: no {DB_FILE} (the recorder's sample "
                        f"table) beside the <action>/<sample_number>/ folders")
    rows = _read_rows(db)
    if not rows:
        raise PlanError(f"{db}: the sample table has no rows")
    seen: set[int] = set()
    counts: dict[tuple[str, str], int] = {}
    samples = []
    for row in rows:
        number, db_object, action = row[0], row[1], row[2]
        if not isinstance(number, int) or number < 0 or number in seen:
            raise PlanError(f"{db}: sample_number {number!r} is not a new integer >= 0")
        seen.add(number)
        if action not in ACTIONS:
            raise PlanError(f"{db}: sample {number} has action {action!r}: allowed are {', '.join(ACTIONS)}")
        name = catalog_object(str(db_object))
        if name is None:
            raise PlanError(f"{db}: sample {number} has object {db_object!r}, not in the project's "
                            f"vocabulary: allowed are {', '.join(EMIL_OBJECT_NAMES)}")
        counts[(name, action)] = counts.get((name, action), 0) + 1
        samples.append(_sample(root, row, counts[(name, action)], name))
    listed = {s.sample_id for s in samples}
    orphans = sorted(f"{a}/{p.name}" for a in ACTIONS if (root / a).is_dir()
                     for p in (root / a).iterdir() if p.is_dir() and p.name.isdigit())
    if not any(s.folder.is_dir() for s in samples) and not orphans:
        raise PlanError(f"SRC {root} is not a recorder folder: its db lists {len(samples)} samples but "
                        f"no <action>/<sample_number>/ folder exists")
    return EmilSource(root, tuple(samples), tuple(o for o in orphans if o not in listed))


def read_recorder_csv(path: Path | str) -> SyncedData:
    """One of the recorder's synced CSVs, columns found by name (the 10 ``<motor>_pos``, the
    10 ``<motor>_cur``, isotime and the touch columns; a leading pandas index column is
    dropped). Empty touch fields (no reading) become the project's no-reading row: stamp
    '', count 0, force 0. EmilFormatError naming the file and line otherwise."""
    path = Path(path)
    try:
        rows = list(csv.reader(io.StringIO(path.read_text("utf-8"))))
    except (OSError, UnicodeDecodeError) as exc:
        raise EmilFormatError(f"cannot read {path.name}: {exc}") from None
    if not rows:
        raise EmilFormatError(f"{path.name} is empty")
    header = rows[0]
    offset = 1 if header and header[0] in PANDAS_INDEX_HEADERS else 0
    names = header[offset:]
    missing = [c for c in CSV_COLUMNS if c not in names]
    if missing:
        raise EmilFormatError(f"{path.name}: missing columns {', '.join(missing[:4])}"
                              f"{' ...' if len(missing) > 4 else ''} (needed: {', '.join(CSV_COLUMNS)})")
    col = {c: names.index(c) + offset for c in CSV_COLUMNS}
    pos, cur, iso, tiso, tcount, txyz = [], [], [], [], [], []
    for lineno, row in enumerate(rows[1:], 2):
        if not row:
            continue
        if len(row) < len(header):
            raise EmilFormatError(f"{path.name}:{lineno}: {len(row)} fields, the header has {len(header)}")
        try:
            pos.append([float(row[col[f"{m}_pos"]]) for m in MOTORS])
            cur.append([float(row[col[f"{m}_cur"]]) for m in MOTORS])
            stamp = row[col["isotime"]]
            parse_isotime(stamp)
            iso.append(stamp)
            tiso.append(row[col["touch_isotime"]] if row[col["touch_isotime"]].lower() != "nan" else "")
            count = row[col["touch_count"]]
            tcount.append(int(float(count)) if count and count.lower() != "nan" else 0)
            txyz.append([float(v) if v and v.lower() != "nan" else 0.0
                         for v in (row[col[k]] for k in ("touch_x", "touch_y", "touch_z"))])
        except (ValueError, EmilFormatError) as exc:
            raise EmilFormatError(f"{path.name}:{lineno}: {exc}") from None
    if not pos:
        raise EmilFormatError(f"{path.name} has no rows")
    return SyncedData(pos, cur, iso, tiso, tcount, txyz)
