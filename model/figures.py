"""Figures of a trained run (PNG, matplotlib Agg), after the paper's Figures 3 and 4.

- ``cell_assemblies.png``: PCA (2 components) of the Csc of every input encoder and of the
  decoder (the cell assembly), one row per network, coloured by action, object shape and
  object colour (Figure 4);
- ``timescales.png``: every unit's timescale over the training epochs, one panel per network
  and layer (Figure 3E);
- ``sample_<row>.png``: one sample's input streams, the activations y of all units of every
  network sorted by timescale, and the produced phoneme (or word) sequence against the
  target (Figure 3A-D).
"""
from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch
from sklearn.decomposition import PCA

from collect.packed import PackedSet, load_packed
from model.checkpoint import load_state
from model.config import TrainConfig
from model.ctrnn import LAYER_NAMES
from model.errors import ModelError
from model.grounding import GroundingModel
from model.protocol import load_member
from model.targets import OutputCoding, target_sequences

LAYER_COLORS = ("tab:blue", "tab:orange", "tab:green")


def _stream_batch(packed: PackedSet, modalities: tuple[str, ...], rows: np.ndarray):
    lengths = torch.from_numpy(packed.lengths[rows].astype(np.int64))[None]
    steps = int(lengths.max())
    streams = {m: torch.from_numpy(packed.stream(m)[rows, :steps])[None] for m in modalities}
    return streams, lengths


@torch.no_grad()
def cell_assembly_states(model: GroundingModel, packed: PackedSet, chunk: int = 60
                         ) -> dict[str, np.ndarray]:
    """Csc of each encoder and the cell assembly for every row: {name: [N, csc]}."""
    parts: dict[str, list[np.ndarray]] = {}
    for start in range(0, packed.n_pairs, chunk):
        rows = np.arange(start, min(packed.n_pairs, start + chunk))
        streams, lengths = _stream_batch(packed, model.config.modalities, rows)
        csc_in = model.encode(streams, lengths)
        csc_out = model.assemble(csc_in)
        for i, m in enumerate(model.config.modalities):
            parts.setdefault(m, []).append(csc_in[0, i].numpy())
        parts.setdefault("decoder", []).append(csc_out[0].numpy())
    return {k: np.concatenate(v) for k, v in parts.items()}


