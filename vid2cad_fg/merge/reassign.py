"""Reassignment: move a detection to the solved object that explains its box much better.

The tracker links a detection of a neighbouring object into a track now and then (2.2 % of
the tracked detections in real Scan2CAD rooms on ``mask2cad``). Such a detection pulls its
object's solution, so its box fits neither object's solution well, but it fits the
neighbour's better than its own. After merging, each detection's box is compared with the
projection of every other solved object that has no detection in that frame. A detection
whose box overlaps another object's projection by at least ``margin`` IoU more than its own
object's projection moves to that object, and the objects that changed are solved again.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..associate.boxes import row_iou
from ..graph.factors.box import box_residual
from ..graph.problem import ObjectProblem
from ..graph.solve import ObjectResult
from .verify import boxes_in, projected_boxes

Build = Callable[[list], ObjectProblem]
Solve = Callable[[ObjectProblem], ObjectResult]


@dataclass(frozen=True)
class Move:
    """One detection's move: row ``row`` of object ``src`` goes to object ``dst``."""

    src: int
    row: int
    dst: int
    gain: float


def proposed_moves(problems: list[ObjectProblem], results: list[ObjectResult], margin: float,
                   near: float) -> list[Move]:
    """The best move of each detection whose gain in IoU is at least ``margin``; at most one
    move into each (object, frame), the one with the higher gain.

    Each solved object is projected once into every frame of the video (:class:`Views`), and
    each object's detections are compared with all those projections at once: linear in
    objects x frames, where comparing every pair of objects projected anew was quadratic.
    Ties go as they did pair by pair: to the later object.
    """
    if not problems:
        return []
    views = Views(problems, results, near)
    best: list[Move] = []
    for i, p in enumerate(problems):
        best += _best_moves(i, p, results[i], views, margin, near)
    into: dict[tuple[int, int], Move] = {}
    for move in best:
        key = (move.dst, int(problems[move.src].frames[move.row]))
        if into.get(key, move).gain <= move.gain:
            into[key] = move
    return sorted(into.values(), key=lambda m: (m.src, m.row))


class Views:
    """Every solved object's projected box in every frame of the video.

    Attributes:
        pos: frame ``index`` -> column. boxes: (J, F, 4) pixel boxes of the J objects in the
        F frames, clipped to the images. front: (J, F) the centre lies in front of the camera
        by more than ``near``. seen: (J, F) the object has a detection in the frame.
    """

    def __init__(self, problems: list[ObjectProblem], results: list[ObjectResult],
                 near: float):
        table: dict[int, tuple] = {}
        for p in problems:
            for k, f in enumerate(p.frames.tolist()):
                table.setdefault(f, (p.K[k], p.T_cw[k], p.size[k]))
        frames = sorted(table)
        self.pos = {f: c for c, f in enumerate(frames)}
        K = np.stack([table[f][0] for f in frames])
        T = np.stack([table[f][1] for f in frames])
        size = np.stack([table[f][2] for f in frames])
        zero = np.zeros((len(frames), 4))
        boxes, front = [], []
        for p, r in zip(problems, results):
            side, _ = box_residual(r.R, r.centre, np.log(r.s), p.verts, K, T, zero,
                                   np.ones_like(zero), near, jacobians=False)
            boxes.append(np.clip(side.reshape(-1, 4), 0.0, np.tile(size, 2)))
            front.append(T[:, 2, :3] @ r.centre + T[:, 2, 3] > near)
        self.boxes, self.front = np.stack(boxes), np.stack(front)
        self.seen = np.zeros(self.front.shape, dtype=bool)
        for j, p in enumerate(problems):
            self.seen[j, [self.pos[f] for f in p.frames.tolist()]] = True


def _best_moves(i: int, p: ObjectProblem, result: ObjectResult, views: Views, margin: float,
                near: float) -> list[Move]:
    """The best move of each detection of object ``i`` with a gain of at least ``margin``,
    in the order the pairwise search found them (by first qualifying object, then row)."""
    own = row_iou(projected_boxes(p, result, near), p.boxes)
    cols = np.array([views.pos[f] for f in p.frames.tolist()])
    J, N = len(views.boxes), p.n
    iou = row_iou(views.boxes[:, cols].reshape(-1, 4), np.tile(p.boxes, (J, 1))).reshape(J, N)
    ok = views.front[:, cols] & ~views.seen[:, cols]
    ok[i] = False
    gain = np.where(ok, iou - own, -np.inf)
    qualifies = gain >= margin
    rows = np.flatnonzero(qualifies.any(axis=0))
    if not rows.size:
        return []
    first = qualifies[:, rows].argmax(axis=0)
    g = np.where(qualifies[:, rows], gain[:, rows], -np.inf)
    last_best = J - 1 - (g[::-1] == g.max(axis=0)).argmax(axis=0)
    order = np.lexsort((rows, first))
    return [Move(i, int(rows[o]), int(last_best[o]), float(g[last_best[o], o])) for o in order]


