"""The scene-prior pass of method fg: the floor and the walls, from a first solve.

After every object is solved on its own, the objects together say which way is up
(:func:`.floor.estimate_up`), where the floor is (:mod:`.floor`) and how the room's walls
are turned (:mod:`.manhattan`). Each object that these priors concern is then solved again
from its first solution, with the support prior (:mod:`.factors.floor`) and / or the layout
prior (:mod:`.factors.manhattan`). Neither is a term of the paper; ``configs/paper.yaml``
turns both off.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import fields, replace

import numpy as np

from ...core.config import merge
from ..problem import ObjectProblem
from ..solve import ObjectResult, data_cost, solve_object
from .floor_plane import bottom_height, estimate_up, weighted_median
from .walls import estimate_layout, horizontal_basis, nearest_direction, offset, yaws

log = logging.getLogger(__name__)

MIN_HORIZONTAL = 0.9    # an object's x axis must be this horizontal (|cos tilt|) to vote
COST_SLACK = 1e-9       # absolute slack of the acceptance test (a noise-free object's data
                        #   cost is ~0 at its own solution)


def scene_prior_pass(problems: list[ObjectProblem], results: list[ObjectResult],
                     cfg: dict, map_fn: Callable[[Callable, list], list] | None = None
                     ) -> tuple[list[ObjectProblem], list[ObjectResult]]:
    """Re-solve the objects that stand on the floor or along the walls with those priors.

    An object is offered ``ObjectProblem.floor`` and / or ``ObjectProblem.layout`` (see
    :func:`floor_targets`, :func:`layout_targets`), and is re-solved from its first solution
    to ``floor.relative_error_tol`` unless it already satisfies them; it keeps a prior only
    when its own data accept the constrained solution (:func:`accepted_priors`;
    ``floor.max_cost_increase``, ``manhattan.max_cost_increase``). Nothing changes when
    the objects do not agree on up (``floor.max_up_deg``). The objects are independent:
    ``map_fn(fn, args_list)`` runs ``fn`` on each argument tuple (e.g. in a process pool;
    default: one after another).
    """
    fl, mh = cfg["floor"], cfg["manhattan"]
    if not problems or not (fl["enabled"] or mh["enabled"]):
        return problems, results
    weights = np.array([p.n for p in problems], dtype=float)
    up = estimate_up(np.stack([r.R for r in results]), weights, float(fl["max_up_deg"]))
    if up is None:
        return problems, results
    floors = floor_targets(problems, results, fl, up) if fl["enabled"] else {}
    walls = layout_targets(problems, results, mh, up) if mh["enabled"] else {}
    problems, results = list(problems), list(results)
    quick = merge(cfg, {"solver": {"relative_error_tol": fl["relative_error_tol"]}})
    tol = (float(fl["max_cost_increase"]), float(mh["max_cost_increase"]))
    todo, tasks = sorted(set(floors) | set(walls)), []
    for i in todo:
        height, move_f = floors.get(i, (None, False))
        direction, move_w = walls.get(i, (None, False))
        floor = None if height is None else ((up, height), move_f)
        wall = None if direction is None else ((direction, up), move_w)
        tasks.append((problems[i], results[i], floor, wall, quick, tol))
    chosen = (map_fn or (lambda fn, ts: [fn(t) for t in ts]))(_accepted, tasks)
    for i, (changes, res) in zip(todo, chosen):
        problems[i] = replace(problems[i], **changes)
        results[i] = results[i] if res is None else res
    return problems, results


def _accepted(args: tuple) -> tuple[dict, ObjectResult | None]:
    """:func:`accepted_priors` of one argument tuple, as the fields of the problem it
    changed (``floor``, ``layout``, ...: those not the very objects it was given) and its
    result (None: unchanged), so that a pool ships back no whole problem."""
    problem, free = args[0], args[1]
    kept, res = accepted_priors(*args)
    changes = {f.name: getattr(kept, f.name) for f in fields(kept)
               if getattr(kept, f.name) is not getattr(problem, f.name)}
    return changes, None if res is free else res


Prior = tuple[tuple, bool] | None
"""A prior for one object: (its ``ObjectProblem.floor`` / ``layout`` value, re-solve?)."""


def accepted_priors(problem: ObjectProblem, free: ObjectResult, floor: Prior, wall: Prior,
                    cfg: dict, tol: tuple[float, float]) -> tuple[ObjectProblem, ObjectResult]:
    """The object with the priors its own data accept, and its solution under them.

    The priors are hypotheses: both together, else each alone, are tried (re-solved from
    the unconstrained solution ``free`` where they move it), and the first whose solution
    costs the data terms (:func:`.solve.data_cost`) at most a fraction more than ``free``
    does is kept: ``tol`` = (floor, layout) fractions, the smaller for both together. None
    accepted: the object keeps ``free`` and no prior flag.
    """
    plain = replace(problem, floor=None, layout=None, priors_solved=True)
    ref = None
    for f, w in _candidates(floor, wall):
        cand = replace(plain, floor=None if f is None else f[0],
                       layout=None if w is None else w[0])
        if not any(p is not None and p[1] for p in (f, w)):     # already satisfied:
            return replace(cand, priors_solved=False), free       #   nothing moves
        res = solve_object(cand, cfg, start=free)
        ref = data_cost(plain, cfg, free) if ref is None else ref
        limit = min(t for t, p in zip(tol, (f, w)) if p is not None)
        if data_cost(plain, cfg, res) <= (1.0 + limit) * ref + COST_SLACK:
            return cand, res
        log.debug("object %s: prior rejected by its data", problem.cls)
    return plain, free


def _candidates(floor: Prior, wall: Prior) -> list[tuple[Prior, Prior]]:
    """Both priors, then each alone (floor first), of those given."""
    if floor is not None and wall is not None:
        return [(floor, wall), (floor, None), (None, wall)]
    return [(floor, wall)]


def floor_targets(problems: list[ObjectProblem], results: list[ObjectResult], fl: dict,
                  up: np.ndarray) -> dict[int, tuple[float, bool]]:
    """``{object index: (floor height, re-solve?)}`` for the objects on the floor.

    The floor is the detection-weighted median base height of the ``floor.classes``
    objects (at least ``floor.min_objects`` of them). Those whose base lies within
    ``floor.tolerance`` of it get it; those already within ``floor.min_offset`` need no
    re-solve for it.
    """
    on = [i for i, p in enumerate(problems) if p.cls in fl["classes"]]
    if len(on) < max(1, int(fl["min_objects"])):
        return {}
    h = np.array([bottom_height(results[i].R, results[i].centre, results[i].s,
                                problems[i].verts, up) for i in on])
    floor = weighted_median(h, np.array([problems[i].n for i in on], dtype=float))
    log.debug("floor at %.3f m along up %s", floor, np.round(up, 3))
    return {i: (floor, abs(hi - floor) > float(fl["min_offset"]))
            for i, hi in zip(on, h) if abs(hi - floor) <= float(fl["tolerance"])}


def layout_targets(problems: list[ObjectProblem], results: list[ObjectResult], mh: dict,
                   up: np.ndarray) -> dict[int, tuple[np.ndarray, bool]]:
    """``{object index: ((3,) wall direction, re-solve?)}`` for the objects along the walls.

    The room's yaw comes from the upright ``manhattan.classes`` objects (at least
    ``manhattan.min_objects``), weighted by detections, when they agree to
    ``manhattan.min_coherence``. Each of them within ``manhattan.tolerance_deg`` of a wall
    direction gets the nearest one; those already within ``manhattan.min_offset_deg`` need
    no re-solve for it.
    """
    on = [i for i, p in enumerate(problems) if p.cls in mh["classes"]]
    if len(on) < max(1, int(mh["min_objects"])):
        return {}
    basis = horizontal_basis(up)
    theta, horizontal = yaws(np.stack([results[i].R for i in on]), basis)
    upright = horizontal >= MIN_HORIZONTAL
    w = np.array([problems[i].n for i in on], dtype=float) * upright
    room = estimate_layout(theta, w, float(mh["min_coherence"]))
    if room is None:
        return {}
    log.debug("room turned by %.1f deg", np.degrees(room))
    off = np.abs(offset(theta, room))
    tol, still = np.radians(float(mh["tolerance_deg"])), np.radians(float(mh["min_offset_deg"]))
    return {i: (nearest_direction(float(th), room, basis), bool(o > still))
            for i, th, o, ok in zip(on, theta, off, upright) if ok and o <= tol}
