"""Score acceptance rules of the scene priors, given and automatic association, from one solve.

Usage::

    python tools/prior_rule_sweep.py record PROFILE VARIANT FIRST_SEED END_SEED OUT.jsonl \
        [LAYOUT.json,...]
    python tools/prior_rule_sweep.py score OUT.jsonl [...]
    python tools/prior_rule_sweep.py stages OUT.jsonl [...]

``record`` solves each video (8 objects, 40 frames; or the Scan2CAD layouts in turn, with
``../shared/data/cads/cads.json``) once with given and once with automatic association (the
defaults otherwise). For every object that the last scene-prior pass offers a prior (in the
automatic mode: the merged objects, after :mod:`vid2cad_fg.merge`), it re-solves each
candidate of :func:`vid2cad_fg.graph.priors.accepted_priors` (both priors, each alone) and
writes its data-cost growth (all data terms, and the rotation term alone), the unconstrained
solution's costs and the candidate's pose errors against every same-class ground-truth
object; plus every final object's errors. ``score`` prints, per file and association, the
class average (Scan2CAD 20 cm / 20 deg / 20 %, greedy matching by score as in
:func:`vid2cad_fg.eval.scan2cad.evaluate`) that each rule in :data:`RULES` would give,
choosing per object as ``accepted_priors`` does; the room and floor estimates are those of
the recorded solve. ``stages`` counts the ground-truth objects by whether given (a4) and
automatic (F) association get them right without and with the priors' last pass.
Results: benchmarks/tuning.md.
"""

from __future__ import annotations

import json
import sys
import tempfile
from collections import Counter, defaultdict
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
from prior_tolerance_sweep import sweep_video  # beside this file (run as a script)

from vid2cad_fg import pipeline
from vid2cad_fg.core.rays import centre_rays
from vid2cad_fg.core.types import ObjectPose
from vid2cad_fg.eval.scan2cad import benchmark_class, object_errors
from vid2cad_fg.graph.factors.base import DEFAULT_KEYS
from vid2cad_fg.graph.priors import scene_pass
from vid2cad_fg.graph.solve import build_graph, solve_object, warm_values

THR = (0.2, 20.0, 0.2)
Rule = Callable[[dict, dict, bool, bool], bool]


def _errors(cls: str, pose: ObjectPose, gt: list) -> dict[str, list[float]]:
    return {str(i): [round(float(x), 4) for x in object_errors(pose, g)]
            for i, g in enumerate(gt) if benchmark_class(g.cls) == benchmark_class(cls)}


def _costs(problem, cfg: dict, result) -> tuple[float, float]:
    """(data cost, its rotation term) of ``result``: the graph of :func:`.solve.data_cost`."""
    plain = replace(problem, floor=None, layout=None)
    cfg = {**cfg, "solver": {**cfg["solver"], "use_scale_prior": False}}
    symmetry = problem.symmetry if cfg["solver"]["use_symmetry"] else "none"
    origins, dirs = centre_rays(problem.K, problem.T_cw, problem.centres)
    _, values = warm_values(plain, cfg, origins, dirs, result)
    graph = build_graph(plain, cfg, origins, dirs, symmetry)
    rot = next((float(graph.at(k).error(values)) for k in range(graph.size())
                if list(graph.at(k).keys()) == [DEFAULT_KEYS.rot]), 0.0)
    return float(graph.error(values)), rot


