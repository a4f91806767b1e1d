"""vid2cad-fg: posed RGB video + per-frame detections -> one consistent 9-DoF CAD scene."""

import logging

from .errors import CadError, ConfigError, InputError, SolverError, Vid2CadError

__version__ = "0.1.0"
logging.getLogger(__name__).addHandler(logging.NullHandler())

__all__ = ["CadError", "ConfigError", "InputError", "SolverError", "Vid2CadError", "__version__"]
