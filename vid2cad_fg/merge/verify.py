"""Merge-and-verify: join fragments of one object that the 3D gates of :mod:`.cluster` miss.

A fragment seen in a few frames has a poor depth and scale, so two fragments of one object can
lie a metre apart in 3D and still be one object. The 2D boxes are what the network gets right,
so the test is made in the image: solve the two fragments as one object, and keep the join
when that one object reprojects onto the detected boxes of *each* fragment about as well as
the fragment's own solution does. Fragments detected in the same frame are never joined (one
detector does not see one object twice in a frame).

On 100 ``mask2cad`` videos (seeds 0-99; a track belongs to the ground-truth object most of
its detections came from), among the first candidate pairs within 2 box half-diagonals, the
fragments of one object lost a median of 0.02 box IoU to the joint solution (90th percentile
0.10) and the fragments of two objects a median of 0.35 (10th percentile 0.12). Within 1.5
half-diagonals and a drop of 0.1, 71 of the 86 same-object pairs and 1 of the 30 others pass.
In real Scan2CAD rooms under ``harsh`` noise, 5 of 6 unjoined same-object pairs passed the IoU
test but lay 1.6-3.4 half-diagonals apart, so the default radius is 3 (configs/default.yaml).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..associate.boxes import row_iou
from ..core.config import defaults
from ..graph.factors.box import box_residual
from ..graph.problem import ObjectProblem
from ..graph.solve import ObjectResult

USABLE = ("converged", "max-iterations")
"""Statuses of a joint solution that may replace its parts."""


@dataclass(frozen=True)
class VerifyGates:
    """Which pairs are tried and which joins are kept.

    Attributes:
        radius: a same-class pair is tried when its box centres are within this many times
            the mean of the two boxes' half-diagonals (so the gate grows with the objects).
        max_drop: a join is kept when, on each fragment's frames, the joint solution's mean
            box IoU is at most this much below that of the fragment's own solution.
    """

    radius: float = defaults("merge")["verify_radius"]
    max_drop: float = defaults("merge")["verify_max_drop"]

    @classmethod
    def from_config(cls, cfg: dict) -> VerifyGates:
        """The ``merge`` section's ``verify_radius`` and ``verify_max_drop``."""
        m = cfg["merge"]
        return cls(radius=float(m["verify_radius"]), max_drop=float(m["verify_max_drop"]))


def projected_boxes(problem: ObjectProblem, result: ObjectResult, near: float) -> np.ndarray:
    """(N, 4) pixel boxes ``x0, y0, x1, y1`` of ``result``'s CAD vertex set in the problem's N
    frames, clipped to the images (vertices nearer than ``near`` metres are clamped to it)."""
    return boxes_in(problem, result, problem, near)[0]


def boxes_in(problem: ObjectProblem, result: ObjectResult, other: ObjectProblem,
             near: float) -> tuple[np.ndarray, np.ndarray]:
    """(N, 4) pixel boxes of ``result`` (the solution of ``problem``) projected into the N
    frames of ``other``, clipped to the images, and (N,) bool: its centre lies in front of the
    camera by more than ``near``."""
    zero = np.zeros_like(other.boxes)
    side, _ = box_residual(result.R, result.centre, np.log(result.s), problem.verts, other.K,
                           other.T_cw, zero, np.ones_like(zero), near, jacobians=False)
    boxes = np.clip(side.reshape(-1, 4), 0.0, np.tile(other.size, 2))
    depth = other.T_cw[:, 2, :3] @ result.centre + other.T_cw[:, 2, 3]
    return boxes, depth > near


def mean_iou(problem: ObjectProblem, result: ObjectResult, near: float,
             rows: np.ndarray | None = None) -> float:
    """Mean IoU of projected and detected boxes over the frame rows ``rows`` (default: all)."""
    proj = projected_boxes(problem, result, near)
    rows = np.arange(problem.n) if rows is None else np.asarray(rows, dtype=int)
    if not rows.size:
        return 0.0
    return float(np.mean(row_iou(proj[rows], problem.boxes[rows])))


def half_diagonal(problem: ObjectProblem, result: ObjectResult) -> float:
    """Half the diagonal (metres) of the object's scaled CAD box."""
    extent = problem.verts.max(axis=0) - problem.verts.min(axis=0)
    return 0.5 * float(np.linalg.norm(extent * result.s))


def candidate_pairs(problems: list[ObjectProblem], results: list[ObjectResult],
                    gates: VerifyGates) -> list[tuple[int, int]]:
    """Index pairs ``(i, j)``, ``i < j``: same class, no shared frame, centres within the
    radius gate; nearest (relative to the gate) first."""
    index = PairIndex(problems, results, gates)
    return [(i, j) for _, i, j in sorted(index.pairs_among(range(len(problems))))]


