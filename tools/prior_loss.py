#!/usr/bin/env python
"""Where the scene priors cost the automatic mode (F) objects that F without priors gets right.

Usage::

    python tools/prior_loss.py record PROFILE VARIANT FIRST_SEED END_SEED OUT.jsonl \
        [--set section.key=json ...]
    python tools/prior_loss.py report OUT.jsonl [...]
    python tools/prior_loss.py rules OUT.jsonl [...]

``record`` solves each video of the bench (8 objects, 40 frames, as ``vid2cad-fg bench``)
with the rows F and F-nopriors and writes one JSON line per video: for each ground-truth
object, whether each row gets it right (Scan2CAD 20 cm / 20 deg / 20 %, the bench's
matching), which detections each row's object holding most of its detections has, and, for
the F object, what the last scene-prior pass offered and kept (the room yaw and floor height,
every candidate's data-cost growth and pose errors, and the share of the object's per-frame
rotations nearer the snapped yaw than the free one). ``report`` sorts the objects F loses
(right in F-nopriors, wrong in F) and those it gains by cause:

- ``merge``: F's object has other detections than F-nopriors' (the priors-first pass changed
  the clustering, :mod:`vid2cad_fg.merge`);
- ``layout`` / ``floor`` / ``both``: the same detections, and the last pass kept that prior;
- ``none``: the same detections and no prior kept (a different free solution).

``rules`` re-decides, offline, every object the last pass offered a prior under other
acceptance rules (the recorded candidates; the scene estimates and the merging as recorded)
and prints how many true objects (those whose detections are mostly one ground-truth
object's) each rule turns right and wrong against the default rule; ``oracle`` keeps
whichever candidate (or the free solution) is right, the most any rule could gain.

Results: benchmarks/assumption_variants/session14_prior/README.md.
"""

from __future__ import annotations

import json
import sys
import tempfile
from collections import Counter, defaultdict
from dataclasses import replace
from math import comb
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vid2cad_fg import pipeline
from vid2cad_fg.core.config import default_config, merge
from vid2cad_fg.core.geometry import quat_to_matrix
from vid2cad_fg.core.types import ObjectPose
from vid2cad_fg.eval.scan2cad import benchmark_class, evaluate, object_errors
from vid2cad_fg.graph.priors import scene_pass
from vid2cad_fg.graph.priors.walls import horizontal_basis, yaws
from vid2cad_fg.graph.solve import data_cost, solve_object
from vid2cad_fg.io import parse_detections, parse_scene
from vid2cad_fg.kit.synth.simulate import synth_video

ROWS = {"F": {}, "F-nopriors": {"floor": {"enabled": False}, "manhattan": {"enabled": False}}}
QUARTER = np.pi / 2


def _key(frame, box) -> tuple:
    return (int(frame), tuple(np.round(np.asarray(box, dtype=float), 6).tolist()))


def frame_yaws(problem, up: np.ndarray) -> np.ndarray:
    """(K,) world yaws of the CAD x axis of the object's per-frame rotation predictions."""
    has = np.asarray(problem.has_rotation, dtype=bool)
    if not has.any():
        return np.zeros(0)
    R_wc = np.transpose(problem.T_cw[has, :3, :3], (0, 2, 1))
    theta, _ = yaws(R_wc @ problem.rotations[has], horizontal_basis(up))
    return theta


def _quarter_dist(a, b):
    return np.abs((np.asarray(a) - b + QUARTER / 2) % QUARTER - QUARTER / 2)


def support(problem, up, free_R, snap_R) -> list[float]:
    """Per-frame yaw offsets (degrees, modulo 90) from the snapped yaw, positive towards the
    free one."""
    th = frame_yaws(problem, up)
    basis = horizontal_basis(up)
    tf = yaws(free_R[None], basis)[0][0]
    ts = yaws(snap_R[None], basis)[0][0]
    sign = np.sign((tf - ts + QUARTER / 2) % QUARTER - QUARTER / 2) or 1.0
    return [round(float(x), 2) for x in
            np.degrees(sign * ((th - ts + QUARTER / 2) % QUARTER - QUARTER / 2))]


