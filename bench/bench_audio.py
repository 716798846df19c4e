"""Benchmark of the contact-audio synthesizer on a synthetic 25 s episode.

Scenario: the 8 arm/hand motors ramp through reaching movements, the head turns twice, a die
drops on the table at 3 s and bounces, an apple is pushed (scraped) across the table from 8 to
14 s, a ball rolls from 16 to 20 s, the fingers tap the apple twice. Prints seconds of synthesis
per second of audio, its ratio to real time, and the ratio to a floor measured in the same run
(rendering the noise floor alone: the least a render of that length costs).

    python bench/bench_audio.py [--seconds 25] [--repeats 3] [--spectrogram out.png] [--wav out.wav]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np
from cpu_info import numpy_simd, print_header

from nico_sim.audio import MATERIALS, AudioStep, AudioSynthesizer, Contact

DT = 1.0 / 240.0
TABLE_Z = 0.45
LEFT_EAR = np.array([0.0, 0.055, 0.85])
RIGHT_EAR = np.array([0.0, -0.055, 0.85])
MOTOR_POS = np.array(
    [
        [0.0, -0.10, 0.68],  # r_shoulder_z
        [0.0, -0.11, 0.68],  # r_shoulder_y
        [0.02, -0.13, 0.66],  # r_arm_x
        [0.12, -0.16, 0.58],  # r_elbow_y
        [0.22, -0.13, 0.54],  # r_wrist_z
        [0.26, -0.12, 0.52],  # r_wrist_x
        [0.30, -0.10, 0.50],  # r_indexfingers_x
        [0.30, -0.08, 0.50],  # r_thumb_x
        [0.0, 0.0, 0.78],  # head_z
        [0.0, 0.0, 0.80],  # head_y
    ]
)
DIE = MATERIALS["plastic_hard"].scaled(0.03)
APPLE = MATERIALS["fruit_wax"].scaled(0.07)
BALL = MATERIALS["rubber"].scaled(0.07)
HAND = MATERIALS["plastic_hollow"].scaled(0.06)
TABLE = MATERIALS["wood"]


def _bump(t: np.ndarray, start: float, stop: float) -> np.ndarray:
    """Smooth 0 -> 1 -> 0 speed profile over [start, stop]."""
    x = np.clip((t - start) / (stop - start), 0.0, 1.0)
    return np.sin(np.pi * x) ** 2


def scenario(seconds: float = 25.0) -> list[AudioStep]:
    """The benchmark episode as a list of AudioStep (deterministic)."""
    n = int(round(seconds / DT))
    t = np.arange(n) * DT
    speed = np.zeros((n, 10))
    for m in range(8):
        peak = 0.6 + 0.25 * m  # rad/s, hand motors faster
        speed[:, m] = peak * (
            _bump(t, 0.5 + 0.1 * m, 4.5) + _bump(t, 6.0, 14.0) + _bump(t, 20.0 + 0.2 * m, 24.0)
        )
    speed[:, 8] = 1.2 * (_bump(t, 1.0, 2.5) + _bump(t, 15.0, 17.0))
    speed[:, 9] = 0.8 * _bump(t, 15.5, 17.5)
    current = np.clip(0.15 + 0.4 * speed / 2.0, 0.0, 1.0)
    current[(t > 8.0) & (t < 14.0), 3] = 0.8  # pushing the apple loads the elbow
    steps = []
    for k in range(n):
        tk = t[k]
        contacts = []
        # die: dropped at 3.0 s from about 5 cm, bounces at 3.2 s and 3.3 s, then rests
        if tk >= 3.0 and tk < 25.0:
            first = abs(tk - 3.0) < DT / 2
            bounce = abs(tk - 3.2) < DT / 2 or abs(tk - 3.3) < DT / 2
            airborne = (3.0 + DT < tk < 3.2 - DT / 2) or (3.2 + DT < tk < 3.3 - DT / 2)
            if not airborne:
                impulse = 0.01 if first else (0.004 if bounce else 0.098 * DT)
                contacts.append(
                    Contact((0.25, 0.05, TABLE_Z), DIE, TABLE, normal_force=impulse / DT,
                            normal_impulse=impulse, is_new=first or bounce, contact_id=1)
                )
        # apple pushed by the hand from 8 to 14 s
        if 7.9 <= tk < 14.2:
            v = 0.08 * _bump(np.array([tk]), 8.0, 14.0)[0]
            x = 0.25 + 0.08 * (tk - 8.0) / 6.0
            contacts.append(Contact((x, -0.05, TABLE_Z), APPLE, TABLE, normal_force=2.0,
                                    slip_speed=v, contact_id=2))
            contacts.append(Contact((x - 0.03, -0.05, TABLE_Z + 0.04), APPLE, HAND,
                                    normal_force=1.0 + 2.0 * v, is_new=abs(tk - 7.9) < DT / 2,
                                    contact_id=3))
        # finger taps on the apple
        for tap in (18.0, 18.6):
            if abs(tk - tap) < DT / 2:
                contacts.append(Contact((0.32, -0.05, TABLE_Z + 0.06), APPLE, HAND,
                                        normal_force=0.5, normal_impulse=0.003, is_new=True))
        # ball rolling across the table from 16 to 20 s
        if 16.0 <= tk < 20.0:
            v = 0.3 * _bump(np.array([tk]), 16.0, 20.0)[0]
            y = 0.2 - 0.4 * (tk - 16.0) / 4.0
            contacts.append(Contact((0.35, y, TABLE_Z), BALL, TABLE, normal_force=0.6,
                                    rolling_speed=v, contact_id=4))
        steps.append(
            AudioStep(current[k], speed[k], MOTOR_POS, LEFT_EAR, RIGHT_EAR, tuple(contacts))
        )
    return steps


def _time(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def save_spectrogram(panels: list[tuple[str, np.ndarray]], sample_rate: int, path: str) -> None:
    """Log-frequency spectrograms (dBFS) of mono signals, one panel each, to a PNG."""
    import librosa
    import librosa.display
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(panels), 1, figsize=(14, 2.6 * len(panels)), sharex=True)
    axes = np.atleast_1d(axes)
    img = None
    for ax, (title, signal) in zip(axes, panels):
        spec = np.abs(librosa.stft(np.ascontiguousarray(signal), n_fft=2048, hop_length=512))
        db = librosa.amplitude_to_db(spec / (2048 / 4), ref=1.0, top_db=None)
        img = librosa.display.specshow(db, sr=sample_rate, hop_length=512, x_axis="time",
                                       y_axis="log", ax=ax, vmin=-110, vmax=-20, cmap="magma")
        ax.set_title(title)
        ax.set_xlabel("")
    fig.colorbar(img, ax=axes, format="%+.0f dBFS")
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(suffix=".png", dir=directory)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=80)
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.remove(tmp)


def save_wav(audio: np.ndarray, sample_rate: int, path: str) -> None:
    import soundfile

    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(suffix=".wav", dir=directory)
    os.close(fd)
    try:
        soundfile.write(tmp, audio, sample_rate, subtype="PCM_16")
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=25.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--spectrogram", metavar="PNG")
    parser.add_argument("--wav", metavar="WAV")
    args = parser.parse_args(argv)
    if args.seconds <= 0 or args.repeats < 1:
        print("error: --seconds must be > 0 and --repeats >= 1", file=sys.stderr)
        return 2

    print_header({"audio synthesis": f"NumPy {np.__version__} (SIMD {numpy_simd()})"})
    t0 = time.perf_counter()
    steps = scenario(args.seconds)
    build_s = time.perf_counter() - t0
    synth = AudioSynthesizer(seed=args.seed)
    t0 = time.perf_counter()
    for s in steps:
        synth.step(s)
    record_s = time.perf_counter() - t0
    synth.render()  # warm caches (pair responses, noise loops)
    audio_s = synth.n_samples / synth.sample_rate
    full = _time(synth.render, args.repeats)
    floor = _time(lambda: synth.render(sources=("floor",)), args.repeats)
    print(f"episode: {audio_s:.1f} s of audio, {synth.n_steps} physics steps, "
          f"{len(synth.impacts)} impacts")
    print(f"scenario construction (AudioStep objects): {build_s:.3f} s")
    print(f"step() recording: {record_s:.3f} s ({1e6 * record_s / synth.n_steps:.1f} us/step)")
    for name in ("servo", "impact", "scrape", "roll", "floor"):
        dt = _time(lambda: synth.render(sources=(name,), limit=False), args.repeats)
        print(f"  render {name:7s}: {dt:.3f} s")
    print(f"render (all sources): {full:.3f} s = {full / audio_s:.4f} s per s of audio "
          f"= {audio_s / full:.1f}x real time")
    print(f"floor-only render (same run): {floor:.3f} s; full / floor = {full / floor:.1f}")
    cold = AudioSynthesizer(seed=args.seed + 1)
    for s in steps:
        cold.step(s)
    t0 = time.perf_counter()
    audio = cold.render()
    print(f"first render of a new synthesizer (cold pair cache): {time.perf_counter() - t0:.3f} s")
    peak = float(np.max(np.abs(audio)))
    print(f"peak {20 * np.log10(peak):.1f} dBFS, RMS "
          f"{20 * np.log10(np.sqrt(np.mean(audio.astype(np.float64) ** 2))):.1f} dBFS")
    if args.spectrogram:
        panels = [("mix, left microphone", audio[:, 0]), ("mix, right microphone", audio[:, 1])]
        for name in ("servo", "impact", "scrape", "roll"):
            panels.append((f"{name} only, left", cold.render(sources=(name,), limit=False)[:, 0]))
        save_spectrogram(panels, cold.sample_rate, args.spectrogram)
        print(f"wrote {args.spectrogram}")
    if args.wav:
        save_wav(audio, cold.sample_rate, args.wav)
        print(f"wrote {args.wav}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