def plot_cell_assemblies(model: GroundingModel, packed: PackedSet, path: Path) -> Path:
    states = cell_assembly_states(model, packed)
    attributes = (("action", packed.action), ("object shape", packed.object_shape),
                  ("object colour", packed.object_color))
    fig, axes = plt.subplots(len(states), 3, figsize=(12, 3.4 * len(states)), squeeze=False)
    for r, (name, values) in enumerate(states.items()):
        pca = PCA(n_components=2, random_state=0)
        points = pca.fit_transform(values) if len(values) > 2 else np.zeros((len(values), 2))
        explained = pca.explained_variance_ratio_.sum() * 100 if len(values) > 2 else 0.0
        for c, (label, classes) in enumerate(attributes):
            ax = axes[r, c]
            kinds = sorted(set(classes.tolist()))
            cmap = plt.get_cmap("tab10" if len(kinds) <= 10 else "tab20")
            for k, kind in enumerate(kinds):
                sel = classes == kind
                ax.scatter(points[sel, 0], points[sel, 1], s=14, color=cmap(k % cmap.N), label=kind)
            title = "cell assembly (decoder Csc)" if name == "decoder" else f"{name} encoder Csc"
            ax.set_title(f"{title}: {label}", fontsize=9)
            ax.set_xlabel("PC 1"), ax.set_ylabel("PC 2")
            ax.text(0.01, 0.01, f"2 PCs explain {explained:.0f} %", transform=ax.transAxes,
                    fontsize=7, color="0.4")
            if r == 0:
                ax.legend(fontsize=6, ncol=2, loc="best", markerscale=0.8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_timescales(history: dict, model: GroundingModel, split: int, path: Path) -> Path:
    taus = history["taus"]
    epochs = history["tau_epochs"].numpy()
    nets = list(taus)
    fig, axes = plt.subplots(len(nets), 3, figsize=(12, 2.6 * len(nets)), squeeze=False)
    for r, net in enumerate(nets):
        values = taus[net][:, split].numpy()  # [snapshots, H]
        stack = model.networks()[net]
        starts = np.cumsum((0,) + stack.sizes)
        for k in range(3):
            ax = axes[r, k]
            ax.plot(epochs, values[:, starts[k]:starts[k + 1]], color=LAYER_COLORS[k],
                    lw=0.7, alpha=0.7)
            ax.set_title(f"{net}: {LAYER_NAMES[k]} (tau0 {stack.tau0_layers[k]:g})", fontsize=9)
            ax.set_xlabel("epoch")
            ax.set_ylabel("timescale")
    fig.suptitle(f"Timescale development during training ({model.config.variant}, split {split})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


@torch.no_grad()
def plot_sample(model: GroundingModel, coding: OutputCoding, packed: PackedSet, row: int,
                path: Path) -> Path:
    mods = model.config.modalities
    streams, lengths = _stream_batch(packed, mods, np.array([row]))
    length = int(lengths[0, 0])
    enc_states = model.encode(streams, lengths, all_states=True)  # [1, M, 1, T, Hpad]
    csc_out = model.assemble(model.encode(streams, lengths))
    steps = model.config.output_steps
    dec_states = model.decode(csc_out, steps, all_states=True)[0, 0]  # [lead+steps, H]
    lead = model.decoder_lead_steps
    produced = coding.predict(dec_states[lead:, :model.config.output_dim][None])[0].numpy()
    target = target_sequences(coding, packed.subset(np.array([row])))[0]
    taus = model.timescales()
    fig, axes = plt.subplots(2, len(mods) + 1, figsize=(4.6 * (len(mods) + 1), 7.5),
                             gridspec_kw={"height_ratios": [1, 2]}, squeeze=False)
    for i, m in enumerate(mods):
        x = streams[m][0, 0].numpy().T
        axes[0, i].imshow(x, aspect="auto", cmap="viridis", interpolation="nearest")
        axes[0, i].set_title(f"{m} input ({x.shape[0]} dims)", fontsize=9)
        axes[0, i].set_xlabel("time step")
        y = torch.tanh(enc_states[0, i, 0][:length, model.unit_index(m)]).numpy().T
        _activations(axes[1, i], y, taus[m][0].numpy(), f"{m} encoder activations")
    n_real = int((target >= 0).sum())
    words = [coding.symbols[k] for k in produced[:n_real]]
    wanted = [coding.symbols[k] for k in target[:n_real]]
    ax = axes[0, -1]
    ax.axis("off")
    ax.set_title(f"sample {row}: \"{packed.labels[row]}\"", fontsize=9)
    for k, (p, t) in enumerate(zip(words, wanted)):
        colour = "tab:green" if p == t else "tab:red"
        ax.text(k / max(1, n_real), 0.62, p, color=colour, fontsize=8, rotation=90,
                transform=ax.transAxes, ha="left", va="bottom")
        ax.text(k / max(1, n_real), 0.35, t, color="0.3", fontsize=8, rotation=90,
                transform=ax.transAxes, ha="left", va="top")
    ax.text(0, 0.95, "produced (green = correct)", transform=ax.transAxes, fontsize=8)
    ax.text(0, 0.0, "target", transform=ax.transAxes, fontsize=8, color="0.3")
    y = torch.tanh(dec_states).numpy().T
    _activations(axes[1, -1], y, taus["decoder"][0].numpy(),
                 f"decoder activations ({lead} lead step{'s' if lead != 1 else ''})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _activations(ax, y: np.ndarray, tau: np.ndarray, title: str) -> None:
    order = np.argsort(tau)
    ax.imshow(y[order], aspect="auto", cmap="RdBu_r", vmin=-1, vmax=1, interpolation="nearest")
    ticks = np.linspace(0, len(order) - 1, min(8, len(order))).astype(int)
    ax.set_yticks(ticks)
    ax.set_yticklabels([f"{tau[order][t]:.1f}" for t in ticks], fontsize=7)
    ax.set_ylabel("units sorted by timescale (tau)")
    ax.set_xlabel("time step")
    ax.set_title(title, fontsize=9)


def make_figures(run_dir: str | Path, split: int = 0, sample: int | None = None,
                 out: str | Path | None = None) -> list[Path]:
    """Write the three figures of one split of a finished run; returns their paths."""
    run_dir = Path(run_dir)
    if not (run_dir / "results.json").is_file():
        raise ModelError(f"{run_dir} holds no finished run (no results.json)")
    config = TrainConfig.load(run_dir / "config.json")
    model, coding = load_member(run_dir, split)
    model.eval()
    packed = load_packed(config.corpus, teacher=config.teacher)
    packed.require(model.config.modalities)
    history = load_state(run_dir / "history.pt")
    out = Path(out) if out is not None else run_dir / "figures"
    out.mkdir(parents=True, exist_ok=True)
    if sample is None:
        splits = json.loads((run_dir / "splits.json").read_text())
        sample = int(splits[split]["test"][0])
    if not 0 <= sample < packed.n_pairs:
        raise ModelError(f"--sample {sample} is out of range 0..{packed.n_pairs - 1}")
    return [plot_cell_assemblies(model, packed, out / "cell_assemblies.png"),
            plot_timescales(history, model, split, out / "timescales.png"),
            plot_sample(model, coding, packed, sample, out / f"sample_{sample}.png")]
