"""The paper's protocol for one model: 10 sub-samplings trained together, early stopping,
checkpoints and resume, test metrics.

A run directory holds::

    config.json        the TrainConfig (model config included)
    coding.json        the output coding (symbols; word vectors in word mode)
    splits.json        every split's seed, row indices, hold-out protocol and held-out groups
    checkpoint.pt      the full training state (atomic writes; resumable with --resume)
    train.log          one line per epoch
    results.json       per-split test metrics and their mean / standard error
    history.pt         per-epoch losses, validation accuracy and timescales
    split_XX/model.pt  the best weights of split XX (a single-member state dict)
    split_XX/model.json  its model config and seed

Split ``k`` uses seed ``seed + k`` for its sub-sampling, its initialisation and its batch
order; its members are independent, so training them side by side as one batched ensemble
gives each the trajectory it would follow alone (up to floating-point summation order).

A split *stalls* when its patience runs out while its best validation phoneme accuracy is
below :func:`stall_line` (it has named the verb and not the objects: the verb plateau).
Such a split is re-initialised (seed ``seed + k + RESTART_SEED_STRIDE * attempt``, the same
sub-sampling and batch order) up to ``restarts`` times; its weights are the best on
validation over all its attempts. Only validation figures decide, never test ones.
"""
from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from collect.packed import PackedSet, load_packed
from model.ceilings import label_ceilings
from model.checkpoint import atomic_write_text, load_state, save_state
from model.config import ModelConfig, TrainConfig
from model.data import TensorCorpus
from model.errors import ModelError
from model.grounding import GroundingModel
from model.input_norm import member_statistics
from model.metrics import mean_se
from model.splits import Split, SplitKeys, make_holdout_split
from model.targets import OutputCoding, make_coding, target_sequences
from model.training import EnsembleTrainer

METRICS: tuple[str, ...] = ("symbol_accuracy", "verb_accuracy", "object_accuracy",
                            "word_accuracy", "exact_match")
CHECKPOINT_FORMAT = 1
RESTART_SEED_STRIDE = 100_000  # attempt a of split seed s initialises from s + a * stride


@dataclass
class RunResult:
    """Test metrics (fractions) per split and their summary in percent (mean, SE)."""

    run_dir: Path
    per_split: list[dict[str, float]]
    summary: dict[str, tuple[float, float]]
    epochs: list[int]
    best_epochs: list[int]
    ceilings: dict[str, float] = dataclasses.field(default_factory=dict)
    patience_epochs: int | None = None  # the early-stopping patience in epochs (see patience_epochs)
    holdout: str = "sample"
    seen_label: list[float] = dataclasses.field(default_factory=list)  # per split, fractions
    restarts: list[int] = dataclasses.field(default_factory=list)  # per split
    unknown: list[list[str]] = dataclasses.field(default_factory=list)  # per split: unseen parts

    @property
    def seen_label_percent(self) -> float:
        """Mean over the splits of the share of test labels seen verbatim in training (%)."""
        values = [v for v in self.seen_label if math.isfinite(v)]
        return 100.0 * float(np.mean(values)) if values else float("nan")

    def to_dict(self) -> dict:
        return {"per_split": self.per_split, "epochs": self.epochs,
                "best_epochs": self.best_epochs, "patience_epochs": self.patience_epochs,
                "holdout": self.holdout, "seen_label_fraction": self.seen_label,
                "seen_label_percent": self.seen_label_percent, "restarts": self.restarts,
                "unknown": self.unknown,
                "summary_percent": {k: {"mean": m, "se": s} for k, (m, s) in self.summary.items()},
                "label_ceilings_percent": {k: 100.0 * v for k, v in self.ceilings.items()}}

    @classmethod
    def load(cls, run_dir: Path) -> RunResult:
        data = json.loads((run_dir / "results.json").read_text())
        summary = {k: (v["mean"], v["se"]) for k, v in data["summary_percent"].items()}
        ceilings = {k: v / 100.0 for k, v in data.get("label_ceilings_percent", {}).items()}
        return cls(run_dir, data["per_split"], summary, data["epochs"], data["best_epochs"],
                   ceilings, data.get("patience_epochs"), data.get("holdout", "sample"),
                   data.get("seen_label_fraction", []), data.get("restarts", []),
                   data.get("unknown", []))


