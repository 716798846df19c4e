"""A finished run evaluated on another corpus: every split's best model on every sample of
``--corpus`` (``python -m model evaluate RUN --corpus OTHER``), for sim-to-real (a run trained
on a simulated corpus, tested on real EMIL data brought in with ``collect import-emil``),
real-to-sim, or a varied scene.

The other corpus must speak the run's output coding: the same phoneme inventory (phonetic),
or only words of the run's vocabulary (word), labels no longer than the run's output steps,
and the run's modalities. Each member keeps its own input normalisation (its training
split's statistics, stored with it). The result (``evaluation.json``): per split and as
mean +- SE over the splits, the metrics of ``model.protocol.METRICS``, the other corpus's
label ceilings and, per split and on average, the share of its labels that occur verbatim
among that split's training labels."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from collect.packed import PackedSet, load_packed
from model.ceilings import label_ceilings
from model.checkpoint import atomic_write_text
from model.config import TrainConfig
from model.data import TensorCorpus
from model.errors import ModelError
from model.metrics import mean_se
from model.protocol import METRICS, load_member
from model.targets import OutputCoding, target_sequences
from model.training import EnsembleTrainer


def check_compatible(packed: PackedSet, coding: OutputCoding, modalities: tuple[str, ...], output_steps: int,
                     name: str) -> None:
    """A ModelError naming what ``packed`` (corpus ``name``) lacks for the run's model."""
    missing = [m for m in modalities if m not in packed.modalities]
    if missing:
        raise ModelError(f"--corpus {name} has no {', '.join(missing)} stream (the run uses "
                         f"{'+'.join(modalities)}; it has {'+'.join(packed.modalities) or 'none'})")
    if coding.representation == "phonetic":
        if [str(p) for p in packed.phoneme_inventory] != list(coding.symbols):
            raise ModelError(f"--corpus {name}: its phoneme inventory differs from the run's "
                             f"({len(packed.phoneme_inventory)} against {len(coding.symbols)} symbols)")
        longest = int(packed.phoneme_lengths.max()) if packed.n_pairs else 0
    else:
        known = set(coding.symbols)
        unknown = sorted({str(w) for w in packed.words.ravel() if w and str(w) not in known})
        if unknown:
            raise ModelError(f"--corpus {name}: words the run's word coding does not know: {', '.join(unknown)}")
        longest = int((packed.words != "").sum(1).max()) if packed.n_pairs else 0
    if longest > output_steps:
        raise ModelError(f"--corpus {name}: a label of {longest} symbols, longer than the run's "
                         f"{output_steps} output steps")


def _training_labels(config: TrainConfig, run_dir: Path) -> list[set[str]] | None:
    """Per split, the labels of its training rows of the run's own corpus (None if it is gone)."""
    try:
        own = load_packed(config.corpus, teacher=config.teacher)
        splits = json.loads((run_dir / "splits.json").read_text())
    except Exception:  # noqa: BLE001 - the run's corpus is only needed for the seen-label figure
        return None
    return [{str(x) for x in own.labels[np.asarray(s["train"], dtype=np.int64)]} for s in splits]


def evaluate_run(run_dir: str | Path, corpus: str | Path, out: str | Path | None = None) -> dict:
    """Evaluate every split of the finished run ``run_dir`` on all rows of ``corpus``'s
    original packed set; writes and returns the evaluation (see the module docstring)."""
    run_dir, corpus = Path(run_dir), Path(corpus)
    if not (run_dir / "results.json").is_file():
        raise ModelError(f"{run_dir}: not a finished run (no results.json)")
    config = TrainConfig.load(run_dir / "config.json")
    packed = load_packed(corpus)
    per_split, seeds = [], []
    for k in range(config.splits):
        model, coding = load_member(run_dir, k)
        mc = model.config
        check_compatible(packed, coding, tuple(mc.modalities), int(mc.output_steps), str(corpus))
        targets = target_sequences(coding, packed)
        width = int(mc.output_steps)
        padded = np.full((packed.n_pairs, width), -1, dtype=np.int64)
        padded[:, :min(width, targets.shape[1])] = targets[:, :width]
        trainer = EnsembleTrainer(model, coding, TensorCorpus(packed, tuple(mc.modalities), padded), mc.loss,
                                  batch_size=config.batch_size, eval_batch=config.batch_size)
        per_split.append(trainer.evaluate([np.arange(packed.n_pairs)])[0])
        seeds.append(int(model.seeds[0]))
    seen = _training_labels(config, run_dir)
    labels = [str(x) for x in packed.labels]
    result = {
        "run": str(run_dir), "corpus": str(corpus), "samples": int(packed.n_pairs),
        "trained_on": str(config.corpus), "holdout": config.holdout, "split_seeds": seeds,
        "per_split": [{m: 100.0 * r[m] for m in METRICS} for r in per_split],
        "summary": {m: list(mean_se([100.0 * r[m] for r in per_split])) for m in METRICS},
        "ceilings": {k: 100.0 * v for k, v in label_ceilings(packed).items()},
        "seen_label_percent_per_split": [100.0 * sum(lb in known for lb in labels) / max(1, len(labels))
                                         for known in seen] if seen is not None else None,
    }
    per = result["seen_label_percent_per_split"]
    result["seen_label_percent"] = float(np.mean(per)) if per else float("nan")
    path = Path(out) if out is not None else run_dir / f"evaluation-{corpus.name}.json"
    atomic_write_text(path, json.dumps(result, indent=2) + "\n")
    result["path"] = str(path)
    return result


def format_evaluation(result: dict) -> str:
    """The evaluation as lines for the terminal."""
    lines = [f"{result['run']} (trained on {result['trained_on']}, holdout {result['holdout']}) on "
             f"{result['corpus']}: {result['samples']} samples, {len(result['per_split'])} splits"]
    for m, (mean, se) in result["summary"].items():
        lines.append(f"  {m}: {mean:.1f} ± {se:.1f} %" if not math.isnan(se) else f"  {m}: {mean:.1f} %")
    lines.append("  ceilings: " + ", ".join(f"{k} {v:.1f} %" for k, v in result["ceilings"].items()))
    if not math.isnan(result["seen_label_percent"]):
        lines.append(f"  labels seen verbatim in the run's training: {result['seen_label_percent']:.1f} %")
    return "\n".join(lines)