class PairIndex:
    """The radius-gated candidate pairs of :func:`candidate_pairs`, found through a k-d tree
    per class instead of testing every pair (the gate tests run only on pairs that the tree
    finds within the largest reach of their class).

    Objects are addressed by integer keys (list positions, or the stable tags of
    :func:`verified_merges`); :meth:`add` registers one.
    """

    def __init__(self, problems: list[ObjectProblem], results: list[ObjectResult],
                 gates: VerifyGates, keys: list[int] | None = None):
        self.gates = gates
        self.items: dict[int, tuple[ObjectProblem, ObjectResult, float, frozenset]] = {}
        self.by_class: dict[str, dict[int, None]] = {}     # class -> its keys, in added order
        for k, (p, r) in zip(keys if keys is not None else range(len(problems)),
                             zip(problems, results)):
            self.add(k, p, r)

    def add(self, key: int, problem: ObjectProblem, result: ObjectResult) -> None:
        """Register object ``key``."""
        self.items[key] = (problem, result, half_diagonal(problem, result),
                           frozenset(problem.frames.tolist()))
        self.by_class.setdefault(problem.cls, {})[key] = None

    def remove(self, key: int) -> None:
        """Forget object ``key``."""
        del self.by_class[self.items.pop(key)[0].cls][key]

    def ratio(self, i: int, j: int) -> float | None:
        """Centre distance over the radius gate of the pair, if it is a candidate, else None."""
        a, ra, ha, fa = self.items[i]
        b, rb, hb, fb = self.items[j]
        if a.cls != b.cls or not fa.isdisjoint(fb):
            return None
        d = float(np.linalg.norm(ra.centre - rb.centre))
        reach = self.gates.radius * 0.5 * (ha + hb)
        return d / reach if d <= reach else None

    def pairs_among(self, keys) -> list[tuple[float, int, int]]:
        """``(ratio, i, j)``, ``i < j``, of every candidate pair among ``keys``."""
        from scipy.spatial import cKDTree

        by_class: dict[str, list[int]] = {}
        for k in keys:
            by_class.setdefault(self.items[k][0].cls, []).append(k)
        out = []
        for members in by_class.values():
            if len(members) < 2:
                continue
            centres = np.array([self.items[k][1].centre for k in members])
            if not np.all(np.isfinite(centres)):
                out += self._brute(members)
                continue
            reach = self.gates.radius * max(self.items[k][2] for k in members)
            for a, b in cKDTree(centres).query_pairs(reach * (1 + 1e-9) + 1e-12):
                i, j = sorted((members[a], members[b]))
                if (ratio := self.ratio(i, j)) is not None:
                    out.append((ratio, i, j))
        return out

    def pairs_with(self, key: int) -> list[tuple[float, int, int]]:
        """``(ratio, i, j)``, ``i < j``, of every candidate pair of ``key`` with the others
        (only those of its class are tested: a pair of two classes is never one)."""
        out = []
        for other in self.by_class[self.items[key][0].cls]:
            if other != key:
                i, j = sorted((key, other))
                if (ratio := self.ratio(i, j)) is not None:
                    out.append((ratio, i, j))
        return out

    def _brute(self, members: list[int]) -> list[tuple[float, int, int]]:
        out = []
        for x, i in enumerate(members):
            for j in members[x + 1:]:
                a, b = sorted((i, j))
                if (ratio := self.ratio(a, b)) is not None:
                    out.append((ratio, a, b))
        return out


def join_explains(joint: ObjectProblem, result: ObjectResult,
                  parts: list[tuple[ObjectProblem, ObjectResult]], gates: VerifyGates,
                  near: float) -> bool:
    """True if ``result``, the solution of ``joint``, fits the frames of every
    ``(fragment problem, its own result)`` in ``parts`` within ``gates.max_drop``."""
    if result.status not in USABLE:
        return False
    for part, own in parts:
        rows = np.flatnonzero(np.isin(joint.frames, part.frames))
        if mean_iou(joint, result, near, rows) < mean_iou(part, own, near) - gates.max_drop:
            return False
    return True


Build = Callable[[list], ObjectProblem]
Solve = Callable[[ObjectProblem], ObjectResult]