def stall_line(packed: PackedSet, train_rows: np.ndarray) -> float:
    """The validation phoneme accuracy (fraction) below which a split has stalled: halfway
    between the verb-only and the verb + colour label ceilings of its training labels (a
    learner below it has named the verb and hardly any of the object)."""
    ceilings = label_ceilings(packed, train_rows)
    return 0.5 * (ceilings["verb"] + ceilings["verb + colour"])


def line_reached(val_accuracy: list[list[float]], stall: list[float]) -> bool:
    """Whether any split's validation accuracy (per epoch, per split; NaN where it did not
    train) has reached its own stall line so far. A restart is worth its cost only then:
    where no split of a run gets there (inputs without the object's senses, a CTRNN), the
    line is beyond what the configuration can learn, not a plateau that a new start leaves."""
    if not val_accuracy:
        return False
    acc = np.nan_to_num(np.asarray(val_accuracy, dtype=float), nan=-1.0)
    return bool((acc >= np.asarray(stall)[None, :]).any())


def make_splits(packed: PackedSet, config: TrainConfig) -> list[Split]:
    """Every split of a run, drawn under its hold-out protocol."""
    keys = SplitKeys.of(packed)
    return [make_holdout_split(keys, config.holdout, s, config.fractions) for s in config.split_seeds()]


def patience_epochs(patience: int, sample_id: np.ndarray) -> int:
    """The early-stopping patience in epochs for ``patience`` passes over the scenes.

    ``--patience`` counts passes over the scenes (the recorded samples), so that it waits the
    same number of parameter updates on either data set: an epoch of the original data shows
    each scene once, one of the teacher data once per pair (12 times), so there the patience
    is ``ceil(patience * scenes / rows)`` epochs (150 -> 13).
    """
    rows = len(sample_id)
    scenes = len(np.unique(sample_id))
    return max(1, math.ceil(patience * scenes / rows)) if rows else int(patience)


def prepare(config: TrainConfig) -> tuple[PackedSet, OutputCoding, np.ndarray, ModelConfig]:
    """Load the corpus, build targets and fix the model's output size and length."""
    packed = load_packed(config.corpus, teacher=config.teacher)
    packed.require(config.model.modalities)
    coding = make_coding(config.model.representation, packed, config.glove, config.model.word_order)
    targets = target_sequences(coding, packed)
    model_config = dataclasses.replace(config.model, output_dim=coding.output_dim,
                                       output_steps=int(targets.shape[1]))
    return packed, coding, targets, model_config


class _RunLog:
    def __init__(self, path: Path):
        self.path = path

    def write(self, line: str) -> None:
        with self.path.open("a") as handle:
            handle.write(time.strftime("%Y-%m-%d %H:%M:%S ") + line + "\n")


@dataclass
class _State:
    """Early-stopping bookkeeping of every member."""

    best_val: np.ndarray  # over all attempts: the kept weights' selection score
    best_epoch: np.ndarray
    bad_epochs: np.ndarray  # since the current attempt's best
    stopped: np.ndarray
    history: dict
    attempt_best_val: np.ndarray  # the current attempt's best selection score
    attempt_best_acc: np.ndarray  # and its validation phoneme accuracy
    restarts: np.ndarray

    @classmethod
    def fresh(cls, members: int) -> _State:
        return cls(np.full(members, np.inf), np.zeros(members, dtype=np.int64),
                   np.zeros(members, dtype=np.int64), np.zeros(members, dtype=bool),
                   {"train_loss": [], "val_loss": [], "val_accuracy": [], "tau_epochs": [],
                    "taus": {}, "restarts": []},
                   np.full(members, np.inf), np.full(members, np.nan), np.zeros(members, dtype=np.int64))


