"""The simulated clock of a corpus: ISO-8601 stamps (microseconds, no zone) at the fixed
CORPUS_EPOCH plus an offset in seconds (`isotime`), e.g. `sample_clock_offset_s` for a
sample's start. Identical inputs give identical stamps.
"""
from __future__ import annotations

from datetime import datetime, timedelta

from collect.errors import EmilFormatError
from nico_sim.rates import FPS

CORPUS_EPOCH = datetime(2018, 1, 8, 9, 0, 0)
SAMPLE_SPACING_S = 60.0  # clock distance between consecutive samples (a sample lasts < 30 s)


def isotime(offset_s: float, epoch: datetime = CORPUS_EPOCH) -> str:
    """ISO-8601 stamp of `epoch + offset_s`, rounded to whole microseconds."""
    return (epoch + timedelta(microseconds=round(offset_s * 1e6))).isoformat(
        timespec="microseconds")


def parse_isotime(stamp: str) -> datetime:
    """Parse a stamp written by `isotime` (any ISO-8601 form datetime accepts)."""
    try:
        return datetime.fromisoformat(stamp)
    except (TypeError, ValueError):
        raise EmilFormatError(f"bad isotime {stamp!r}: expected ISO-8601 like "
                              f"'2018-01-08T09:00:00.000000'") from None


def seconds_between(start: str, end: str) -> float:
    """Seconds from stamp `start` to stamp `end`."""
    return (parse_isotime(end) - parse_isotime(start)).total_seconds()


def sample_clock_offset_s(sample_number: int, spacing_s: float = SAMPLE_SPACING_S) -> float:
    """Clock offset of a sample's start: sample_number * spacing_s."""
    if sample_number < 0:
        raise ValueError(f"sample number must be >= 0, got {sample_number}")
    return sample_number * spacing_s


def frame_isotimes(start_offset_s: float, n_frames: int, fps: float = FPS,
                   epoch: datetime = CORPUS_EPOCH) -> list[str]:
    """Stamps of `n_frames` frames at `fps` starting at `start_offset_s`."""
    return [isotime(start_offset_s + k / fps, epoch) for k in range(n_frames)]
