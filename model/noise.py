"""Training-time noise: Gaussian jitter of the standardised input streams and of the cell
assembly, the regularisers the hold-out protocols are judged with (``--input-noise``,
``--context-noise``).

Each member draws its own noise from ``(seed, epoch, step)`` alone, so a member trains as it
would alone, a resumed run draws what the uninterrupted one drew, and evaluation never sees
noise. Input noise is in units of the training rows' standard deviation (the streams are
standardised first, ``model.input_norm``); context noise in units of the cell assembly's
output (the decoder's initial Csc state, whose units spread with a standard deviation of
about 2-5 on the default corpus).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from model.errors import ModelError


@dataclass(frozen=True)
class NoiseDraw:
    """The noise of one training step for the members in it (``None``: none of that kind)."""

    generators: list[torch.Generator]
    input_sigma: float
    context_sigma: float

    def _normal(self, shape: tuple[int, ...]) -> torch.Tensor:
        return torch.stack([torch.randn(shape, generator=g) for g in self.generators])

    def inputs(self, shape: tuple[int, ...]) -> torch.Tensor | None:
        """[E, *shape] input jitter (already scaled), or None without input noise."""
        return self.input_sigma * self._normal(shape) if self.input_sigma > 0 else None

    def context(self, shape: tuple[int, ...]) -> torch.Tensor | None:
        """[E, *shape] cell-assembly jitter (already scaled), or None without context noise."""
        return self.context_sigma * self._normal(shape) if self.context_sigma > 0 else None


def check_sigma(name: str, value: float) -> float:
    """A noise level: a finite number >= 0 (0 = off)."""
    value = float(value)
    if not np.isfinite(value) or value < 0:
        raise ModelError(f"--{name} must be a number >= 0 (0 = off), got {value}")
    return value


def noise_draw(seeds: list[int], members: list[int], epoch: int, step: int,
               input_sigma: float, context_sigma: float) -> NoiseDraw | None:
    """The step's noise for ``members`` (None when both levels are 0)."""
    if input_sigma <= 0 and context_sigma <= 0:
        return None
    gens = []
    for e in members:
        entropy = np.random.SeedSequence([int(seeds[e]), int(epoch), int(step)]).generate_state(2)
        gens.append(torch.Generator().manual_seed(int(entropy[0]) << 32 | int(entropy[1])))
    return NoiseDraw(gens, float(input_sigma), float(context_sigma))
