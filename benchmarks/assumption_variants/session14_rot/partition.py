"""Partition the rotation failures of diag.py's rows by the stage that loses them.

    python partition.py data/diag_....jsonl [more.jsonl ...]

1  the evidence is in a flipped mode: fewer per-frame rotations lie within 45 deg of the truth
   (modulo its symmetry) than of one of its 90 / 180 / 270 deg turns; split by whether LM
   started at the truth ends right at a lower cost (then the box term tells the flip)
2  the truth's mode leads, but LM started at the truth ends > 20 deg off: the objective's own
   minimum is off (noise in a few frames)
3  LM started at the truth ends right, but at a higher cost than the solution found: the
   objective prefers the wrong minimum
4  LM started at the truth ends right at a lower cost: the search lost it, at the first stage
   that is > 20 deg off (init, first LM, yaw re-solves, later passes)
"""

import json
import sys
from collections import Counter
from pathlib import Path
from statistics import median

T = 20.0


def truth_share(r: dict) -> tuple[float, float]:
    """(share of the truth's mode, largest share of another mode)."""
    sh, sym = r["sh"], r["sym"]
    if sym in ("rot4", "inf"):
        return 1.0, 0.0
    if sym == "rot2":
        return sh["0"] + sh["180"], sh["90"] + sh["270"]
    return sh["0"], max(sh["90"], sh["180"], sh["270"])


def group(r: dict) -> str:
    right, wrong = truth_share(r)
    cheaper = r["truth_start"] <= T and r["c_truth"] < r["c_full"]
    if right < wrong:
        tail = "truth basin cheaper (box term tells)" if cheaper else "truth basin not cheaper"
        return "1 evidence majority in a flipped mode | " + tail
    if r["truth_start"] > T:
        return "2 truth mode, but the objective's minimum near truth is > 20 deg off"
    if not cheaper:
        return "3 truth mode, truth basin right but costs more than the found one"
    stage = ("init picks another mode" if r["init"] > T else "LM leaves a right init"
             if r["lm"] > T else "yaw re-solve moves it" if r["full"] > T
             else "a later pass (scene priors)")
    return "4 search loses a cheaper right basin: " + stage


def main() -> None:
    rows = [json.loads(line) for f in sys.argv[1:] for line in Path(f).read_text().splitlines()]
    c, ndet = Counter(), {}
    for r in rows:
        c["objects"] += 1
        c["right (20 cm / 20 deg / 20 %)"] += r["ok"]
        if r["final_r"] is None:
            c["no prediction matched at all"] += 1
        elif r["final_r"] > T:
            c["rotation > 20 deg"] += 1
            k = group(r)
            c[k] += 1
            ndet.setdefault(k[:1], []).append(r["n"])
    for k in sorted(c, key=lambda k: (k[0].isdigit(), k)):
        print(f"{c[k]:4d}  {k}")
    print("median detections of the failing objects, by group:",
          {k: median(v) for k, v in sorted(ndet.items())})
    print("median detections of the objects within 20 deg:",
          median(r["n"] for r in rows if r["final_r"] is not None and r["final_r"] <= T))


if __name__ == "__main__":
    main()