def train_run(config: TrainConfig, run_dir: str | Path, resume: bool = False,
              progress: bool = True) -> RunResult:
    """Train (or resume) all splits of one configuration and evaluate them on their test sets.

    Sets torch's flush-denormal mode: gradients that fade through hundreds of steps (the
    CTRNN's, with every tau = 1) otherwise reach the subnormal range, where the CPU is
    several times slower (measured: CTRNN 0.262 -> 0.080 s per batch; values below 1.2e-38
    become 0).
    """
    torch.set_flush_denormal(True)
    run_dir = Path(run_dir)
    if resume:
        if not (run_dir / "config.json").is_file():
            raise ModelError(f"nothing to resume in {run_dir} (no config.json)")
        stored = TrainConfig.load(run_dir / "config.json")
        if dataclasses.replace(stored, epochs=config.epochs) != config:
            raise ModelError(f"--resume: the options differ from the run stored in {run_dir} "
                             "(only --epochs may change)")
        if (run_dir / "results.json").is_file() and stored.epochs == config.epochs:
            return RunResult.load(run_dir)
    elif (run_dir / "config.json").exists() or (run_dir / "checkpoint.pt").exists():
        raise ModelError(f"{run_dir} already holds a run; pass --resume or choose another --out")

    packed, coding, targets, model_config = prepare(config)
    seeds = config.split_seeds()
    splits = make_splits(packed, config)
    run_dir.mkdir(parents=True, exist_ok=True)
    config.save(run_dir / "config.json")
    atomic_write_text(run_dir / "coding.json", json.dumps(coding.to_dict()) + "\n")
    atomic_write_text(run_dir / "splits.json", json.dumps([s.to_dict() for s in splits]) + "\n")

    patience = patience_epochs(config.patience, packed.sample_id)
    corpus = TensorCorpus(packed, model_config.modalities, targets)
    model = GroundingModel(model_config, seeds)
    model.set_input_statistics(member_statistics(
        {m: packed.stream(m) for m in model_config.modalities}, packed.lengths,
        [s.train for s in splits]))
    trainer = EnsembleTrainer(model, coding, corpus, model_config.loss, config.learning_rate,
                              config.rms_rho, config.rms_eps, config.batch_size,
                              eval_batch=config.batch_size, input_noise=config.input_noise,
                              context_noise=config.context_noise)
    best = {k: v.detach().clone() for k, v in model.state_dict().items()}
    state = _State.fresh(len(seeds))
    start = 0
    checkpoint_path = run_dir / "checkpoint.pt"
    if resume and checkpoint_path.is_file():
        start, best = _restore(load_state(checkpoint_path), model, trainer, state)
    log = _RunLog(run_dir / "train.log")
    log.write(f"{'resume' if start else 'start'} {model_config.variant} "
              f"{'+'.join(model_config.modalities)} {model_config.representation} "
              f"splits={len(seeds)} holdout={config.holdout} epochs={config.epochs} "
              f"patience={config.patience} ({patience} epochs, "
              f"{len(packed.sample_id) / len(np.unique(packed.sample_id)):.1f} rows per scene) "
              f"restarts={config.restarts} at epoch {start}")
    if not start:
        for split in splits:
            log.write(split.describe())
    stall = [stall_line(packed, s.train) for s in splits]

    def restart(e: int, epoch: int) -> bool:
        """Re-initialise member ``e`` if it stalled, has restarts left and some split of the
        run has reached its stall line (validation only)."""
        acc = state.attempt_best_acc[e]
        if state.restarts[e] >= config.restarts or (math.isfinite(acc) and acc >= stall[e]):
            return False
        if not line_reached(state.history["val_accuracy"], stall):
            log.write(f"split {e} stops below its stall line ({100 * acc:.1f} % < "
                      f"{100 * stall[e]:.1f} %); no split has reached its line: not restarted")
            return False
        state.restarts[e] += 1
        seed = seeds[e] + RESTART_SEED_STRIDE * int(state.restarts[e])
        trainer.restart_member(e, seed)
        state.attempt_best_val[e], state.attempt_best_acc[e], state.bad_epochs[e] = np.inf, np.nan, 0
        state.history["restarts"].append([epoch, e, seed, float(acc)])
        log.write(f"split {e} stalled (best validation accuracy {100 * acc:.1f} % < "
                  f"{100 * stall[e]:.1f} %): attempt {int(state.restarts[e]) + 1} from seed {seed}")
        return True
    train_rows = [s.train for s in splits]
    val_rows = [s.val for s in splits]
    name = f"{model_config.variant} {'+'.join(model_config.modalities)} {model_config.representation}"
    bar = tqdm(total=config.epochs, initial=start, desc=name, unit="ep", disable=not progress,
               dynamic_ncols=True, leave=True)
    epoch = start
    try:
        for epoch in range(start + 1, config.epochs + 1):
            if state.stopped.all():
                epoch -= 1
                break
            tic = time.perf_counter()
            training = ~state.stopped
            train_loss = trainer.train_epoch(train_rows, seeds, epoch, training)
            members = [e for e in range(len(seeds)) if training[e]]
            val = trainer.evaluate(val_rows, members)
            val_loss = np.full(len(seeds), np.nan)
            val_acc = np.full(len(seeds), np.nan)
            for i, e in enumerate(members):
                val_loss[e], val_acc[e] = val[i]["loss"], val[i]["symbol_accuracy"]
            _early_stopping(state, epoch, val_loss, val_acc, members, model, best, patience, restart,
                            config.select)
            state.history["train_loss"].append(train_loss.tolist())
            state.history["val_loss"].append(val_loss.tolist())
            state.history["val_accuracy"].append(val_acc.tolist())
            if epoch % config.tau_every == 0 or epoch == 1:
                _record_taus(state, model, epoch)
            seconds = time.perf_counter() - tic
            log.write(_epoch_line(epoch, train_loss, val_loss, val_acc, state, seconds))
            bar.set_postfix(loss=f"{_mean(train_loss):.3f}", val=f"{_mean(val_loss):.3f}",
                            acc=f"{100 * _mean(val_acc):.1f}%",
                            active=f"{int((~state.stopped).sum())}/{len(seeds)}", refresh=False)
            bar.update(1)
            if epoch % config.checkpoint_every == 0:
                _save_checkpoint(checkpoint_path, epoch, model, trainer, best, state)
    except KeyboardInterrupt:
        bar.close()
        log.write(f"interrupted during epoch {epoch}; resume with --resume")
        raise
    bar.close()
    _save_checkpoint(checkpoint_path, epoch, model, trainer, best, state)
    model.load_state_dict(best)
    return _finish(run_dir, config, model_config, model, trainer, splits, state, epoch, log,
                   label_ceilings(packed), patience)


