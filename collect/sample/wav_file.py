"""A sample's wav: stereo 48 kHz 16-bit PCM named by the isotime of its first sample,
starting before the first video frame."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import soundfile as sf

from collect import atomic
from collect.errors import EmilFormatError
from collect.layout import synced_csv_name, wav_name
from collect.sample.sim_clock import parse_isotime, seconds_between
from collect.sample.synced_csv import read_synced_csv

WAV_SAMPLE_RATE = 48000
WAV_CHANNELS = 2


def write_wav(sample_dir: Path | str, audio: np.ndarray, start_isotime: str,
              sample_rate: int = WAV_SAMPLE_RATE) -> Path:
    """Write stereo audio [n, 2] (float in [-1, 1], clipped; or int16) as 16-bit PCM."""
    audio = np.asarray(audio)
    if audio.ndim != 2 or audio.shape[1] != WAV_CHANNELS:
        raise ValueError(f"audio must be stereo [n, 2], got shape {audio.shape}")
    if audio.dtype.kind == "f":
        if not np.isfinite(audio).all():
            raise ValueError("audio contains NaN or infinite samples")
        audio = np.clip(audio, -1.0, 1.0)
    elif audio.dtype != np.int16:
        raise ValueError(f"audio dtype {audio.dtype} not supported: use float or int16")
    path = Path(sample_dir) / wav_name(start_isotime)
    with atomic.atomic_file(path) as tmp:
        sf.write(tmp, audio, sample_rate, subtype="PCM_16", format="WAV")
    return path


def find_wav(sample_dir: Path | str) -> Path:
    """The sample's single `<isotime>.wav`."""
    sample_dir = Path(sample_dir)
    wavs = sorted(p for p in sample_dir.glob("*.wav") if not p.name.startswith("."))
    if len(wavs) != 1:
        raise EmilFormatError(f"{sample_dir}: expected exactly one <isotime>.wav, found {len(wavs)}")
    return wavs[0]


def read_wav(path: Path | str) -> tuple[np.ndarray, int]:
    """Audio as float32 [n, channels] in [-1, 1], and its sample rate."""
    try:
        audio, sr = sf.read(str(path), dtype="float32", always_2d=True)
    except (RuntimeError, sf.LibsndfileError) as exc:
        raise EmilFormatError(f"cannot read wav {path}: {exc}") from None
    return audio, int(sr)


@dataclass(frozen=True)
class WavInfo:
    frames: int
    sample_rate: int
    channels: int
    subtype: str

    @property
    def duration_s(self) -> float:
        return self.frames / self.sample_rate


def wav_info(path: Path | str) -> WavInfo:
    """Length, rate, channels and encoding of a wav without reading its samples."""
    try:
        info = sf.info(str(path))
    except (RuntimeError, sf.LibsndfileError) as exc:
        raise EmilFormatError(f"cannot read wav {path}: {exc}") from None
    return WavInfo(int(info.frames), int(info.samplerate), int(info.channels), str(info.subtype))


def wav_start_isotime(path: Path | str) -> str:
    """The stamp a wav is named by (its first sample's time)."""
    stem = Path(path).stem
    parse_isotime(stem)
    return stem


def audio_offset_s(sample_dir: Path | str, camera: str = "right") -> float:
    """Seconds by which the wav starts before the camera's first frame (>= 0 in EMIL)."""
    sample_dir = Path(sample_dir)
    data = read_synced_csv(sample_dir / synced_csv_name(camera))
    if data.n_rows == 0:
        raise EmilFormatError(f"{sample_dir / synced_csv_name(camera)}: no rows")
    return seconds_between(wav_start_isotime(find_wav(sample_dir)), data.isotime[0])
