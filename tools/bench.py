#!/usr/bin/env python
"""Thin wrapper: ``python tools/bench.py [ARGS]`` is ``vid2cad-fg bench [ARGS]``."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vid2cad_fg.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
