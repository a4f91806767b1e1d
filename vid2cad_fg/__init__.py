"""vid2cad-fg: posed RGB video + per-frame detections -> one consistent 9-DoF CAD scene."""

import logging

from .core.errors import CadError, ConfigError, InputError, OutputError, SolverError, Vid2CadError

__version__ = "0.1.0"
logging.getLogger(__name__).addHandler(logging.NullHandler())


def __getattr__(name: str):
    """Lazy ``vid2cad_fg.solve`` / ``SolveResult``: gtsam loads on first use, not on import."""
    if name in ("solve", "SolveResult"):
        from . import pipeline

        return getattr(pipeline, name)
    raise AttributeError(f"module 'vid2cad_fg' has no attribute {name!r}")


__all__ = ["CadError", "ConfigError", "InputError", "OutputError", "SolveResult", "SolverError",
           "Vid2CadError", "__version__", "solve"]