def record_video(seed: int, profile: str, variant: str, over: dict) -> dict:
    state: dict = {"last": False, "recs": [], "room": None, "floor": None}
    keep = scene_pass.accepted_priors
    lay, flo = scene_pass.layout_targets, scene_pass.floor_targets
    prior_pass = pipeline.scene_prior_pass
    gt_objs: list = []

    def errs(problem, res):
        pose = ObjectPose(problem.cls, res.t, res.q, res.s, problem.symmetry)
        return {str(i): [round(float(x), 4) for x in object_errors(pose, g)]
                for i, g in enumerate(gt_objs) if benchmark_class(g.cls) == benchmark_class(problem.cls)}

    def spy(problem, free, floor, wall, cfg, tol):
        kept, res = keep(problem, free, floor, wall, cfg, tol)
        if state["last"]:
            state["recs"].append(_rec(problem, free, floor, wall, cfg, kept, res, errs))
        return kept, res

    def counted(problems, results, cfg, *a, **k):    # the recs of the last call stay
        state["last"] = True
        state["recs"].clear()
        return prior_pass(problems, results, cfg, *a, **k)

    scene_pass.accepted_priors, pipeline.scene_prior_pass = spy, counted
    try:
        return _solve_rows(seed, profile, variant, over, state, gt_objs)
    finally:
        scene_pass.accepted_priors, pipeline.scene_prior_pass = keep, prior_pass
        scene_pass.layout_targets, scene_pass.floor_targets = lay, flo


def _rec(problem, free, floor, wall, cfg, kept, res, errs) -> dict:
    plain = replace(problem, floor=None, layout=None, priors_solved=True)
    ref = data_cost(plain, cfg, free)
    rec = {"cls": problem.cls, "n": int(problem.n), "nrot": int(problem.has_rotation.sum()),
           "keys": [_key(f, b) for f, b in zip(problem.frames, problem.boxes)],
           "offered": [floor is not None, wall is not None],
           "kept": [kept.floor is not None, kept.layout is not None],
           "ref": ref, "free": errs(problem, free), "final": errs(problem, res), "cands": {}}
    up = floor[0][0] if floor is not None else wall[0][1]
    if floor is not None:
        rec["floor_h"] = float(floor[0][1])
    if wall is not None:
        d = horizontal_basis(up) @ wall[0][0]
        rec["wall_yaw"] = float(np.degrees(np.arctan2(d[1], d[0])))
    for f, w in scene_pass._candidates(floor, wall):
        name = ("both" if f is not None and w is not None else "floor" if f is not None
                else "wall")
        if not any(p is not None and p[1] for p in (f, w)):
            rec["cands"][name] = {"moved": False, "g": 0.0, "err": rec["free"]}
            continue
        cand = replace(plain, floor=None if f is None else f[0],
                       layout=None if w is None else w[0])
        r = solve_object(cand, cfg, start=free)
        c = {"moved": True, "g": data_cost(plain, cfg, r) / max(ref, 1e-12) - 1.0,
             "err": errs(problem, r)}
        if w is not None:
            c["support"] = support(problem, up, free.R, r.R)
            basis = horizontal_basis(up)
            c["snap_deg"] = float(np.degrees(
                _quarter_dist(yaws(free.R[None], basis)[0][0], yaws(r.R[None], basis)[0][0])))
        rec["cands"][name] = c
    return rec


def _solve_rows(seed, profile, variant, over, state, gt_objs) -> dict:
    with tempfile.TemporaryDirectory() as tmp:       # (the CADs are read from it lazily)
        d, s = synth_video(Path(tmp), seed=seed, n_objects=8, n_frames=40, profile=profile,
                           variant=variant)
        ds = parse_detections(d, file=f"{profile}-{seed}", base_dir=Path(tmp))
        return _rows(ds, parse_scene(s, file="gt"), s, state, gt_objs, over)


def _rows(ds, gt, s, state, gt_objs, over) -> dict:
    gt_objs[:] = list(gt.objects)
    owner = {_key(f.index, det.box): det.track_id for f in ds.frames for det in f.detections}
    ids = [o["id"] for o in s["objects"]]
    out = {"seed": ds.source and str(ds.source), "gt": [], "rows": {}}
    for g, i in zip(gt.objects, ids):
        R = quat_to_matrix(np.asarray(g.q, dtype=float))
        out["gt"].append({"id": i, "cls": benchmark_class(g.cls),
                          "yaw": float(np.arctan2(R[1, 0], R[0, 0])),
                          "upright": float(np.hypot(R[0, 0], R[1, 0]))})
    for row, cfg_row in ROWS.items():
        state.update({"last": False, "recs": []})
        cfg = merge(merge(merge(default_config(), over), cfg_row),
                    {"association": {"mode": "auto"}, "solver": {"workers": 1}})
        res = pipeline.solve(ds, cfg)
        ev = evaluate(gt, parse_scene(res.to_json(), file=row))
        right = [ids[o.gt_index] for o in ev.objects if o.pred_index is not None]
        objs = [{"cls": p.cls, "own": Counter(str(owner.get(_key(f, b)))
                                              for f, b in zip(p.frames, p.boxes)),
                 "keys": [_key(f, b) for f, b in zip(p.frames, p.boxes)]}
                for p in res.problems]
        out["rows"][row] = {"right": right, "objects": objs,
                            "recs": list(state["recs"]) if row == "F" else []}
    return out


