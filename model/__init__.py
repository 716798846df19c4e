"""The AMTRNN language-grounding trainer of Heinrich et al. 2020 (Frontiers in Neurorobotics).

Layers with multiple (adaptive) timescales (:mod:`model.ctrnn`, :mod:`model.fused`), the
grounding model (:mod:`model.grounding`), its training protocol (:mod:`model.protocol`),
tables (:mod:`model.experiments`, :mod:`model.tables`) and figures (:mod:`model.figures`).
Reads corpora only through :mod:`collect.packed`; never imports pybullet.
"""
