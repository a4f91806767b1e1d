#!/usr/bin/env python
"""Totals of measure_hidden.py's JSON lines: one block per file.

    python benchmarks/assumption_variants/session14_hidden/summarise.py FILE.jsonl ...
"""

from __future__ import annotations

import json
import sys


def f1(tp: int, n_pred: int, n_gt: int) -> float:
    return 2 * tp / max(n_pred + n_gt, 1)


def block(name: str) -> str:
    with open(name) as fh:
        rows = [json.loads(line) for line in fh]
    gt = sum(r["gt"] for r in rows)
    drops = [e for r in rows for e in r["dropped"]]
    true = [e for e in drops if e["true"] is not None]
    keys = [k for k in rows[0] if k.startswith("keep<")]
    head = (f"{name}: {len(rows)} videos, {gt} objects; short-weak drops {len(drops)}: "
            f"{len(true)} true ({sum(e['true_right_already'] for e in true)} of them right "
            f"through another object), {len(drops) - len(true)} false positives")
    out = [head]
    for label, runs in [("defaults", "base")] + [(k, k) for k in keys]:
        right = sum(r[runs]["right"] for r in rows)
        tp = sum(r[runs]["tp"] for r in rows)
        n = sum(r[runs]["n_pred"] for r in rows)
        line = (f"  {label:10s} right {right}/{gt} ({100 * right / gt:.1f} %), "
                f"F1@0.25 {100 * f1(tp, n, gt):.1f} (tp {tp}, predictions {n})")
        if runs != "base":
            t = float(runs[5:])
            kept = [e for e in drops if e["worst_visible"] < t]
            k_true = [e for e in kept if e["true"] is not None]
            line += (f"; kept {len(kept)}: {len(k_true)} true "
                     f"({sum(not e['true_right_already'] for e in k_true)} not right otherwise), "
                     f"{len(kept) - len(k_true)} false positives; "
                     f"objects newly right {sum(len(r[runs]['new_right']) for r in rows)}, "
                     f"lost {sum(len(r[runs]['lost_right']) for r in rows)}")
        out.append(line)
    return "\n".join(out)


if __name__ == "__main__":
    sys.stdout.write("\n".join(block(n) for n in sys.argv[1:]) + "\n")
