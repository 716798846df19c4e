"""The four EMIL actions, by name: the one definition (a module without imports, so that the
labels in ``collect.language`` and the trainer can name the actions without loading the
kinematics that ``nico_sim.actions`` plans them with)."""
from __future__ import annotations

ACTIONS: tuple[str, ...] = ("push", "pull", "lift", "scoot")