def record(profile: str, variant: str, first: int, end: int, out: str,
           layouts: list[str]) -> None:
    """Write one JSON line per video and association (see the module docstring)."""
    gt: list = []
    state = {"pass": 0, "last": 1}
    recs: list[dict] = []
    keep = scene_pass.accepted_priors
    prior_pass = pipeline.scene_prior_pass

    def pose_errors(problem, res):
        return _errors(problem.cls, ObjectPose(problem.cls, res.t, res.q, res.s,
                                               problem.symmetry), gt)

    def spy(problem, free, floor, wall, cfg, tol):
        if state["pass"] == state["last"]:
            recs.append(_candidates(problem, free, floor, wall, cfg, pose_errors))
        return keep(problem, free, floor, wall, cfg, tol)

    def counted(problems, results, cfg, *args, **kwargs):   # (map_fn: the solve's pool)
        state["pass"] += 1
        return prior_pass(problems, results, cfg, *args, **kwargs)

    scene_pass.accepted_priors, pipeline.scene_prior_pass = spy, counted
    with open(out, "w") as fh:
        for k, seed in enumerate(range(first, end)):
            with tempfile.TemporaryDirectory() as t:
                det, truth = sweep_video(Path(t), seed, k, profile, variant, layouts)
                gt[:] = list(truth.objects)
                for mode, last in (("given", 1), ("auto", 2)):   # auto: 2nd pass (merged)
                    state.update({"pass": 0, "last": last})
                    recs.clear()
                    res = pipeline.solve(det, {"association": {"mode": mode},
                                               "solver": {"workers": 1}})
                    objects = [{"cls": o["class"], "score": o["score"], "frames": o["frames"],
                                "err": _errors(o["class"], ObjectPose(
                                    o["class"], np.array(o["t"]), np.array(o["q"]),
                                    np.array(o["s"]), o["symmetry"]), gt)}
                               for o in res.to_json()["objects"]]
                    fh.write(json.dumps({"seed": seed, "mode": mode,
                                         "classes": [benchmark_class(o.cls) for o in gt],
                                         "recs": list(recs), "objects": objects}) + "\n")


def _candidates(problem, free, floor, wall, cfg: dict, pose_errors) -> dict:
    """One object's record: its unconstrained costs and errors, and each candidate's."""
    ref, rref = _costs(problem, cfg, free)
    rec = {"kinds": [floor is not None, wall is not None], "cls": problem.cls,
           "n": int(problem.n), "nrot": int(problem.has_rotation.sum()),
           "frames": [int(f) for f in problem.frames], "ref": ref, "rref": rref,
           "free": pose_errors(problem, free), "cands": {}}
    plain = replace(problem, floor=None, layout=None)
    for f, w in scene_pass._candidates(floor, wall):
        name = "both" if f is not None and w is not None else "floor" if f is not None else "wall"
        if floor is None or wall is None:
            name = "both"                            # the only candidate
        if not any(p is not None and p[1] for p in (f, w)):
            rec["cands"][name] = {"moved": False, "d": 0.0, "dr": 0.0, "err": rec["free"]}
            continue
        cand = replace(plain, floor=None if f is None else f[0],
                       layout=None if w is None else w[0])
        res = solve_object(cand, cfg, start=free)
        cost, rot = _costs(problem, cfg, res)
        rec["cands"][name] = {"moved": True, "d": cost - ref, "dr": rot - rref,
                              "err": pose_errors(problem, res)}
    return rec


def ratio(tf: float, tm: float, min_n: int = 0) -> Rule:
    """The rule of ``accepted_priors``: data cost at most (1 + tolerance) x the free one's."""
    def rule(rec, c, f, w):
        tol = min(t for t, on in ((tf, f), (tm, w)) if on)
        return rec["n"] >= min_n and c["d"] <= tol * rec["ref"] + 1e-9
    return rule


def per_frame(kf: float, km: float) -> Rule:
    """A likelihood-ratio form: growth at most k times the mean data cost per detection."""
    def rule(rec, c, f, w):
        k = min(t for t, on in ((kf, f), (km, w)) if on)
        return c["d"] <= k * rec["ref"] / rec["n"] + 1e-9
    return rule


def rotation_term(tf: float, kr: float) -> Rule:
    """Floor as now; the layout judged by the rotation term alone: its growth at most kr
    times its mean per rotation-carrying detection."""
    def rule(rec, c, f, w):
        ok_f = not f or c["d"] <= tf * rec["ref"] + 1e-9
        return ok_f and (not w or c["dr"] <= kr * rec["rref"] / max(rec["nrot"], 1) + 1e-9)
    return rule


def by_class(tf: float, tm: float, tm_aligned: float) -> Rule:
    """As now, with the looser ``tm_aligned`` for the classes that real rooms never turn
    (cabinet, sofa, bathtub, bed: 0 % more than 10 degrees off, benchmarks/tuning.md)."""
    aligned = {"cabinet", "sofa", "bathtub", "bed"}

    def rule(rec, c, f, w):
        m = tm_aligned if rec["cls"] in aligned else tm
        tol = min(t for t, on in ((tf, f), (m, w)) if on)
        return c["d"] <= tol * rec["ref"] + 1e-9
    return rule


