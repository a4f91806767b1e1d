#!/usr/bin/env python
"""Pool the rows of several ``vid2cad-fg bench`` runs over different seed sets.

Each ``bench.json`` holds, per profile and row, the per-video counts of correct and
ground-truth objects per class (``video_counts``). Pooling concatenates the videos of the
runs, recomputes each row's class average from the summed counts (the bench's way), and
prints the issues' target checks with the bench's paired 90 % bootstrap intervals over the
pooled videos:

    python tools/pool_bench.py benchmarks/assumption_variants/session13_9800/unaligned_harsh/bench.json \
        benchmarks/assumption_variants/session14_heldout/code_6c46545/unaligned_harsh/bench.json

Runs must share the profile and have the rows to compare; rows missing from a run are left
out of the pool.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vid2cad_fg.kit.bench import target_checks
from vid2cad_fg.kit.bootstrap import class_averages


def pooled(reports: list[dict], profile: str) -> dict:
    """``{row: {"class_average", "video_counts", "videos"}}`` over the rows every report has."""
    rows = [r["profiles"][profile] for r in reports]
    common = [k for k in rows[0] if all(k in r and r[k].get("video_counts") for r in rows)]
    out = {}
    for k in common:
        counts = [v for r in rows for v in r[k]["video_counts"]]
        arr = np.asarray(counts, dtype=int)
        avg = float(class_averages(arr, np.arange(len(arr))[None])[0])
        out[k] = {"class_average": avg, "video_counts": counts, "videos": len(counts),
                  "seconds": sum(r[k].get("seconds", 0.0) for r in rows)}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("reports", nargs="+", type=Path, help="bench.json files")
    ap.add_argument("--profile", help="profile to pool (default: the first report's first)")
    a = ap.parse_args()
    reports = [json.loads(p.read_text()) for p in a.reports]
    profile = a.profile or next(iter(reports[0]["profiles"]))
    missing = [str(p) for p, r in zip(a.reports, reports) if profile not in r["profiles"]]
    if missing:
        sys.stderr.write(f"error: profile '{profile}' not in {', '.join(missing)}\n")
        return 2
    summary = pooled(reports, profile)
    n = next(iter(summary.values()))["videos"] if summary else 0
    sys.stdout.write(f"profile {profile}, {n} videos pooled from {len(reports)} runs\n")
    for k, row in summary.items():
        sys.stdout.write(f"  {k}: class average {100 * row['class_average']:.1f}\n")
    for line in target_checks(summary):
        sys.stdout.write(f"- {line}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
