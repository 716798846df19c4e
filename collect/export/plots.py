"""--plots: overview figures of a corpus in ``<corpus>/plots/`` (matplotlib, Agg):
``streams_<action>.png`` (the first sample of each action: arm positions, currents,
MFCC and vi over time) and ``frames.png`` (first, middle and last right-eye frame of the
first sample of each action)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from collect import layout
from collect.layout import PLOTS_DIR
from collect.sample import features_file, sample_manifest, sim_clock, video_file


def write_plots(corpus: Path | str) -> list[Path]:
    """Write the overview figures; returns their paths."""
    import matplotlib  # on demand: only --plots draws, and the Agg backend goes first

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    corpus = Path(corpus)
    out_dir = corpus / PLOTS_DIR
    out_dir.mkdir(exist_ok=True)
    firsts = {}
    for d in layout.list_sample_dirs(corpus):
        firsts.setdefault(d.parent.name, d)
    written = []
    for action, d in sorted(firsts.items()):
        m = sample_manifest.read_manifest(d)
        feats = features_file.read_features(d)
        keys = [k for k in ("sm", "mfcc", "vi") if k in feats]
        fig, axes = plt.subplots(len(keys) + 1, 1, figsize=(9, 2.2 * (len(keys) + 1)), sharex=True)
        t = np.arange(feats["sm"].shape[0]) / sim_clock.FPS
        axes[0].plot(t, feats["sm"][:, :8])
        axes[0].set_ylabel("positions\n(norm.)")
        axes[1].plot(t, feats["sm"][:, 8:])
        axes[1].set_ylabel("currents\n(norm.)")
        for ax, key in zip(axes[2:], keys[1:]):
            ax.imshow(feats[key].T, aspect="auto", origin="lower", extent=(0, t[-1], 0, feats[key].shape[1]))
            ax.set_ylabel(key)
        axes[-1].set_xlabel("time (s)")
        ok = (m.get("outcome") or {}).get("success")
        fig.suptitle(f"{action}/{d.name}: {m['label']} ({'achieved' if ok else 'not achieved'})")
        fig.tight_layout()
        path = out_dir / f"streams_{action}.png"
        fig.savefig(path, dpi=80)
        plt.close(fig)
        written.append(path)
    if firsts:
        fig, axes = plt.subplots(len(firsts), 3, figsize=(7, 1.9 * len(firsts)), squeeze=False)
        for row, (action, d) in enumerate(sorted(firsts.items())):
            frames = video_file.read_video(d / layout.video_name("right"))
            for col, k in enumerate((0, len(frames) // 2, len(frames) - 1)):
                axes[row, col].imshow(frames[k])
                axes[row, col].set_axis_off()
                axes[row, col].set_title(f"{action}/{d.name} frame {k}", fontsize=7)
        fig.tight_layout()
        path = out_dir / "frames.png"
        fig.savefig(path, dpi=80)
        plt.close(fig)
        written.append(path)
    return written
