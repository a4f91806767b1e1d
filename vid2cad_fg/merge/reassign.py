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
from .verify import projected_boxes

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
               solve_many: Callable[[list[ObjectProblem]], list[ObjectResult]] | None = None
               ) -> tuple[list[ObjectProblem], list[ObjectResult]]:
    """Apply :func:`proposed_moves` once and re-solve the objects that changed.

    ``build(observations)`` makes the problem of a list of ``(frame, camera, detection)``;
    ``solve(problem)`` solves it; ``solve_many(problems)``, if given, solves the changed
    objects together instead (e.g. in a process pool). An object left with no detection is
    dropped.
    """
    moves = proposed_moves(problems, results, margin, near)
    if not moves:
        return list(problems), list(results)
    obs = [list(p.observations) for p in problems]
    gone = {(m.src, m.row) for m in moves}
    for m in moves:
        obs[m.dst].append(problems[m.src].observations[m.row])
    changed = {m.src for m in moves} | {m.dst for m in moves}
    out_p, out_r, new = [], [], []
    for i, p in enumerate(problems):
        if i not in changed:
            out_p.append(p)
            out_r.append(results[i])
            continue
        keep = [o for k, o in enumerate(obs[i]) if (i, k) not in gone]
        if keep:
            new.append(len(out_p))
            out_p.append(build(sorted(keep, key=lambda o: o[0])))
            out_r.append(None)
    solved = (solve_many or (lambda ps: [solve(q) for q in ps]))([out_p[k] for k in new])
    for k, r in zip(new, solved):
        out_r[k] = r
    return out_p, out_r