def verified_merges(problems: list[ObjectProblem], results: list[ObjectResult],
                    build: Build, solve: Solve, gates: VerifyGates, near: float,
                    solve_many: SolveMany | None = None, width: int | Callable[[], int] = 1
                    ) -> tuple[list[ObjectProblem], list[ObjectResult]]:
    """Join candidate pairs whose joint solution explains both, until no pair is left.

    ``build(observations)`` makes the problem of a list of ``(frame, camera, detection)``;
    ``solve(problem)`` solves it. Each pair is tried once, nearest (relative to its gate)
    first; a joined object replaces its two parts (at the end of the lists) and may be joined
    again. The candidate pairs are found once through a spatial index and kept in a heap:
    a join only removes the pairs of its parts and adds those of the joined object.

    With ``width`` > 1 workers (an int, or a function asked before each batch) and
    ``solve_many`` (which solves a list of problems, e.g. in a process pool), the joint
    problems of the next :data:`PER_WORKER` x ``width`` pairs in the heap with disjoint live
    parts are solved together ahead of their turn (:class:`JointCache`); the pairs are still
    decided one by one in heap order, so the result is the same as with ``width`` 1.
    """
    import heapq

    tags = list(range(len(problems)))          # stable identities, in list order
    live = {t: (p, r) for t, p, r in zip(tags, problems, results)}
    index = PairIndex(problems, results, gates, tags)
    heap = index.pairs_among(tags)
    heapq.heapify(heap)
    joints = JointCache(live, build, solve, solve_many, width)
    next_tag = len(tags)
    while heap:
        _, i, j = heapq.heappop(heap)
        if i not in live or j not in live:
            continue
        (pi, ri), (pj, rj) = live[i], live[j]
        joint, result = joints.get(i, j, heap)
        if not join_explains(joint, result, [(pi, ri), (pj, rj)], gates, near):
            continue
        for k in (i, j):
            del live[k]
            index.remove(k)
        live[next_tag] = (joint, result)
        index.add(next_tag, joint, result)
        for pair in index.pairs_with(next_tag):
            heapq.heappush(heap, pair)
        next_tag += 1
    order = sorted(live)
    return [live[t][0] for t in order], [live[t][1] for t in order]


SolveMany = Callable[[list[ObjectProblem]], list[ObjectResult]]
LOOKAHEAD = 4
""":class:`JointCache` looks this many times its batch size entries ahead in the heap."""
PER_WORKER = 4
"""Pairs a batch of :class:`JointCache` gives each of ``width`` workers: one pool round trip
then serves several decisions, and a worker that finishes a short solve takes the next pair
instead of waiting for the longest one. On 200 objects x 500 frames (1,095 fragments, 467
joins of 727 pairs decided, 2 workers) 4 per worker make 144 pool round trips instead of
391, for 6 pairs solved ahead in vain (1 pair per worker: 1; 16 per worker: 103 round trips,
98 in vain); the joins are the same whatever the batch."""


class JointCache:
    """The joint problem and solution of candidate pairs ``(i, j)`` of :func:`verified_merges`
    (tags of ``live``, whose objects never change), solved ahead in batches of ``width``.

    A pair's joint problem depends only on its two parts, so a solution computed ahead is the
    one the pair would get in its turn; one whose part is joined to another first is wasted
    (the batch therefore takes pairs with disjoint parts).
    """

    def __init__(self, live: dict, build: Build, solve: Solve, solve_many: SolveMany | None,
                 width: int | Callable[[], int]):
        self.live, self.build, self.solve = live, build, solve
        self.solve_many = solve_many
        self._width = width
        self.done: dict[tuple[int, int], tuple[ObjectProblem, ObjectResult]] = {}

    @property
    def width(self) -> int:
        """Pairs per batch now: :data:`PER_WORKER` times the workers that ``width`` says
        there are, or 1 (in-process: without ``solve_many``, or ``width`` 1)."""
        if self.solve_many is None:
            return 1
        workers = max(1, int(self._width() if callable(self._width) else self._width))
        return 1 if workers == 1 else PER_WORKER * workers

    def joint(self, i: int, j: int) -> ObjectProblem:
        """The problem of parts ``i`` and ``j`` as one object."""
        (pi, _), (pj, _) = self.live[i], self.live[j]
        return self.build(sorted(pi.observations + pj.observations, key=lambda o: o[0]))

    def get(self, i: int, j: int, heap: list) -> tuple[ObjectProblem, ObjectResult]:
        """The joint problem and solution of the live pair ``(i, j)``; on a miss, solved
        with the next pairs of ``heap`` (a heap of ``(ratio, i, j)``)."""
        if (i, j) in self.done:
            return self.done.pop((i, j))
        width = self.width
        if width == 1:
            joint = self.joint(i, j)
            return joint, self.solve(joint)
        self.done = {k: v for k, v in self.done.items() if k[0] in self.live and k[1] in self.live}
        pairs = [(i, j)] + self._ahead(heap, {i, j}, width)
        problems = [self.joint(a, b) for a, b in pairs]
        for pair, joint, result in zip(pairs, problems, self.solve_many(problems)):
            self.done[pair] = (joint, result)
        return self.done.pop((i, j))

    def _ahead(self, heap: list, used: set[int], width: int) -> list[tuple[int, int]]:
        import heapq

        out = []
        for _, a, b in heapq.nsmallest(LOOKAHEAD * width, heap):
            if len(out) >= width - 1:
                break
            if (a in self.live and b in self.live and (a, b) not in self.done
                    and a not in used and b not in used):
                out.append((a, b))
                used |= {a, b}
        return out
