"""CTRNN layer stacks with multiple (and adaptive) timescales.

One network is three layers IO, Cf, Cs of sizes ``sizes`` with per-layer initial timescales
``tau0``. Its units update as

    z_t = (1 - 1/tau) * z_{t-1} + (1/tau) * (x_t + W y_{t-1} + b),   y_t = tanh(z_t)

where the input ``x_t`` enters the IO units directly (no input weight matrix) and ``W`` is
masked to the ``adjacent`` scheme: each layer hears itself and its neighbouring layers, so
IO and Cs never hear each other. The timescale depends on the variant:

- ``ctrnn``: tau = 1 for every unit (the update reduces to an Elman step);
- ``mtrnn``: tau = tau0 of the unit's layer, fixed;
- ``amtrnn``: tau = 1 + exp(U + log(tau0 - 1)) with the per-unit ``U`` learned (init 0).

Parameters of ``n_members`` independent networks are stacked along a leading member axis so
that an ensemble (the protocol's 10 splits) trains as one batched computation.
"""
from __future__ import annotations

import torch
from torch import nn

from model.errors import ModelError

VARIANTS: tuple[str, ...] = ("ctrnn", "mtrnn", "amtrnn")
LAYER_NAMES: tuple[str, ...] = ("IO", "Cf", "Cs")


def adjacent_mask(sizes: tuple[int, ...]) -> torch.Tensor:
    """Boolean [H, H] mask, ``mask[i, j]`` true when unit i hears unit j (layers |k-l| <= 1)."""
    layer = layer_index(sizes)
    return (layer[:, None] - layer[None, :]).abs() <= 1


def layer_index(sizes: tuple[int, ...]) -> torch.Tensor:
    """Layer number of every unit, [H] (0 = IO, 1 = Cf, 2 = Cs)."""
    return torch.repeat_interleave(torch.arange(len(sizes)), torch.tensor(sizes))


def orthogonal_adjacent_weights(sizes: tuple[int, ...], generator: torch.Generator) -> torch.Tensor:
    """Recurrent weights [H, H]: each layer's incoming block from its adjacent layers orthogonal."""
    total = sum(sizes)
    weights = torch.zeros(total, total)
    starts = [sum(sizes[:k]) for k in range(len(sizes) + 1)]
    for k in range(len(sizes)):
        lo, hi = starts[max(0, k - 1)], starts[min(len(sizes), k + 2)]
        block = torch.empty(sizes[k], hi - lo)
        nn.init.orthogonal_(block, generator=generator)
        weights[starts[k]:starts[k + 1], lo:hi] = block
    return weights


def timescales(variant: str, tau0: torch.Tensor, U: torch.Tensor | None) -> torch.Tensor:
    """Per-unit timescales tau (broadcast to U's shape when given)."""
    if variant == "ctrnn":
        return torch.ones_like(tau0 if U is None else U + tau0)
    if variant == "mtrnn":
        return tau0 if U is None else tau0.expand_as(U)
    if variant == "amtrnn":
        if U is None:
            raise ModelError("the adaptive variant needs its timescale weights U")
        return 1.0 + torch.exp(U + torch.log(torch.clamp(tau0 - 1.0, min=1e-6)))
    raise ModelError(f"unknown model variant {variant!r}; allowed: {', '.join(VARIANTS)}")


class CTRNNStack(nn.Module):
    """Parameters of ``n_members`` CTRNN networks of one shape: W [E,H,H], b [E,H], U [E,H]."""

    def __init__(self, sizes: tuple[int, ...], tau0: tuple[float, ...], variant: str,
                 generators: list[torch.Generator]):
        super().__init__()
        if variant not in VARIANTS:
            raise ModelError(f"unknown model variant {variant!r}; allowed: {', '.join(VARIANTS)}")
        if len(sizes) != len(tau0) or len(sizes) != 3 or min(sizes) < 1:
            raise ModelError(f"a network needs three layer sizes and three tau0, got {sizes}, {tau0}")
        if variant != "ctrnn" and min(tau0) < 1.0:
            raise ModelError(f"initial timescales must be >= 1, got {tau0}")
        self.sizes = tuple(int(s) for s in sizes)
        self.tau0_layers = tuple(float(t) for t in tau0)
        self.variant = variant
        self.n_units = sum(self.sizes)
        self.register_buffer("mask", adjacent_mask(self.sizes), persistent=False)
        unit_tau0 = torch.tensor(self.tau0_layers)[layer_index(self.sizes)]
        self.register_buffer("tau0", unit_tau0, persistent=False)
        weights = [orthogonal_adjacent_weights(self.sizes, g) for g in generators]
        self.W = nn.Parameter(torch.stack(weights))
        self.b = nn.Parameter(torch.zeros(len(generators), self.n_units))
        if variant == "amtrnn":
            self.U = nn.Parameter(torch.zeros(len(generators), self.n_units))
        else:
            self.U = None

    @property
    def n_members(self) -> int:
        return int(self.W.shape[0])

    def taus(self) -> torch.Tensor:
        """Current timescales, [E, H]."""
        U = self.U if self.U is not None else torch.zeros_like(self.b)
        return timescales(self.variant, self.tau0, U)

    def masked_weights(self) -> torch.Tensor:
        """W with the non-adjacent blocks forced to zero (structural, not just at init)."""
        return self.W * self.mask

    def coefficients(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Leak ``a = 1 - 1/tau`` [E,H], input gain ``c = 1/tau`` [E,H] and ``V`` [E,H,H].

        ``V = (diag(c) W)^T`` so that one step reads ``z_t = a*z + c*(x + b) + y @ V``; the
        timescales are computed here once per forward, outside the time loop.
        """
        c = 1.0 / self.taus()
        V = (self.masked_weights() * c[:, :, None]).transpose(1, 2)
        return 1.0 - c, c, V
