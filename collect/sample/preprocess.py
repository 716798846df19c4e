"""Preprocessing as in the paper: MFCC audio frames aligned to the camera frames, the
normalised and smoothed sensorimotor stream, and the teacher data's perception noise.

Alignment: one sample has T camera frames (the right camera's CSV rows); every stream
gets exactly T rows. Camera frame k is stamped t_k = audio_offset_s + k / fps seconds after
the wav's first sample (EMIL started the audio first, so audio_offset_s >= 0). MFCC frame k
is computed from the 60 ms Hann window centred on t_k (n_fft-sample frame centred on
t_k, the window zero-padded inside it, as librosa does): at 48 kHz and 30 fps,
hop = 1600 samples (= 1/30 s, the paper's 33 ms frame step), window = 2880 samples (60 ms),
n_fft = 4096. Audio outside the wav (the 30 ms before the first frame if the wav starts
later, or after its end) is taken as silence (zeros).

Sensorimotor: the 8 arm/hand motors (ARM_MOTORS) give 16 columns, the 8 positions then the
8 currents, normalised per joint by the same limits as the EMIL _norm CSV
(`motor_columns.normalise_positions/currents`). Smoothed versions average 3, 5, 7 or 9
consecutive rows centred on each row; at the two ends the first/last row is repeated
(scipy.ndimage mode 'nearest'), so every version keeps T rows.

Teacher data (`teacher_streams`): of a sample's n = 12 pairs, pair 0 keeps the original
perception and pairs 1..n-1 get Gaussian noise (sigma 0.01) with their own derived seeds;
pair j goes with phrase j of `language.teacher_variants` (phrase 0 is the original label),
so the teacher set contains the original set and every pair is distinct even where a
label has fewer than 12 distinct synonym phrases. Noise is added to the normalised
streams and not clipped.
"""
from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Mapping, TypeVar

import librosa
import numpy as np
from scipy.ndimage import uniform_filter1d

from collect.layout import synced_csv_name
from collect.sample.motor_columns import ARM_MOTORS, MOTORS, normalise_currents, normalise_positions
from collect.sample.sim_clock import FPS
from collect.sample.synced_csv import SyncedData, read_synced_csv
from collect.sample.wav_file import audio_offset_s, find_wav, read_wav

N_MFCC = 13
MFCC_WINDOW_S = 0.060
SM_DIM = 2 * len(ARM_MOTORS)
SMOOTH_POINTS: tuple[int, ...] = (3, 5, 7, 9)
TEACHER_NOISE_SIGMA = 0.01


# --------------------------------------------------------------------------------------
# Audio
# --------------------------------------------------------------------------------------

def mfcc_params(sample_rate: int, fps: float = FPS,
                window_s: float = MFCC_WINDOW_S) -> tuple[int, int, int]:
    """(hop_length, win_length, n_fft) aligning one MFCC frame to each camera frame."""
    hop = sample_rate / fps
    if sample_rate <= 0 or fps <= 0 or abs(hop - round(hop)) > 1e-9:
        raise ValueError(f"sample rate {sample_rate} Hz is not a whole multiple of {fps} fps: "
                         f"allowed are rates where rate / fps is an integer (e.g. 48000)")
    win = int(round(window_s * sample_rate))
    n_fft = 1 << (win - 1).bit_length()
    return int(round(hop)), win, n_fft


def mono(audio: np.ndarray) -> np.ndarray:
    """Mono mix (channel mean) float32 [n] of audio [n] or [n, channels] (int16 scaled)."""
    audio = np.asarray(audio)
    if audio.dtype == np.int16:
        audio = audio.astype(np.float32) / 32768.0
    audio = audio.astype(np.float32, copy=False)
    if audio.ndim == 2:
        return audio.mean(axis=1)
    if audio.ndim == 1:
        return audio
    raise ValueError(f"audio must be [n] or [n, channels], got shape {audio.shape}")


def mfcc_frames(audio: np.ndarray, sample_rate: int, n_frames: int, audio_offset_s: float,
                fps: float = FPS, n_mfcc: int = N_MFCC) -> np.ndarray:
    """13 MFCCs per camera frame: float32 [n_frames, n_mfcc] (see the module docstring)."""
    if n_frames < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames}")
    hop, win, n_fft = mfcc_params(sample_rate, fps)
    signal = mono(audio)
    first_centre = int(round(audio_offset_s * sample_rate))
    start = first_centre - n_fft // 2
    length = n_fft + (n_frames - 1) * hop
    segment = np.zeros(length, dtype=np.float32)
    lo, hi = max(start, 0), min(start + length, signal.shape[0])
    if hi > lo:
        segment[lo - start:hi - start] = signal[lo:hi]
    coeffs = librosa.feature.mfcc(y=segment, sr=sample_rate, n_mfcc=n_mfcc, n_fft=n_fft,
                                  hop_length=hop, win_length=win, window="hann", center=False)
    out = coeffs.T.astype(np.float32)
    assert out.shape == (n_frames, n_mfcc), out.shape
    return out


# --------------------------------------------------------------------------------------
# Sensorimotor
# --------------------------------------------------------------------------------------

def sensorimotor_from_arrays(positions_deg: np.ndarray, currents: np.ndarray) -> np.ndarray:
    """float32 [T, 16]: normalised positions then currents of the 8 arm motors. Inputs are
    [T, 10] in MOTORS order (EMIL CSV) or [T, 8] in ARM_MOTORS order."""
    positions_deg, currents = np.asarray(positions_deg), np.asarray(currents)
    if positions_deg.shape != currents.shape or positions_deg.ndim != 2 or \
            positions_deg.shape[1] not in (len(MOTORS), len(ARM_MOTORS)):
        raise ValueError(f"positions {positions_deg.shape} and currents {currents.shape} must "
                         f"both be [T, {len(MOTORS)}] or [T, {len(ARM_MOTORS)}]")
    k = len(ARM_MOTORS)
    pos = normalise_positions(positions_deg[:, :k], ARM_MOTORS)
    cur = normalise_currents(currents[:, :k], ARM_MOTORS)
    return np.concatenate([pos, cur], axis=1).astype(np.float32)