def record(profile, variant, first, end, path, over) -> None:
    with open(path, "w") as fh:
        for seed in range(first, end):
            rec = record_video(seed, profile, variant, over)
            fh.write(json.dumps({**rec, "seed": seed}) + "\n")
            fh.flush()


def _sig(keys: list) -> tuple:
    """A hashable, order-free form of a list of detection keys (frame, box)."""
    return tuple(sorted((int(f), tuple(b)) for f, b in keys))


def _holder(row: dict, tid: str):
    objs = [o for o in row["objects"] if o["own"].get(tid, 0)]
    return max(objs, key=lambda o: o["own"][tid]) if objs else None


def causes(video: dict) -> list[dict]:
    """One entry per GT object right in exactly one of F and F-nopriors."""
    f, n = video["rows"]["F"], video["rows"]["F-nopriors"]
    out = []
    for g in video["gt"]:
        tid = str(g["id"])
        rf, rn = g["id"] in f["right"], g["id"] in n["right"]
        if rf == rn:
            continue
        hf, hn = _holder(f, tid), _holder(n, tid)
        same = hf is not None and hn is not None and sorted(map(tuple, hf["keys"])) == sorted(
            map(tuple, hn["keys"]))
        rec = None
        if hf is not None:
            k = sorted(map(tuple, hf["keys"]))
            rec = next((r for r in f["recs"] if sorted(map(tuple, r["keys"])) == k), None)
        kept = rec["kept"] if rec else [False, False]
        kind = ("merge" if not same else "both" if all(kept) else "floor" if kept[0]
                else "layout" if kept[1] else "none")
        out.append({"seed": video["seed"], "gt": g, "lost": rn, "cause": kind, "rec": rec,
                    "n": len(hf["keys"]) if hf else 0})
    return out


def report(paths: list[str]) -> None:
    for p in paths:
        videos = [json.loads(line) for line in Path(p).read_text().splitlines()]
        allc = [c for v in videos for c in causes(v)]
        tab, near = defaultdict(Counter), Counter()
        for c in allc:
            tab[c["cause"]]["lost" if c["lost"] else "won"] += 1
            near[("lost" if c["lost"] else "won", _margin(c))] += 1
        print(f"{p}: {len(videos)} videos; objects F loses / wins against F-nopriors, by cause")
        for k, v in sorted(tab.items()):
            print(f"  {k:8s} lost {v['lost']:3d}  won {v['won']:3d}")
        print("  by the wrong solution's worst error / its threshold (t, r, s: which error):")
        for k, v in sorted(near.items()):
            print(f"    {k[0]:4s} {k[1]:16s} {v:3d}")
        for c in allc:
            _detail(c)


def _margin(c: dict) -> str:
    """``below 1.25x t`` etc.: how far past its threshold the wrong one of the object's
    two solutions (F's if lost, the free one if won) is, and on which error."""
    rec, tid = c["rec"], str(c["gt"]["id"])
    if not rec or rec["free"].get(tid) is None:
        return "no record"
    bad = rec["final"][tid] if c["lost"] else rec["free"][tid]
    ratios = [b / t for b, t in zip(bad, (0.2, 20.0, 0.2))]
    k = int(np.argmax(ratios))
    return f"{'below' if ratios[k] < 1.25 else 'above'} 1.25x {'trs'[k]}"


def _detail(c: dict) -> None:
    g, rec = c["gt"], c["rec"]
    line = (f"  {'LOST' if c['lost'] else 'won '} seed {c['seed']} {g['cls']:9s} n={c['n']:2d} "
            f"{c['cause']:6s} gt yaw {np.degrees(g['yaw']) % 90:5.1f} (mod 90)")
    if rec:
        tid = str(g["id"])
        fe, ke = rec["free"].get(tid), rec["final"].get(tid)
        line += f" offered {rec['offered']} kept {rec['kept']} free {fe} final {ke}"
        for name, cd in rec["cands"].items():
            line += (f" | {name}: g {cd['g']:.3f}" + (f" sup {_share(cd):.2f}" if
                     "support" in cd else "") + (f" snap {cd['snap_deg']:.1f}" if "snap_deg"
                                                 in cd else "") + f" err {cd['err'].get(tid)}")
    print(line)


