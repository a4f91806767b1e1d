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

from ..graph.problem import ObjectProblem
from ..graph.solve import ObjectResult
from .boxes import row_iou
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
    move into each (object, frame), the one with the higher gain."""
    best: dict[tuple[int, int], Move] = {}
    for i, p in enumerate(problems):
        own = row_iou(projected_boxes(p, results[i], near), p.boxes)
        for j, q in enumerate(problems):
            if j == i:
                continue
            boxes, front = boxes_in(q, results[j], p, near)
            gain = np.where(front & ~np.isin(p.frames, q.frames),
                            row_iou(boxes, p.boxes) - own, -np.inf)
            for k in np.flatnonzero(gain >= margin):
                move = Move(i, int(k), j, float(gain[k]))
                if best.get((i, k), move).gain <= move.gain:
                    best[(i, k)] = move
    into: dict[tuple[int, int], Move] = {}
    for move in best.values():
        key = (move.dst, int(problems[move.src].frames[move.row]))
        if into.get(key, move).gain <= move.gain:
            into[key] = move
    return sorted(into.values(), key=lambda m: (m.src, m.row))


def reassigned(problems: list[ObjectProblem], results: list[ObjectResult], build: Build,
               solve: Solve, margin: float,
               near: float) -> tuple[list[ObjectProblem], list[ObjectResult]]:
    """Apply :func:`proposed_moves` once and re-solve the objects that changed.

    ``build(observations)`` makes the problem of a list of ``(frame, camera, detection)``;
    ``solve(problem)`` solves it. An object left with no detection is dropped.
    """
    moves = proposed_moves(problems, results, margin, near)
    if not moves:
        return list(problems), list(results)
    obs = [list(p.observations) for p in problems]
    gone = {(m.src, m.row) for m in moves}
    for m in moves:
        obs[m.dst].append(problems[m.src].observations[m.row])
    changed = {m.src for m in moves} | {m.dst for m in moves}
    out_p, out_r = [], []
    for i, p in enumerate(problems):
        if i not in changed:
            out_p.append(p)
            out_r.append(results[i])
            continue
        keep = [o for k, o in enumerate(obs[i]) if (i, k) not in gone]
        if keep:
            new = build(sorted(keep, key=lambda o: o[0]))
            out_p.append(new)
            out_r.append(solve(new))
    return out_p, out_r
