"""The 30 EMIL toy objects: catalog (data), procedural textures, body builder, placement."""
from .catalog import ObjectSpec, UnknownObjectError, catalog, object_names, object_spec
from .spawn import draw_placement, spawn

__all__ = ["ObjectSpec", "UnknownObjectError", "catalog", "object_names", "object_spec", "draw_placement", "spawn"]