def _ok(e) -> bool:
    return e is not None and e[0] <= 0.2 and e[1] <= 20.0 and e[2] <= 0.2


def sign_p(offsets: list[float]) -> float:
    """One-sided sign-test p-value of the frames' yaws lying on the free side of the snapped
    yaw (``support`` offsets) as often as they do, if the snapped yaw were their median."""
    d = np.asarray(offsets, dtype=float)
    d = d[d != 0]
    k = int((d > 0).sum())
    return float(sum(comb(len(d), j) for j in range(k, len(d) + 1)) / 2.0 ** len(d))


def _share(c: dict) -> float:
    """Share of the frames nearer the snapped yaw than the free one."""
    d = np.asarray(c["support"], dtype=float)
    return float(np.mean(d < c["snap_deg"] / 2)) if len(d) else 1.0


def decide(rec: dict, tf: float, tm: float, wall_ok=lambda c: True):
    """The errors of the candidate ``accepted_priors`` keeps at tolerances ``tf`` / ``tm``
    when a layout candidate must also pass ``wall_ok``."""
    kf, kw = rec["offered"]
    for name in ("both", "floor", "wall"):
        c = rec["cands"].get(name)
        if c is None:
            continue
        if not c["moved"]:
            return c["err"]
        f, w = kf and name != "wall", kw and name != "floor"
        tol = min(t for t, on in ((tf, f), (tm, w)) if on)
        if c["g"] <= tol + 1e-9 and (not w or wall_ok(c)):
            return c["err"]
    return rec["free"]


RULES = {
    "default (1.0 / 0.05)": lambda r: decide(r, 1.0, 0.05),
    **{f"+ sign test p >= {a}": (lambda r, a=a: decide(
        r, 1.0, 0.05, lambda c: "support" not in c or sign_p(c["support"]) >= a))
       for a in (0.01, 0.05, 0.2)},
    **{f"+ share nearer snap >= {s}": (lambda r, s=s: decide(
        r, 1.0, 0.05, lambda c: "support" not in c or _share(c) >= s)) for s in (0.4, 0.5)},
    **{f"ratio {tf} / {tm}": (lambda r, tf=tf, tm=tm: decide(r, tf, tm))
       for tf, tm in ((0.1, 0.05), (0.3, 0.05), (1.0, 0.02), (1.0, 0.1))},
    "oracle": None,
}


def rules(paths: list[str]) -> None:
    videos = [json.loads(line) for p in paths for line in Path(p).read_text().splitlines()]
    offered = [(r, tid) for v in videos for r, tid in _offered(v)]
    print(f"{len(videos)} videos, {len(offered)} offered true objects; right now "
          f"{sum(_ok(r['final'].get(t)) for r, t in offered)}, free "
          f"{sum(_ok(r['free'].get(t)) for r, t in offered)}")
    for name, rule in RULES.items():
        moves = Counter()
        for r, t in offered:
            now = _ok(r["final"].get(t))
            new = (_ok(r["free"].get(t)) or any(_ok(c["err"].get(t)) for c in
                                                r["cands"].values())) if rule is None \
                else _ok(rule(r).get(t))
            moves[int(new) - int(now)] += 1
        print(f"  {name:28s} +{moves[1]:3d} -{moves[-1]:3d}  net {moves[1] - moves[-1]:+d}")


def _offered(video: dict):
    """(record, GT id) of each offered F object whose detections are mostly a GT object's."""
    objs = {_sig(o["keys"]): o for o in video["rows"]["F"]["objects"]}
    for r in video["rows"]["F"]["recs"]:
        o = objs.get(_sig(r["keys"]))
        if o is not None and max(o["own"], key=o["own"].get) != "None":
            yield r, max(o["own"], key=o["own"].get)


def main(argv: list[str]) -> None:
    if argv[0] == "record":
        over: dict = {}
        for s in (a.split("=", 1) for a in argv[6:] if a != "--set"):
            sec, name = s[0].split(".")
            over.setdefault(sec, {})[name] = json.loads(s[1])
        record(argv[1], argv[2], int(argv[3]), int(argv[4]), argv[5], over)
    elif argv[0] == "rules":
        rules(argv[1:])
    else:
        report(argv[1:])


if __name__ == "__main__":
    main(sys.argv[1:])
