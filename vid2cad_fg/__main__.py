"""``python -m vid2cad_fg`` runs the command line."""

import sys

from .cli import main

sys.exit(main())
