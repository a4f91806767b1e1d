"""Re-check the scene priors' class lists against real ground truth.

Usage: ``python tools/prior_classes.py ../shared/data/roca/roca_eval_output.json``

Per class, over the Scan2CAD ground truth of the ScanNet val objects that ROCA matched
(``match.label``; scenes with 3+ of them): the share more than 10 / 20 degrees off the scene's
dominant wall direction (the circular mean of 4 x yaw of the scene's objects), and the centre
height above a crude floor (10th percentile of the centres minus 0.3 x the height scale; the
CAD heights are not in the file). Results: benchmarks/tuning.md.
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict

import numpy as np

from vid2cad_fg.core.geometry import quat_to_matrix
from vid2cad_fg.eval.scan2cad import benchmark_class


def per_class(doc: dict) -> tuple[dict, dict]:
    """``{class: [yaw offsets, degrees]}`` and ``{class: [centre heights above the floor]}``."""
    yaw, height = defaultdict(list), defaultdict(list)
    for objs in doc.values():
        labels = [o["match"]["label"] for o in objs if o.get("match")]
        if len(labels) < 3:
            continue
        rows = []
        for lab in labels:
            R = quat_to_matrix(np.array(lab["q"]))
            rows.append((benchmark_class(lab["catid_cad"]), np.arctan2(R[1, 0], R[0, 0]),
                         float(lab["t"][2]), float(lab["s"][1])))
        room = np.angle(sum(np.exp(4j * th) for _, th, _, _ in rows)) / 4
        floor = np.percentile([z - 0.3 * sy for _, _, z, sy in rows], 10)
        for cls, th, z, _ in rows:
            off = (th - room + np.pi / 4) % (np.pi / 2) - np.pi / 4
            yaw[cls].append(abs(np.degrees(off)))
            height[cls].append(z - floor)
    return yaw, height


def main(path: str) -> None:
    with open(path) as f:
        yaw, height = per_class(json.load(f))
    print("| class | n | > 10 deg off the walls | > 20 deg | median centre height (m) "
          "| centre > 0.6 m |\n|---|---|---|---|---|---|")
    for cls in sorted(yaw, key=lambda c: -len(yaw[c])):
        y, h = np.array(yaw[cls]), np.array(height[cls])
        print(f"| {cls} | {len(y)} | {100 * np.mean(y > 10):.0f} % | {100 * np.mean(y > 20):.0f} % "
              f"| {np.median(h):.2f} | {100 * np.mean(h > 0.6):.0f} % |")


if __name__ == "__main__":
    main(sys.argv[1])
