"""Paired A/B table of data/ab/<variant>_<setting>_<seed0>_<n>.json (per-object [seed, class, right])
against <variant>_base_<seed0>_<n>.json: objects right, class average, gained, lost."""
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

AB = Path(__file__).parent / "data" / "ab"


def class_avg(per):
    tab = defaultdict(list)
    for _, cls, ok in per:
        tab[cls].append(ok)
    return 100 * np.mean([np.mean(v) for v in tab.values()])


for f in sorted(AB.glob("*.json")):
    variant, setting, seed0, n = f.stem.rsplit("_", 3)
    if setting == "base":
        continue
    base = json.loads((AB / f"{variant}_base_{seed0}_{n}.json").read_text())
    new = json.loads(f.read_text())
    assert [x[:2] for x in base] == [x[:2] for x in new]
    gain = sum((not a[2]) and b[2] for a, b in zip(base, new))
    loss = sum(a[2] and not b[2] for a, b in zip(base, new))
    print(f"| {variant} | {seed0}-{int(seed0) + int(n) - 1} | {setting} | "
          f"{sum(a[2] for a in base)} -> {sum(b[2] for b in new)} / {len(base)} | "
          f"{class_avg(base):.1f} -> {class_avg(new):.1f} | +{gain} / -{loss} |")
