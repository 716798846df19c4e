"""What NICO sees and hears in one episode of each action: wav, spectrogram, camera frames.

    .venv/bin/python scripts/sense_demo.py [--object "big_yellow die"] [--out out/senses] [--seed 1]

For each action writes ``<action>.wav`` (48 kHz stereo), ``<action>_spectrogram.png`` (left
channel, log-frequency, with the action's phases marked) and ``<action>_frames.png`` (left
eye, right eye with the ground-truth box, teacher view, at the middle of the episode), and
prints the measured cost of rendering per frame and of audio per second.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import librosa
import librosa.display
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import soundfile as sf

from nico_sim.actions import ACTIONS
from nico_sim.recording import record_sample

SR = 48000


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--object", default="big_yellow die")
    ap.add_argument("--out", type=Path, default=Path("out/senses"))
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for action in ACTIONS:
        rec = record_sample(args.object, action, args.seed)
        ep = rec.episode
        sf.write(args.out / f"{action}.wav", rec.audio, SR, subtype="PCM_16")
        mono = rec.audio[:, 0].astype(np.float32)
        S = librosa.amplitude_to_db(np.abs(librosa.stft(mono, n_fft=2048, hop_length=512)), ref=1.0)
        fig, ax = plt.subplots(figsize=(11, 4))
        librosa.display.specshow(S, sr=SR, hop_length=512, x_axis="time", y_axis="log", ax=ax, vmin=-100, vmax=-20, cmap="magma")
        for k, name in enumerate(ep.phases):
            idx = np.flatnonzero(ep.phase == k)
            if len(idx):
                t = rec.audio_lead_s + ep.time[idx[0]]
                ax.axvline(t, color="w", lw=0.6)
                ax.text(t, 15000, name, color="w", fontsize=7, rotation=90)
        ax.set_title(f"{action} {args.object}: {ep.outcome.reason}")
        fig.tight_layout()
        fig.savefig(args.out / f"{action}_spectrogram.png", dpi=80)
        plt.close(fig)
        mid = ep.n_frames // 2
        right = rec.right[mid].copy()
        b = rec.boxes[mid]
        if not b.out_of_view:
            cv2.rectangle(right, (b.x0, b.y0), (b.x1 - 1, b.y1 - 1), (255, 0, 0), 1)
        teacher = cv2.resize(rec.teacher[mid], (right.shape[1], right.shape[0]))
        sheet = np.hstack([rec.left[mid], right, teacher])
        cv2.imwrite(str(args.out / f"{action}_frames.png"), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
        secs = len(rec.audio) / SR
        rms = 20 * np.log10(np.sqrt(np.mean(rec.audio.astype(np.float64) ** 2)))
        print(f"{action:6s} {ep.n_frames} frames, {secs:.1f} s audio (RMS {rms:.1f} dBFS, peak {np.abs(rec.audio).max():.2f}); "
              f"render {1000 * (rec.seconds['render'] + rec.seconds['box']) / ep.n_frames:.1f} ms/frame (2 eyes + teacher + box), "
              f"audio {rec.seconds['audio'] / secs:.3f} s per s of audio; {ep.outcome.reason}")
    print(f"wrote {args.out}/")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
