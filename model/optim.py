"""RMSprop for stacked ensemble parameters, updating only the members told to step.

Every parameter carries the member axis first. A member that has stopped early, or that has
no batch at this step (uneven training-set sizes), must neither move nor have its running
average decay, so that each member follows exactly the trajectory it would follow alone:
``torch.optim.RMSprop`` cannot skip part of a tensor, hence this small optimizer.

Update (Keras' RMSprop, which the paper's reference code used; rho 0.9, eps 1e-7):
``s = rho * s + (1 - rho) * g^2``, ``p -= lr * g / (sqrt(s) + eps)``.
"""
from __future__ import annotations

import torch


class EnsembleRMSprop:
    def __init__(self, params: dict[str, torch.nn.Parameter], lr: float = 0.01,
                 rho: float = 0.9, eps: float = 1e-7):
        self.params = dict(params)
        self.lr, self.rho, self.eps = float(lr), float(rho), float(eps)
        self.square = {name: torch.zeros_like(p) for name, p in self.params.items()}

    def zero_grad(self) -> None:
        for p in self.params.values():
            p.grad = None

    @torch.no_grad()
    def step(self, stepping: torch.Tensor) -> None:
        """Update the members where ``stepping`` [E] (bool) is true."""
        for name, p in self.params.items():
            if p.grad is None:
                continue
            g = p.grad
            mask = stepping.to(p.device).view(-1, *([1] * (p.dim() - 1)))
            s = self.square[name]
            s.copy_(torch.where(mask, self.rho * s + (1.0 - self.rho) * g * g, s))
            p.copy_(torch.where(mask, p - self.lr * g / (s.sqrt() + self.eps), p))

    def state_dict(self) -> dict:
        return {"lr": self.lr, "rho": self.rho, "eps": self.eps,
                "square": {k: v.clone() for k, v in self.square.items()}}

    def load_state_dict(self, state: dict) -> None:
        self.lr, self.rho, self.eps = state["lr"], state["rho"], state["eps"]
        for k, v in state["square"].items():
            self.square[k].copy_(v)