def _mean(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    return float(finite.mean()) if finite.size else float("nan")


def selection_score(select: str, val_loss: float, val_acc: float) -> float:
    """What early stopping minimises (``model.config.SELECTIONS``): the validation loss, or
    the validation phoneme accuracy negated (a loss below 1e6 only breaks its ties)."""
    if select == "loss":
        return float(val_loss)
    return -float(val_acc) + 1e-9 * min(float(val_loss), 1e6)


def _early_stopping(state: _State, epoch: int, val_loss: np.ndarray, val_acc: np.ndarray,
                    members: list[int], model: GroundingModel, best: dict, patience: int,
                    restart=None, select: str = "loss") -> None:
    """Keep each member's best weights (by ``select``, see :func:`selection_score`); stop a
    member whose patience ran out, unless ``restart(e, epoch)`` re-initialises it (a stalled
    split with restarts left)."""
    improved, waiting = [], []
    for e in members:
        if not math.isfinite(val_loss[e]):
            state.stopped[e] = True  # diverged: keep its best weights
            continue
        score = selection_score(select, val_loss[e], val_acc[e])
        if score < state.best_val[e]:
            state.best_val[e], state.best_epoch[e] = score, epoch
            improved.append(e)
        if score < state.attempt_best_val[e]:
            state.attempt_best_val[e], state.attempt_best_acc[e] = score, val_acc[e]
            state.bad_epochs[e] = 0
        else:
            state.bad_epochs[e] += 1
            if state.bad_epochs[e] >= patience:
                waiting.append(e)
    if improved:
        rows = torch.tensor(improved)
        with torch.no_grad():
            for key, value in model.state_dict().items():
                best[key][rows] = value[rows]
    for e in waiting:
        if restart is None or not restart(e, epoch):
            state.stopped[e] = True


def _record_taus(state: _State, model: GroundingModel, epoch: int) -> None:
    state.history["tau_epochs"].append(epoch)
    with torch.no_grad():
        for net, tau in model.timescales().items():
            state.history["taus"].setdefault(net, []).append(tau.detach().clone())


def _epoch_line(epoch, train_loss, val_loss, val_acc, state, seconds) -> str:
    fmt = lambda v: " ".join("-" if not math.isfinite(x) else f"{x:.4f}" for x in v)
    return (f"epoch {epoch} {seconds:.2f}s active {int((~state.stopped).sum())}/{len(state.stopped)} "
            f"train [{fmt(train_loss)}] val [{fmt(val_loss)}] val_acc [{fmt(val_acc)}]")


def _history_tensors(history: dict) -> dict:
    """The history as tensors; ``restarts`` [n, 4]: epoch, split, seed, the stalled accuracy."""
    return {"train_loss": torch.tensor(history["train_loss"], dtype=torch.float64),
            "val_loss": torch.tensor(history["val_loss"], dtype=torch.float64),
            "val_accuracy": torch.tensor(history["val_accuracy"], dtype=torch.float64),
            "tau_epochs": torch.tensor(history["tau_epochs"], dtype=torch.long),
            "taus": {k: torch.stack(v) for k, v in history["taus"].items()},
            "restarts": torch.tensor(history.get("restarts", []), dtype=torch.float64).reshape(-1, 4)}


def _save_checkpoint(path: Path, epoch: int, model: GroundingModel, trainer: EnsembleTrainer,
                     best: dict, state: _State) -> None:
    save_state(path, {
        "format": CHECKPOINT_FORMAT, "epoch": int(epoch), "model": model.state_dict(),
        "optimizer": trainer.optimizer.state_dict(), "best_model": best,
        "best_val": torch.from_numpy(state.best_val), "best_epoch": torch.from_numpy(state.best_epoch),
        "bad_epochs": torch.from_numpy(state.bad_epochs), "stopped": torch.from_numpy(state.stopped),
        "attempt_best_val": torch.from_numpy(state.attempt_best_val),
        "attempt_best_acc": torch.from_numpy(state.attempt_best_acc),
        "restarts": torch.from_numpy(state.restarts),
        "history": _history_tensors(state.history)})


def _restore(checkpoint: dict, model: GroundingModel, trainer: EnsembleTrainer,
             state: _State) -> tuple[int, dict]:
    if checkpoint.get("format") != CHECKPOINT_FORMAT:
        raise ModelError(f"checkpoint format {checkpoint.get('format')} is not supported")
    model.load_state_dict(checkpoint["model"])
    trainer.optimizer.load_state_dict(checkpoint["optimizer"])
    state.best_val = checkpoint["best_val"].numpy().copy()
    state.best_epoch = checkpoint["best_epoch"].numpy().copy()
    state.bad_epochs = checkpoint["bad_epochs"].numpy().copy()
    state.stopped = checkpoint["stopped"].numpy().copy()
    # a checkpoint written before restarts existed: one attempt, its best the overall best
    state.attempt_best_val = checkpoint.get("attempt_best_val", checkpoint["best_val"]).numpy().copy()
    if "attempt_best_acc" in checkpoint:
        state.attempt_best_acc = checkpoint["attempt_best_acc"].numpy().copy()
        state.restarts = checkpoint["restarts"].numpy().copy()
    hist = checkpoint["history"]
    restarts = hist.get("restarts", torch.zeros(0, 4))
    state.history = {"train_loss": hist["train_loss"].tolist(), "val_loss": hist["val_loss"].tolist(),
                     "val_accuracy": hist["val_accuracy"].tolist(),
                     "tau_epochs": hist["tau_epochs"].tolist(),
                     "taus": {k: list(v.unbind(0)) for k, v in hist["taus"].items()},
                     "restarts": [[int(r[0]), int(r[1]), int(r[2]), float(r[3])] for r in restarts.tolist()]}
    return int(checkpoint["epoch"]), {k: v.clone() for k, v in checkpoint["best_model"].items()}


def _finish(run_dir: Path, config: TrainConfig, model_config: ModelConfig, model: GroundingModel,
            trainer: EnsembleTrainer, splits: list[Split], state: _State, epoch: int,
            log: _RunLog, ceilings: dict[str, float], patience: int) -> RunResult:
    per_split = trainer.evaluate([s.test for s in splits])
    for k, split in enumerate(splits):
        folder = run_dir / f"split_{k:02d}"
        save_state(folder / "model.pt", model.member_state(k))
        atomic_write_text(folder / "model.json", json.dumps(
            {"model": model_config.to_dict(), "seed": split.seed}, indent=2) + "\n")
    save_state(run_dir / "history.pt", _history_tensors(state.history))
    summary = {m: mean_se([100.0 * r[m] for r in per_split]) for m in METRICS}
    losses = np.array(state.history["train_loss"], dtype=float).reshape(-1, len(splits))
    epochs_run = np.isfinite(losses).sum(0).astype(int).tolist()
    unknown = [sorted({w for part in s.unknown.values() for w in part}) for s in splits]
    result = RunResult(run_dir, per_split, summary, epochs_run, state.best_epoch.tolist(), ceilings,
                       patience, config.holdout, [s.seen_label_fraction for s in splits],
                       state.restarts.tolist(), unknown)
    atomic_write_text(run_dir / "results.json", json.dumps(result.to_dict(), indent=2) + "\n")
    for m, (mean, se) in summary.items():
        log.write(f"test {m}: {mean:.3f} ± {se:.3f} % over {len(splits)} splits (epoch {epoch})")
    if model_config.representation == "phonetic":
        from model.lexicon import lexicon_lines, write_lexicon  # it reads the members saved above

        for line in lexicon_lines(write_lexicon(run_dir)):
            log.write(f"test, read {line}")
    log.write(f"test labels seen verbatim in training: {result.seen_label_percent:.1f} % "
              f"({config.holdout}); restarts per split: {' '.join(map(str, result.restarts))}")
    return result


def finished_run(run_dir: Path, corpus: str | Path | None = None) -> tuple[TrainConfig, PackedSet, list[dict]]:
    """A finished run's config, the packed set its splits index (``corpus``, default the
    run's own; its teacher set for a teacher run) and its splits; a ModelError where the run
    has not finished or ``corpus`` has fewer rows than the splits index."""
    if not (run_dir / "results.json").is_file():
        raise ModelError(f"{run_dir}: not a finished run (no results.json)")
    config = TrainConfig.load(run_dir / "config.json")
    corpus = Path(corpus or config.corpus)
    packed = load_packed(corpus, teacher=config.teacher)
    splits = json.loads((run_dir / "splits.json").read_text())
    if any(max(max(s["train"]), max(s["test"])) >= packed.n_pairs for s in splits):
        raise ModelError(f"--corpus {corpus}: its rows are not the ones the run's splits index "
                         f"(it has {packed.n_pairs})")
    return config, packed, splits


def load_member(run_dir: str | Path, split: int = 0) -> tuple[GroundingModel, OutputCoding]:
    """The best model of one split of a finished run, and the run's output coding."""
    run_dir = Path(run_dir)
    folder = run_dir / f"split_{split:02d}"
    if not (folder / "model.pt").is_file():
        raise ModelError(f"no trained split {split} in {run_dir} (train it first)")
    meta = json.loads((folder / "model.json").read_text())
    model_config = ModelConfig.from_dict(meta["model"])
    model = GroundingModel(model_config, [meta["seed"]])
    model.load_state_dict(load_state(folder / "model.pt"))
    coding = OutputCoding.from_dict(json.loads((run_dir / "coding.json").read_text()))
    return model, coding