RULES: dict[str, Rule] = {
    "no prior": lambda *a: False, "always (current classes)": lambda *a: True,
    "ratio 1.0 / 0.05 (default)": ratio(1.0, 0.05),
    "ratio 0.3 / 0.05": ratio(0.3, 0.05), "ratio 1.0 / 0.1": ratio(1.0, 0.1),
    "ratio 1.0 / 0.2": ratio(1.0, 0.2),
    "ratio, n >= 3 only": ratio(1.0, 0.05, 3), "ratio, n >= 5 only": ratio(1.0, 0.05, 5),
    "per detection 0.5 / 0.25": per_frame(0.5, 0.25), "per detection 2 / 0.5": per_frame(2, 0.5),
    "per detection 2 / 2": per_frame(2, 2),
    "rotation term 1": rotation_term(1.0, 1.0), "rotation term 4": rotation_term(1.0, 4.0),
    "by class, aligned 0.2": by_class(1.0, 0.05, 0.2),
    "by class, aligned 1.0": by_class(1.0, 0.05, 1.0),
}


def _ok(e) -> bool:
    return all(x <= t for x, t in zip(e, THR))


def choose(rec: dict, rule: Rule) -> dict:
    """The errors of the candidate ``accepted_priors`` keeps under ``rule``."""
    kf, kw = rec["kinds"]
    for name in (["both", "floor", "wall"] if kf and kw else ["both"]):
        c = rec["cands"].get(name)
        if c is not None and (not c["moved"] or rule(rec, c, kf and name != "wall",
                                                     kw and name != "floor")):
            return c["err"]
    return rec["free"]


def matched(video: dict, rule: Rule) -> set[str]:
    """The ground-truth indices matched when each offered object follows ``rule``."""
    recs = {(r["cls"], tuple(r["frames"])): r for r in video["recs"]}
    preds = []
    for o in video["objects"]:
        r = recs.get((o["cls"], tuple(o["frames"])))
        preds.append((o["score"], choose(r, rule) if r else o["err"]))
    taken: set[str] = set()
    for _, err in sorted(preds, key=lambda p: -p[0]):
        fits = [(e[0], g) for g, e in err.items() if g not in taken and _ok(e)]
        if fits:
            taken.add(min(fits)[1])
    return taken


def class_average(videos: list[dict], mode: str, rule: Rule) -> float:
    n, k = defaultdict(int), defaultdict(int)
    for v in (v for v in videos if v["mode"] == mode):
        for c in v["classes"]:
            n[c] += 1
        for g in matched(v, rule):
            k[v["classes"][int(g)]] += 1
    return 100 * sum(k[c] / n[c] for c in n) / len(n)


def stages(videos: list[dict]) -> Counter:
    """``{(a4 without, a4 with, F without, F with the last pass's priors): GT objects}``."""
    pairs = defaultdict(dict)
    for v in videos:
        pairs[v["seed"]][v["mode"]] = v
    out: Counter = Counter()
    none, now = RULES["no prior"], RULES["ratio 1.0 / 0.05 (default)"]
    for m in pairs.values():
        sets = [matched(m[mode], rule) for mode in ("given", "auto") for rule in (none, now)]
        for g in range(len(m["given"]["classes"])):
            out[tuple(int(str(g) in s) for s in sets)] += 1
    return out


def main(argv: list[str]) -> None:
    if argv[0] == "record":
        record(argv[1], argv[2], int(argv[3]), int(argv[4]), argv[5],
               argv[6].split(",") if len(argv) > 6 else [])
        return
    sets = [(p, [json.loads(line) for line in Path(p).read_text().splitlines()])
            for p in argv[1:]]
    if argv[0] == "stages":
        for p, videos in sets:
            print(f"{p}: GT objects by (a4 no prior, a4, F no last-pass prior, F)")
            for key, count in sorted(stages(videos).items()):
                print(f"  {key}: {count}")
        return
    print("rule".ljust(28) + "".join(f"{Path(p).stem[:9] + ':' + m[0]:>12}"
                                     for p, _ in sets for m in ("given", "auto")) + "    mean")
    for name, rule in RULES.items():
        vals = [class_average(v, m, rule) for _, v in sets for m in ("given", "auto")]
        print(name.ljust(28) + "".join(f"{x:12.1f}" for x in vals)
              + f"{sum(vals) / len(vals):8.2f}")


if __name__ == "__main__":
    main(sys.argv[1:])
