"""The corpus's ``multimodal_experiment.db``: SQLite table ``sample(sample_number,
object_name, action, timecode)``, one row per complete sample, as EMIL's recorder kept it.

It is written in one piece (`rebuild_db`, a corpus finishing step) from the complete sample
folders in sample order, so it lists exactly the complete samples and its bytes do not
depend on the order in which workers finished.
"""
from __future__ import annotations

import json
import sqlite3
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

from collect import atomic
from collect.errors import EmilFormatError
from collect.layout import db_path, list_sample_dirs
from collect.sample.sample_manifest import read_manifest

SCHEMA = ("CREATE TABLE sample (sample_number INTEGER NOT NULL, object_name TEXT NOT NULL, "
          "action TEXT NOT NULL, timecode TEXT NOT NULL, UNIQUE (action, sample_number))")
# a varied corpus's table has one more column: the sample's drawn scene values as JSON (EMIL's
# tools select their four columns by name and are not affected)
VARIED_SCHEMA = SCHEMA.replace(", UNIQUE", ", variation TEXT NOT NULL, UNIQUE")


@dataclass(frozen=True)
class SampleRow:
    sample_number: int
    object_name: str
    action: str
    timecode: str
    variation: str | None = None  # JSON of the manifest's "variation" (varied corpora only)


def write_db(corpus: Path | str, rows: Iterable[SampleRow]) -> Path:
    """Write the sample table with ``rows`` (in sample order), atomically."""
    rows = sorted(rows, key=lambda r: (r.sample_number, r.action))
    path = db_path(corpus)
    with atomic.atomic_file(path) as tmp:
        tmp.unlink(missing_ok=True)
        with closing(sqlite3.connect(tmp)) as conn, conn:
            if any(r.variation is not None for r in rows):
                conn.execute(VARIED_SCHEMA)
                conn.executemany("INSERT INTO sample VALUES (?, ?, ?, ?, ?)",
                                 [(r.sample_number, r.object_name, r.action, r.timecode, r.variation or "{}")
                                  for r in rows])
            else:
                conn.execute(SCHEMA)
                conn.executemany("INSERT INTO sample VALUES (?, ?, ?, ?)",
                                 [(r.sample_number, r.object_name, r.action, r.timecode) for r in rows])
    return path


def rebuild_db(corpus: Path | str) -> int:
    """Rewrite the db from the complete sample folders' manifests; returns the rows."""
    rows = []
    for d in list_sample_dirs(corpus):
        m = read_manifest(d)
        varied = json.dumps(m["variation"], sort_keys=True) if "variation" in m else None
        rows.append(SampleRow(int(m["sample_number"]), m["object_name"], m["action"], m["timecode"], varied))
    write_db(corpus, rows)
    return len(rows)


def read_samples(corpus: Path | str) -> list[SampleRow]:
    """All rows of the sample table, by sample_number then action; [] without a db."""
    if not db_path(corpus).is_file():
        return []
    with closing(sqlite3.connect(db_path(corpus))) as conn:
        try:
            rows = conn.execute("SELECT sample_number, object_name, action, timecode FROM sample "
                                "ORDER BY sample_number, action").fetchall()
        except sqlite3.DatabaseError as exc:
            raise EmilFormatError(f"{db_path(corpus)}: {exc}") from None
    return [SampleRow(int(r[0]), r[1], r[2], r[3]) for r in rows]


def count_samples(corpus: Path | str) -> int:
    return len(read_samples(corpus))


