"""CAD models: loading meshes and the canonical box."""

from .mesh import CadModel, canonical_box, load_cad

__all__ = ["CadModel", "canonical_box", "load_cad"]
