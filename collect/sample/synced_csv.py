"""The synced CSVs of a sample: one row per camera frame, the columns of
``motor_columns.CSV_COLUMNS`` (10 positions in degrees, 10 currents, the frame's isotime and the
touch reading attached to it), and their ``_norm`` twins (motor columns normalised to [0, 1])."""
from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from collect import atomic
from collect.errors import EmilFormatError
from collect.layout import synced_csv_name
from collect.sample.motor_columns import CSV_COLUMNS, MOTORS, normalise_currents, normalise_positions


@dataclass
class SyncedData:
    """The rows of one camera's synced CSV: one row per camera frame.

    positions: [T, 10] degrees (or [0, 1] in a _norm twin), MOTORS order;
    currents:  [T, 10] motor units (or [0, 1]); isotime: T stamps of the frames;
    touch_isotime: T stamps of the touch reading attached to the row ('' when none);
    touch_count: [T] readings so far; touch_xyz: [T, 3] the 3-axis touch sensor.
    """

    positions: np.ndarray
    currents: np.ndarray
    isotime: list[str]
    touch_isotime: list[str]
    touch_count: np.ndarray
    touch_xyz: np.ndarray

    def __post_init__(self) -> None:
        self.positions = np.asarray(self.positions, dtype=np.float64)
        self.currents = np.asarray(self.currents, dtype=np.float64)
        self.touch_count = np.asarray(self.touch_count, dtype=np.int64)
        self.touch_xyz = np.asarray(self.touch_xyz, dtype=np.float64)
        self.isotime = list(self.isotime)
        self.touch_isotime = list(self.touch_isotime)
        t = self.positions.shape[0] if self.positions.ndim == 2 else -1
        shapes = {
            "positions": (self.positions.shape, (t, len(MOTORS))),
            "currents": (self.currents.shape, (t, len(MOTORS))),
            "touch_count": (self.touch_count.shape, (t,)),
            "touch_xyz": (self.touch_xyz.shape, (t, 3)),
            "isotime": ((len(self.isotime),), (t,)),
            "touch_isotime": ((len(self.touch_isotime),), (t,)),
        }
        bad = {k: got for k, (got, want) in shapes.items() if got != want}
        if t < 0 or bad:
            raise ValueError(f"inconsistent synced data shapes {bad or self.positions.shape}: "
                             f"expected T rows of 10 positions, 10 currents, 3 touch axes")

    @property
    def n_rows(self) -> int:
        return int(self.positions.shape[0])

    def normalised(self) -> "SyncedData":
        """The _norm twin: motor columns normalised, the other columns unchanged."""
        return SyncedData(normalise_positions(self.positions), normalise_currents(self.currents),
                          self.isotime, self.touch_isotime, self.touch_count, self.touch_xyz)


def write_synced_csv(path: Path | str, data: SyncedData, decimals: int = 6) -> Path:
    """Write one synced CSV (header CSV_COLUMNS), atomically."""
    path = Path(path)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    fmt = f"{{:.{decimals}f}}".format
    for i in range(data.n_rows):
        writer.writerow(
            [fmt(v) for v in data.positions[i]] + [fmt(v) for v in data.currents[i]]
            + [data.isotime[i], data.touch_isotime[i], str(int(data.touch_count[i]))]
            + [fmt(v) for v in data.touch_xyz[i]])
    atomic.write_bytes(path, buf.getvalue().encode("utf-8"))
    return path


def read_synced_csv(path: Path | str) -> SyncedData:
    """Read a synced CSV (raw or _norm); raises EmilFormatError naming the file and line."""
    path = Path(path)
    try:
        text = path.read_text("utf-8")
    except OSError as exc:
        raise EmilFormatError(f"cannot read {path}: {exc.strerror or exc}") from None
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or tuple(rows[0]) != CSV_COLUMNS:
        got = rows[0] if rows else []
        raise EmilFormatError(f"{path}: bad header {got[:3]}...: expected the {len(CSV_COLUMNS)} "
                              f"columns {CSV_COLUMNS[0]}, ..., {CSV_COLUMNS[-1]}")
    n_motor = len(MOTORS)
    pos, cur, iso, tiso, tcount, txyz = [], [], [], [], [], []
    for lineno, row in enumerate(rows[1:], 2):
        if len(row) != len(CSV_COLUMNS):
            raise EmilFormatError(f"{path}:{lineno}: {len(row)} fields, expected {len(CSV_COLUMNS)}")
        try:
            pos.append([float(v) for v in row[:n_motor]])
            cur.append([float(v) for v in row[n_motor:2 * n_motor]])
            iso.append(row[2 * n_motor])
            tiso.append(row[2 * n_motor + 1])
            tcount.append(int(row[2 * n_motor + 2]))
            txyz.append([float(v) for v in row[2 * n_motor + 3:]])
        except ValueError as exc:
            raise EmilFormatError(f"{path}:{lineno}: {exc}") from None
    empty = np.zeros((0, n_motor))
    return SyncedData(np.array(pos) if pos else empty, np.array(cur) if cur else empty,
                      iso, tiso, np.array(tcount, dtype=np.int64),
                      np.array(txyz) if txyz else np.zeros((0, 3)))


def write_camera_csvs(sample_dir: Path | str, camera: str, data: SyncedData) -> tuple[Path, Path]:
    """Write a camera's synced CSV and its _norm twin; returns both paths."""
    sample_dir = Path(sample_dir)
    raw = write_synced_csv(sample_dir / synced_csv_name(camera), data)
    norm = write_synced_csv(sample_dir / synced_csv_name(camera, norm=True), data.normalised(),
                            decimals=8)
    return raw, norm
