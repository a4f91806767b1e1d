"""``vid2cad-fg`` with the scene priors' world up replaced by the simulator's true up (+z).

An oracle for measurement only: ``python oracle_up.py oracle bench ...`` runs the bench with
the replacement, ``python oracle_up.py base bench ...`` without it. The bench's worker
processes fork, so they inherit the replacement.
"""

import sys

import numpy as np

from vid2cad_fg.cli import main
from vid2cad_fg.graph.priors import scene_pass

_estimated = scene_pass.estimate_up


def exact_up(rotations: np.ndarray, weights: np.ndarray, max_angle_deg: float):
    """+z wherever the objects' own estimate exists (None where it does not)."""
    up = _estimated(rotations, weights, max_angle_deg)
    return None if up is None else np.array([0.0, 0.0, 1.0])


if __name__ == "__main__":
    if sys.argv[1] == "oracle":
        scene_pass.estimate_up = exact_up
    sys.exit(main(sys.argv[2:]))
