"""Where the tests find the real Scan2CAD / ScanNet / ShapeNet data (docs/data.md).

``VID2CAD_DATA`` names the folder; without it, ``shared/data`` in the checkout's parent
folder. Tests that need a file of it skip with a reason when it is absent.
"""

from __future__ import annotations

import os
from pathlib import Path

DATA = Path(os.environ.get("VID2CAD_DATA")
            or Path(__file__).resolve().parents[2] / "shared" / "data").resolve()
"""The real data folder (may not exist)."""
