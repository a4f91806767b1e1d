"""ScanNet-like synthetic videos: procedural CAD library, rooms, handheld cameras, z-buffer
visibility and detector noise profiles (see :func:`vid2cad_fg.kit.synth.simulate.generate`).

Names are imported on first use, so ``vid2cad_fg.kit.synth.cli`` loads without trimesh / scipy.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "CLASSES": "cads", "CLASS_SIZES": "cads", "MODELS": "cads",
    "PROFILES": "noise", "NoiseProfile": "noise",
    "SynthVideo": "simulate", "generate": "simulate", "synth_video": "simulate",
}

__all__ = ["CLASSES", "CLASS_SIZES", "MODELS", "PROFILES", "NoiseProfile", "SynthVideo",
           "generate", "synth_video"]


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
