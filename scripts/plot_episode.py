"""Figure of one episode's sensorimotor stream, like the plots the real EMIL recorder saved.

    .venv/bin/python scripts/plot_episode.py --object "heavy_green apple" --action lift [--seed 1] [--out out/lift.png]

Top: the 8 arm and hand motors' positions, normalised to [0, 1] by EMIL's motor-side
limits; bottom: their currents, normalised by each motor type's range (MX-64 0..1000 mA,
SR-SEED56 0..280 raw units). Phases of the action are shaded and named.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from nico_sim.episode import run_episode
from nico_sim.motors import MODEL_MOTORS, MOTOR_DEG_LIMITS, MOTORS, MX64
from nico_sim.world import World


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--object", default="heavy_green apple")
    ap.add_argument("--action", default="lift")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    with World(seed=0) as w:
        rec = run_episode(w, args.object, args.action, args.seed)
    out = args.out or Path("out") / f"episode_{args.action}_{args.object.replace(' ', '_')}.png"
    t = rec.time
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(11, 6.5), sharex=True)
    for i, m in enumerate(MODEL_MOTORS):
        lo, hi = MOTOR_DEG_LIMITS[m]
        ax1.plot(t, (rec.position_deg[:, i] - lo) / (hi - lo), label=m, lw=1.2)
        span = 1000.0 if MOTORS[m].servo == MX64 else 280.0
        ax2.plot(t, rec.current[:, i] / span, label=m, lw=1.0)
    for k, name in enumerate(rec.phases):
        idx = np.where(rec.phase == k)[0]
        if len(idx) == 0:
            continue
        for ax in (ax1, ax2):
            ax.axvspan(t[idx[0]], t[idx[-1]], color="0.92" if k % 2 else "white", zorder=0)
        ax1.text(t[idx[0]], 1.02, name, fontsize=7, rotation=30)
    ax1.set_ylabel("position (normalised)")
    ax2.set_ylabel("current (normalised)")
    ax2.set_xlabel("time (s)")
    ax1.legend(fontsize=7, ncol=4, loc="lower left")
    fig.suptitle(f"{args.action} {args.object} (seed {args.seed}): {rec.outcome.reason}", fontsize=10)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    print(f"wrote {out}: {rec.n_frames} frames, success={rec.outcome.success}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