def sensorimotor_stream(data: SyncedData) -> np.ndarray:
    """float32 [T, 16] from a raw synced CSV's rows."""
    return sensorimotor_from_arrays(data.positions, data.currents)


def smooth(stream: np.ndarray, points: int) -> np.ndarray:
    """Centred moving average over `points` (odd) rows; ends repeat the edge row."""
    if points < 1 or points % 2 == 0:
        raise ValueError(f"smoothing needs an odd number of points >= 1, got {points}")
    stream = np.asarray(stream)
    if stream.ndim != 2 or stream.shape[0] == 0:
        raise ValueError(f"expected a stream [T>0, D], got shape {stream.shape}")
    out = uniform_filter1d(stream.astype(np.float64), size=points, axis=0, mode="nearest")
    return out.astype(np.float32)


def smoothed_streams(stream: np.ndarray, points: tuple[int, ...] = SMOOTH_POINTS
                     ) -> dict[str, np.ndarray]:
    """{'sm_smooth3': ..., 'sm_smooth5': ..., ...} of a [T, 16] stream."""
    return {f"sm_smooth{p}": smooth(stream, p) for p in points}


# --------------------------------------------------------------------------------------
# Per-sample features
# --------------------------------------------------------------------------------------

def sample_features(sample_dir: Path | str, camera: str = "right") -> dict[str, np.ndarray]:
    """The per-sample streams of features.npz except `vi`, from a sample folder's files:
    `mfcc` [T, 13], `sm` [T, 16], `sm_smooth{3,5,7,9}` [T, 16], T = the camera's CSV rows."""
    sample_dir = Path(sample_dir)
    data = read_synced_csv(sample_dir / synced_csv_name(camera))
    audio, sr = read_wav(find_wav(sample_dir))
    return stream_features(audio, sr, data, audio_offset_s(sample_dir, camera))


def stream_features(audio: np.ndarray, sample_rate: int, right: SyncedData,
                    audio_offset_s: float) -> dict[str, np.ndarray]:
    """The same streams from in-memory recordings (before or without writing files)."""
    sm = sensorimotor_stream(right)
    return {"mfcc": mfcc_frames(audio, sample_rate, right.n_rows, audio_offset_s),
            "sm": sm, **smoothed_streams(sm)}


# --------------------------------------------------------------------------------------
# Teacher noise and seeds
# --------------------------------------------------------------------------------------

def derive_seed(*parts: int | str) -> int:
    """A stable 63-bit seed from parts (e.g. corpus seed, 'teacher', sample id, variant);
    independent of Python's hash randomisation."""
    text = "\x1f".join(f"{type(p).__name__}:{p}" for p in parts)
    return int.from_bytes(hashlib.sha256(text.encode("utf-8")).digest()[:8], "little") >> 1


Streams = TypeVar("Streams", np.ndarray, Mapping[str, np.ndarray])


def _noisy(x: np.ndarray, sigma: float, rng: np.random.Generator,
           lengths: np.ndarray | None) -> np.ndarray:
    x = np.asarray(x)
    noise = rng.normal(0.0, sigma, size=x.shape)
    if lengths is not None:
        if x.ndim != 3 or len(lengths) != x.shape[0]:
            raise ValueError(f"lengths need padded streams [N, T, D] with N={len(lengths)}, "
                             f"got shape {x.shape}")
        valid = np.arange(x.shape[1])[None, :] < np.asarray(lengths)[:, None]
        noise = noise * valid[:, :, None]
    return (x + noise).astype(x.dtype if x.dtype.kind == "f" else np.float32)


def add_perception_noise(streams: Streams, sigma: float = TEACHER_NOISE_SIGMA, seed: int = 0,
                         lengths: np.ndarray | None = None) -> Streams:
    """Add Gaussian noise N(0, sigma^2) to a stream or a {name: stream} mapping (new arrays;
    no clipping). Each named stream draws from its own generator seeded by (seed, name), so
    a stream's noise does not depend on which other streams are present. With `lengths`,
    padded [N, T, D] streams get noise only on their first lengths[i] rows."""
    if sigma < 0:
        raise ValueError(f"noise sigma must be >= 0, got {sigma}")
    if isinstance(streams, Mapping):
        return {name: _noisy(x, sigma, np.random.default_rng(derive_seed(seed, name)), lengths)
                for name, x in streams.items()}
    return _noisy(streams, sigma, np.random.default_rng(seed), lengths)


def teacher_streams(streams: Mapping[str, np.ndarray], n: int = 12, seed: int = 0,
                    sigma: float = TEACHER_NOISE_SIGMA) -> list[dict[str, np.ndarray]]:
    """Perception of one sample's n teacher pairs: [original, noisy_1, ..., noisy_{n-1}],
    pair j's noise seeded by derive_seed(seed, j). Pass a per-sample seed, e.g.
    derive_seed(corpus_seed, 'teacher', sample_id)."""
    if n < 1:
        raise ValueError(f"number of teacher pairs must be >= 1, got {n}")
    original = {k: np.asarray(v) for k, v in streams.items()}
    return [original] + [add_perception_noise(original, sigma, derive_seed(seed, j))
                         for j in range(1, n)]
