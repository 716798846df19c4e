"""One epoch of ensemble training and the evaluation of members, on a :class:`TensorCorpus`.

The members of a :class:`GroundingModel` are trained together: at every step each member
that still trains and has a batch left contributes its own batch, the others are left out of
the computation (their parameter rows are sliced away with ``torch.func.functional_call``),
and the summed loss gives every member exactly its own gradient.
"""
from __future__ import annotations

import numpy as np
import torch
from torch.func import functional_call

from model.data import Batch, TensorCorpus, epoch_batches, pad_rows
from model.grounding import GroundingModel, GroundingOutput
from model.metrics import evaluate
from model.noise import NoiseDraw, noise_draw
from model.optim import EnsembleRMSprop
from model.targets import OutputCoding


class EnsembleTrainer:
    """Training steps, losses and predictions for all members of ``model``."""

    def __init__(self, model: GroundingModel, coding: OutputCoding, corpus: TensorCorpus,
                 loss: str, learning_rate: float = 0.01, rho: float = 0.9, eps: float = 1e-7,
                 batch_size: int = 30, eval_batch: int = 60, input_noise: float = 0.0,
                 context_noise: float = 0.0):
        self.model, self.coding, self.corpus = model, coding, corpus
        self.input_noise, self.context_noise = float(input_noise), float(context_noise)
        self.loss_kind = loss
        self.batch_size, self.eval_batch = int(batch_size), int(eval_batch)
        self.optimizer = EnsembleRMSprop(dict(model.named_parameters()), learning_rate, rho, eps)

    @property
    def n_members(self) -> int:
        return self.model.n_members

    @torch.no_grad()
    def restart_member(self, e: int, seed: int) -> None:
        """Re-initialise member ``e``'s parameters as a fresh model built with ``seed`` would
        start, and clear its optimizer state; its input statistics (its split's) stay."""
        fresh = dict(GroundingModel(self.model.config, [seed]).named_parameters())
        for name, p in self.model.named_parameters():
            p[e] = fresh[name][0]
            self.optimizer.square[name][e] = 0.0

    def forward(self, members: list[int], batch: Batch, noise: NoiseDraw | None = None,
                training: bool = False) -> GroundingOutput:
        """Forward of the ``members`` (all, or a subset sliced out of the stacked parameters);
        ``noise`` (training only) jitters inputs and cell assembly (``model.noise``);
        ``training``: a decoder that hears its output (feedback, word slots) hears the target's."""
        steps = batch.targets.shape[-1]
        teacher = self.coding.spoken(batch.targets) if training and self.model.config.hears_targets else None
        if len(members) == self.n_members:
            return self.model(batch.streams, batch.lengths, steps, noise=noise, teacher=teacher)
        idx = torch.tensor(members)
        tensors = {name: p[idx] for name, p in self.model.named_parameters()}
        buffers = dict(self.model.named_buffers())
        tensors.update({name: buffers[name][idx] for name in self.model.member_buffer_names})
        return functional_call(self.model, tensors, (batch.streams, batch.lengths),
                               {"steps": steps, "noise": noise, "teacher": teacher})

    def train_epoch(self, train_rows: list[np.ndarray], seeds: list[int], epoch: int,
                    training: np.ndarray) -> np.ndarray:
        """One pass over each training member's rows; mean train loss per member (NaN if idle)."""
        totals = np.zeros(self.n_members)
        counts = np.zeros(self.n_members)
        for j, step in enumerate(epoch_batches(train_rows, seeds, epoch, self.batch_size)):
            members = [e for e in range(self.n_members) if training[e] and step[e] is not None]
            if not members:
                continue
            index, weights = pad_rows([step[e] for e in members], self.batch_size)
            batch = self.corpus.batch(index, weights)
            noise = noise_draw(seeds, members, epoch, j, self.input_noise, self.context_noise)
            out = self.forward(members, batch, noise, training=True)
            losses = self.coding.loss(out.io, batch.targets, batch.weights, self.loss_kind)
            self.optimizer.zero_grad()
            losses.sum().backward()
            stepping = torch.zeros(self.n_members, dtype=torch.bool)
            stepping[members] = torch.from_numpy(np.isfinite(losses.detach().numpy()))
            self.optimizer.step(stepping)
            n = weights.sum(1)
            totals[members] += losses.detach().numpy() * n
            counts[members] += n
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(counts > 0, totals / counts, np.nan)

    @torch.no_grad()
    def predict(self, rows: list[np.ndarray], members: list[int] | None = None
                ) -> tuple[np.ndarray, list[np.ndarray]]:
        """Loss per member [len(members)] and predicted symbol sequences per member [n, S]."""
        members = list(range(self.n_members)) if members is None else list(members)
        member_rows = [rows[e] for e in members]
        longest = max(len(r) for r in member_rows)
        totals = np.zeros(len(members))
        counts = np.zeros(len(members))
        predictions: list[list[np.ndarray]] = [[] for _ in members]
        for start in range(0, longest, self.eval_batch):
            chunk = [r[start:start + self.eval_batch] for r in member_rows]
            local = [i for i, c in enumerate(chunk) if len(c)]
            index, weights = pad_rows([chunk[i] for i in local])
            batch = self.corpus.batch(index, weights)
            out = self.forward([members[i] for i in local], batch)
            total, count = self.coding.loss_terms(out.io, batch.targets, batch.weights, self.loss_kind)
            symbols = self.coding.predict(out.io).numpy()
            for j, i in enumerate(local):
                totals[i] += float(total[j])
                counts[i] += float(count[j])
                predictions[i].append(symbols[j, :len(chunk[i])])
        with np.errstate(invalid="ignore", divide="ignore"):
            losses = np.where(counts > 0, totals / counts, np.nan)
        return losses, [np.concatenate(p) for p in predictions]

    def evaluate(self, rows: list[np.ndarray], members: list[int] | None = None
                 ) -> list[dict[str, float]]:
        """Loss and metrics (fractions) of each member on its ``rows``."""
        members = list(range(self.n_members)) if members is None else list(members)
        losses, predictions = self.predict(rows, members)
        results = []
        for i, e in enumerate(members):
            target = self.corpus.targets[torch.from_numpy(np.asarray(rows[e]))].numpy()
            metrics = evaluate(predictions[i], target, self.coding.separator, self.coding.ignored)
            metrics["loss"] = float(losses[i])
            results.append(metrics)
        return results
