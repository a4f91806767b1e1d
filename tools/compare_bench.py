#!/usr/bin/env python
"""One row of two ``vid2cad-fg bench`` runs on the same videos (same profile, seeds, rooms):
class and global average, predictions, ODAM F1 and the paired bootstrap interval of the
class-average difference (run B minus run A, over the videos).

    python tools/compare_bench.py A/bench.json B/bench.json --row F
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vid2cad_fg.kit.bootstrap import paired_interval


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--row", default="F")
    args = ap.parse_args()
    runs = [json.loads(p.read_text()) for p in (args.a, args.b)]
    for profile in runs[0]["profiles"]:
        ra, rb = (r["profiles"][profile][args.row] for r in runs)
        lo, hi = paired_interval(rb["video_counts"], ra["video_counts"], "gap")
        cells = [f"{100 * r['class_average']:.1f} / {100 * r['global_average']:.1f}, "
                 f"{r['n_pred']} predictions, F1@0.25 {r['odam']['0.25']['f1']:.3f}"
                 for r in (ra, rb)]
        sys.stdout.write(f"{profile} {args.row}: A {cells[0]}; B {cells[1]}; B - A class avg. "
                         f"{100 * (rb['class_average'] - ra['class_average']):+.1f} "
                         f"(90 % paired interval {100 * lo:+.1f} to {100 * hi:+.1f})\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