def reassigned(problems: list[ObjectProblem], results: list[ObjectResult], build: Build,
               solve: Solve, margin: float, near: float,
               solve_many: Callable[[list[ObjectProblem]], list[ObjectResult]] | None = None,
               max_drop: float | None = None) -> tuple[list[ObjectProblem], list[ObjectResult]]:
    """Apply :func:`proposed_moves` once and re-solve the objects that changed.

    ``build(observations)`` makes the problem of a list of ``(frame, camera, detection)``;
    ``solve(problem)`` solves it; ``solve_many(problems)``, if given, solves the changed
    objects together instead (e.g. in a process pool). An object left with no detection is
    dropped. With ``max_drop``, a receiving object must keep explaining its own detections:
    when its re-solved projection's mean box IoU with the detections it had drops by more than
    ``max_drop``, the moves into it are undone and the rest applied again (one more solve of
    the objects whose detections that changes).
    """
    moves = proposed_moves(problems, results, margin, near)
    solved: dict[tuple, ObjectResult] = {}
    out_p, out_r, dst_of = _apply(problems, results, moves, build, solve, solve_many, solved)
    if max_drop is None:
        return out_p, out_r
    gave = {m.src: set() for m in moves}
    for m in moves:
        gave[m.src].add(m.row)
    bad = {d for d, k in dst_of.items()
           if _own_drop(problems[d], results[d], out_p[k], out_r[k], near,
                        gave.get(d, set())) > max_drop}
    if not bad:
        return out_p, out_r
    moves = [m for m in moves if m.dst not in bad]
    out_p, out_r, _ = _apply(problems, results, moves, build, solve, solve_many, solved)
    return out_p, out_r


def _apply(problems: list[ObjectProblem], results: list[ObjectResult], moves: list[Move],
           build: Build, solve: Solve,
           solve_many: Callable[[list[ObjectProblem]], list[ObjectResult]] | None,
           solved: dict[tuple[int, ...], ObjectResult]
           ) -> tuple[list[ObjectProblem], list[ObjectResult], dict[int, int]]:
    """The objects after ``moves``, the changed ones re-solved (``solved`` caches solutions by
    their detections' keys across calls), and each receiving object's position in them."""
    obs = [list(p.observations) for p in problems]
    gone = {(m.src, m.row) for m in moves}
    for m in moves:
        obs[m.dst].append(problems[m.src].observations[m.row])
    changed = {m.src for m in moves} | {m.dst for m in moves}
    out_p, out_r, keys, dst_of = [], [], {}, {}
    for i, p in enumerate(problems):
        if i not in changed:
            out_p.append(p)
            out_r.append(results[i])
            continue
        keep = sorted((o for k, o in enumerate(obs[i]) if (i, k) not in gone),
                      key=lambda o: o[0])
        if keep:
            at = dst_of[i] = len(out_p)
            keys[at] = tuple(id(o) for o in keep)
            out_p.append(build(keep))
            out_r.append(solved.get(keys[at]))
    todo = [k for k in keys if out_r[k] is None]
    if todo:
        many = solve_many or (lambda ps: [solve(q) for q in ps])
        for k, r in zip(todo, many([out_p[k] for k in todo])):
            out_r[k] = solved[keys[k]] = r
    dsts = {m.dst for m in moves}
    return out_p, out_r, {d: k for d, k in dst_of.items() if d in dsts}


def _own_drop(before: ObjectProblem, before_r: ObjectResult, after: ObjectProblem,
              after_r: ObjectResult, near: float, gave: set[int]) -> float:
    """How much the mean box IoU of ``before``'s own detections that it keeps (all rows but
    ``gave``, those it gave away) falls from its solution ``before_r`` to ``after_r`` (the
    solution of ``after``, which holds them and the detections it received)."""
    keep = np.array([k not in gave for k in range(before.n)])
    own = row_iou(projected_boxes(before, before_r, near), before.boxes)
    new = row_iou(boxes_in(after, after_r, before, near)[0], before.boxes)
    return float(np.mean(own[keep]) - np.mean(new[keep])) if keep.any() else 0.0
