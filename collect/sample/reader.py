"""A sample folder read back: its manifest, both cameras' synced rows and its wav."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from collect.layout import EYES, synced_csv_name
from collect.sample.sample_manifest import read_manifest
from collect.sample.synced_csv import SyncedData, read_synced_csv
from collect.sample.wav_file import find_wav


@dataclass
class EmilSample:
    """A sample folder read back: manifest, both cameras' synced data and the wav path."""

    path: Path
    manifest: dict
    cameras: dict[str, SyncedData] = field(default_factory=dict)
    wav: Path | None = None

    @property
    def sample_id(self) -> str:
        return f"{self.manifest['action']}/{self.manifest['sample_number']}"


def read_sample(path: Path | str) -> EmilSample:
    """Read a sample folder's manifest, synced CSVs (raw) and locate its wav."""
    path = Path(path)
    return EmilSample(path, read_manifest(path),
                      {c: read_synced_csv(path / synced_csv_name(c)) for c in EYES},
                      find_wav(path))
