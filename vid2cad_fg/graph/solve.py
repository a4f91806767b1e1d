"""Build and solve the factor graph of one object (paper eq. 10 with robust noise).

Variables: R (Rot3, CAD -> world), the box centre t (Point3), log s (Vector3), and in the
faithful ``paper`` mode the per-frame kappa_i (Vector2) and u_i (Vector1, beta_i = 0.1 + e^u).
A problem that carries a floor (``ObjectProblem.floor``) also gets the support prior of
:mod:`.factors.floor`, and one that carries a wall direction (``ObjectProblem.layout``) the
layout prior of :mod:`.factors.manhattan`. A cold solve is repeated from its solution turned
by +-90 degrees about the CAD up where per-frame rotations back the turn
(:func:`yaw_hypotheses`), and the lower cost wins.

The batch solve uses the default keys (:data:`~.factors.base.DEFAULT_KEYS`) and constant
cameras. :func:`add_object_factors` adds the same terms of one object to any graph, under any
:class:`~.factors.base.ObjectKeys` and with the cameras as ``Pose3`` variables if wanted, so
that several objects and cameras can share one graph.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import gtsam
import numpy as np

from ..core.errors import SolverError
from ..core.geometry import matrix_to_quat, rot_y, skew
from .factors.base import (
    CENTRE,
    DEFAULT_KEYS,
    LOGSCALE,
    ROT,
    WEAK_SIGMAS,
    Cameras,
    ObjectKeys,
    camera_keys,
)
from .factors.box import box_factor, box_mask
from .factors.centre import (
    centre_ray_factor,
    centre_rays,
    paper_centre_factors,
    ray_factor,
    reprojection_factors,
)
from .factors.floor import floor_factor
from .factors.manhattan import manhattan_factor
from .factors.rotation import rotation_factor
from .factors.scale import scale_factor
from .init import (
    ROT_TRUNCATION,
    box_depth_centre,
    geometry_status,
    init_rotation,
    init_scale,
    symmetry_distance,
    triangulate,
)
from .problem import ObjectProblem

if TYPE_CHECKING:                      # typing.Self is Python 3.11+
    from typing import Self

log = logging.getLogger(__name__)



@dataclass
class ObjectResult:
    """Solution of one object.

    Attributes:
        R: (3, 3) CAD -> world. centre: (3,) world box centre. s: (3,) scale.
        t: (3,) world position of the CAD origin, ``centre - R diag(s) c``. q: (4,) wxyz.
        status: ``converged``, ``max-iterations`` or a named degenerate case.
        covariance: (9, 9) of (rotation [rad, CAD frame], t [m], s), or None.
    """

    R: np.ndarray
    centre: np.ndarray
    s: np.ndarray
    t: np.ndarray
    q: np.ndarray
    status: str
    cost: float
    initial_cost: float
    iterations: int
    covariance: np.ndarray | None = None


FAILURES = (SolverError, RuntimeError, ValueError, ArithmeticError)
"""What a hostile object (huge coordinates, degenerate geometry) may raise inside GTSAM or
numpy; each becomes status ``numerical-failure`` of that object alone (np.linalg.LinAlgError
is a ValueError)."""


def solve_object(problem: ObjectProblem, cfg: dict, start: ObjectResult | None = None,
                 retry_yaw: bool = False) -> ObjectResult:
    """Initialise from the data (or from ``start``, an earlier solution of the same object),
    build the graph, run Levenberg-Marquardt. A cold solve (and, with ``retry_yaw``, a warm
    one) is repeated from its solution turned by +-90 degrees where the data back the turn.

    Never raises for one bad object: any numerical failure, and any non-finite cost or
    estimate, gives status ``numerical-failure`` with a finite pose (the start, else a
    fallback) so that the rest of the video is solved and written.
    """
    try:
        result = _solve_object(problem, cfg, start, retry_yaw)
    except FAILURES as exc:
        log.warning("object %s (%d detections): %s", problem.cls, problem.n, exc)
        return failed_result(problem, start)
    if not _finite(result):
        log.warning("object %s (%d detections): non-finite cost or estimate", problem.cls,
                    problem.n)
        return failed_result(problem, start)
    return result


def _solve_object(problem: ObjectProblem, cfg: dict, start: ObjectResult | None,
                  retry_yaw: bool = False) -> ObjectResult:
    sol = cfg["solver"]
    symmetry = problem.symmetry if sol["use_symmetry"] else "none"
    origins, dirs = centre_rays(problem.K, problem.T_cw, problem.centres)
    if start is None:
        degenerate, values = initial_values(problem, cfg, origins, dirs, symmetry)
    else:
        degenerate, values = warm_values(problem, cfg, origins, dirs, start)
    graph = build_graph(problem, cfg, origins, dirs, symmetry)
    try:
        run = optimize_lm(graph, values, sol)
        initial_cost = run.initial_cost
        if start is None or retry_yaw:
            run = _try_yaw_hypotheses(problem, graph, run, sol, symmetry)
    except FAILURES as exc:
        log.warning("object %s: %s", problem.cls, exc)
        initial_cost = graph.error(values)
        return _result(problem, values, "numerical-failure", initial_cost, initial_cost, 0, None)
    values, iterations = run
    status = degenerate or ("max-iterations" if iterations >= sol["max_iterations"]
                            else "converged")
    if status == "converged" and _behind_every_camera(problem, values.atPoint3(CENTRE), sol):
        status = "behind-cameras"
    cov = _covariance(graph, values, problem, cfg) if sol["covariance"] else None
    return _result(problem, values, status, run.cost, initial_cost, iterations, cov)


def data_cost(problem: ObjectProblem, cfg: dict, result: ObjectResult) -> float:
    """The cost of ``result`` under the object's multi-view evidence: its graph without the
    floor and layout priors (``problem.floor`` / ``layout`` ignored) and without the scale
    prior, evaluated there. The predicted scales are left out because their error is one
    per-object bias (frames that agree on a scale say nothing about it), which is what the
    floor prior corrects; the centres, boxes and per-frame rotations remain."""
    plain = replace(problem, floor=None, layout=None)
    cfg = {**cfg, "solver": {**cfg["solver"], "use_scale_prior": False}}
    symmetry = problem.symmetry if cfg["solver"]["use_symmetry"] else "none"
    origins, dirs = centre_rays(problem.K, problem.T_cw, problem.centres)
    _, values = warm_values(plain, cfg, origins, dirs, result)
    return float(build_graph(plain, cfg, origins, dirs, symmetry).error(values))


def _finite(r: ObjectResult) -> bool:
    """Whether cost, initial cost and every estimate of ``r`` are finite."""
    arrays = [r.R, r.centre, r.s, r.t, r.q, [r.cost, r.initial_cost]]
    if r.covariance is not None:
        arrays.append(r.covariance)
    return all(np.all(np.isfinite(np.asarray(a, dtype=float))) for a in arrays)


def failed_result(problem: ObjectProblem, start: ObjectResult | None = None) -> ObjectResult:
    """Status ``numerical-failure`` at a finite pose: ``start`` when it is finite, else
    identity rotation, unit scale, the centre one metre in front of the middle camera.
    Cost and initial cost are NaN (written as null)."""
    if start is not None and _finite(start):
        R, centre, s = start.R, start.centre, start.s
    else:
        mid = problem.T_cw[problem.n // 2]
        R, s = np.eye(3), np.ones(3)
        centre = mid[:3, :3].T @ (np.array([0.0, 0.0, 1.0]) - mid[:3, 3])
    t = centre - R @ (s * problem.box_centre)
    if not np.all(np.isfinite(t)):
        centre, t = np.zeros(3), np.zeros(3)
    return ObjectResult(R=R, centre=centre, s=s, t=t, q=matrix_to_quat(R),
                        status="numerical-failure", cost=float("nan"),
                        initial_cost=float("nan"), iterations=0)


def initial_values(problem: ObjectProblem, cfg: dict, origins: np.ndarray, dirs: np.ndarray,
                   symmetry: str,
                   triangulator: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None
                   ) -> tuple[str | None, gtsam.Values]:
    """Degenerate-case name (or None) and the initial Values of every variable;
    ``triangulator``: the centre rays' intersection, ``(N, 3) origins, (N, 3) dirs -> (3,)``
    (default :func:`~vid2cad_fg.core.rays.triangulate`)."""
    sol, deg = cfg["solver"], cfg["degenerate"]
    status = geometry_status(origins, dirs, deg["min_baseline"], deg["min_parallax_deg"])
    R0 = init_rotation(problem, symmetry)
    s_guess = (np.median(problem.scales[problem.has_scale], axis=0)
               if problem.has_scale.any() else np.ones(3))
    t0 = None
    if status is None:
        t0 = (triangulator or triangulate)(origins, dirs)
        if _behind_every_camera(problem, t0, sol):
            status = "behind-cameras"
    if status is not None:
        t0 = box_depth_centre(problem, origins, dirs, s_guess)
    s0 = init_scale(problem, R0, t0, sol["near_clip"])
    values = gtsam.Values()
    insert_object_values(values, R0, t0, s0)
    if sol["centre_term"] == "paper":
        insert_auxiliaries(values, problem, t0, sol["min_depth"])
    return status, values


def warm_values(problem: ObjectProblem, cfg: dict, origins: np.ndarray, dirs: np.ndarray,
                start: ObjectResult) -> tuple[str | None, gtsam.Values]:
    """Degenerate-case name (or None) and Values at an earlier solution ``start``."""
    deg = cfg["degenerate"]
    status = geometry_status(origins, dirs, deg["min_baseline"], deg["min_parallax_deg"])
    if status is None and start.status == "behind-cameras":
        status = start.status
    values = gtsam.Values()
    insert_object_values(values, start.R, start.centre, start.s)
    if cfg["solver"]["centre_term"] == "paper":
        insert_auxiliaries(values, problem, start.centre, cfg["solver"]["min_depth"])
    return status, values


def insert_object_values(values: gtsam.Values, R: np.ndarray, centre: np.ndarray,
                         s: np.ndarray, keys: ObjectKeys = DEFAULT_KEYS) -> None:
    """Insert one object's variables: (3, 3) CAD -> world ``R`` (Rot3), (3,) world box
    ``centre`` in metres (Point3) and (3,) positive scale ``s`` (as log s, Vector3)."""
    values.insert(keys.rot, gtsam.Rot3(R))
    values.insert(keys.centre, np.asarray(centre, dtype=float))
    values.insert(keys.logscale, np.log(s))


def object_estimate(values: gtsam.Values,
                    keys: ObjectKeys = DEFAULT_KEYS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(3, 3) CAD -> world R, (3,) world box centre (metres) and (3,) scale of one object."""
    return (values.atRot3(keys.rot).matrix(), values.atPoint3(keys.centre),
            np.exp(values.atVector(keys.logscale)))


def insert_auxiliaries(values: gtsam.Values, problem: ObjectProblem, centre: np.ndarray,
                       min_depth: float, keys: ObjectKeys = DEFAULT_KEYS,
                       aux_ids: np.ndarray | None = None) -> None:
    """Initial kappa_i (the predicted centres, pixels) and u_i (log of the depth of the
    (3,) ``centre`` in camera ``problem.T_cw[i]`` minus ``min_depth``) of the ``paper`` form;
    ``aux_ids`` as in :func:`add_object_factors`."""
    depth = problem.T_cw[:, 2, :3] @ centre + problem.T_cw[:, 2, 3]
    ids = range(problem.n) if aux_ids is None else aux_ids
    for i, aux in enumerate(ids):
        values.insert(keys.kappa(aux), problem.centres[i].astype(float))
        values.insert(keys.beta(aux), np.array([np.log(max(depth[i] - min_depth, 1e-2))]))


def build_graph(problem: ObjectProblem, cfg: dict, origins: np.ndarray, dirs: np.ndarray,
                symmetry: str) -> gtsam.NonlinearFactorGraph:
    """The object's NonlinearFactorGraph with every enabled term, on the default keys and the
    constant cameras ``problem.T_cw`` ((N, 3) centre rays given), with the weak priors."""
    graph = gtsam.NonlinearFactorGraph()
    _add_terms(graph, problem, cfg, DEFAULT_KEYS, problem.T_cw, (origins, dirs), symmetry, None)
    add_weak_priors(graph)
    return graph


def add_object_factors(graph: gtsam.NonlinearFactorGraph, problem: ObjectProblem, cfg: dict,
                       keys: ObjectKeys = DEFAULT_KEYS, cameras: Cameras | None = None,
                       aux_ids: np.ndarray | None = None) -> None:
    """Add one object's enabled terms (centre, rotation, box, scale; floor and layout priors
    when ``problem`` carries them) to ``graph``, without the weak priors
    (:func:`add_weak_priors`, once per object).

    Args:
        graph: any graph; other objects and cameras may already be in it.
        problem: the object's detections (all of them, or those of one new frame).
        cfg: resolved configuration (``solver``, ``weights``, ``robust``, ``modal``).
        keys: the object's variables (:meth:`ObjectKeys.for_object` for object i).
        cameras: None for the constant ``problem.T_cw`` (world -> camera); else
            ``problem.n`` keys of ``Pose3`` variables ``T_wc`` (camera -> world), one per
            detection, which the image terms then also constrain (Jacobians w.r.t. the right
            perturbation ``T_wc Exp([omega, v])``).
        aux_ids: (N,) ints naming the per-frame auxiliaries of the ``paper`` centre form
            (default 0 .. N-1); pass global frame indices when adding frames one at a time.

    The floor and layout priors weigh ``problem.n`` detections; added once per detection
    (frame by frame), their Huber costs sum to the batch ones exactly.
    """
    symmetry = problem.symmetry if cfg["solver"]["use_symmetry"] else "none"
    if cameras is None:
        rays = centre_rays(problem.K, problem.T_cw, problem.centres)
        _add_terms(graph, problem, cfg, keys, problem.T_cw, rays, symmetry, aux_ids)
    else:
        _add_terms(graph, problem, cfg, keys, cameras, None, symmetry, aux_ids)


def _add_terms(graph: gtsam.NonlinearFactorGraph, problem: ObjectProblem, cfg: dict,
               keys: ObjectKeys, cameras: Cameras, rays: tuple | None, symmetry: str,
               aux_ids: np.ndarray | None) -> None:
    """Every enabled term, in the batch solve's order; ``rays`` (origins, dirs) only for
    constant cameras."""
    sol, w, rb = cfg["solver"], cfg["weights"], cfg["robust"]
    units = _unit_scale(problem, sol["image_units"])            # (N, 2)
    for factor in _centre_factors(problem, cfg, cameras, rays, units, keys, aux_ids):
        graph.add(factor)
    if problem.has_rotation.any():
        has = problem.has_rotation
        graph.add(rotation_factor(_rotation_cameras(cameras, has), problem.rotations[has],
                                  symmetry, w["R"], rb["R"], keys=keys))
    if sol["use_box_term"]:
        mask = box_mask(problem.boxes, problem.size[:, 0], problem.size[:, 1], problem.box_kind,
                        cfg["modal"]["border_margin"])
        graph.add(box_factor(problem.verts, problem.K, cameras, problem.boxes, mask,
                             sol["near_clip"], w["sb"], rb["sb"], np.tile(units, (1, 2)),
                             keys=keys))
    _add_object_priors(graph, problem, cfg, keys)


def _rotation_cameras(cameras: Cameras, has: np.ndarray) -> Cameras:
    """The cameras of the frames with a rotation prediction: (n, 3, 3) world -> camera
    rotations of a constant stack, else their keys."""
    keys = camera_keys(cameras)
    if keys is None:
        return cameras[has, :3, :3]
    return [k for k, h in zip(keys, has) if h]


def _add_object_priors(graph: gtsam.NonlinearFactorGraph, problem: ObjectProblem, cfg: dict,
                       keys: ObjectKeys) -> None:
    """The scale prior and, when the problem carries them, the floor and layout priors."""
    sol, w, rb = cfg["solver"], cfg["weights"], cfg["robust"]
    if sol["use_scale_prior"] and problem.has_scale.any():
        graph.add(scale_factor(problem.scales[problem.has_scale], w["s"], rb["s"], keys=keys))
    if problem.floor is not None:
        up, height = problem.floor
        graph.add(floor_factor(problem.verts, up, height, w["floor"] * problem.n, rb["floor"],
                               keys=keys))
    if problem.layout is not None:
        direction, up = problem.layout
        graph.add(manhattan_factor(direction, up, w["manhattan"] * problem.n, rb["manhattan"],
                                   keys=keys))


def _centre_factors(problem: ObjectProblem, cfg: dict, cameras: Cameras, rays: tuple | None,
                    units: np.ndarray, keys: ObjectKeys, aux_ids: np.ndarray | None) -> list:
    sol, w, rb = cfg["solver"], cfg["weights"], cfg["robust"]
    mode = sol["centre_term"]
    if mode in ("ray", "angular"):
        ref = float(sol["ray_ref_depth"]) if mode == "angular" else None
        if rays is not None:
            return [ray_factor(*rays, sol["min_depth"], w["t"], rb["t"], ref, keys=keys)]
        return [centre_ray_factor(problem.K, cameras, problem.centres, sol["min_depth"], w["t"],
                                  rb["t"], ref, keys=keys)]
    if mode == "paper":
        return paper_centre_factors(problem.K, cameras, problem.centres, cfg, units, keys=keys,
                                    aux_ids=aux_ids)
    if mode == "reprojection":
        return reprojection_factors(problem.K, cameras, problem.centres, w["kappa"],
                                    rb["kappa"], units, keys=keys)
    raise SolverError(f"unknown solver.centre_term '{mode}' (angular, ray, paper or reprojection)")


def _unit_scale(problem: ObjectProblem, units: str) -> np.ndarray:
    """(N, 2) per-axis scale of image residuals: 1 for pixels, (W, H) for normalized."""
    if units == "pixels":
        return np.ones((problem.n, 2))
    if units == "normalized":
        return problem.size.copy()
    raise SolverError(f"unknown solver.image_units '{units}' (pixels or normalized)")


def add_weak_priors(graph: gtsam.NonlinearFactorGraph, keys: ObjectKeys = DEFAULT_KEYS) -> None:
    """Priors of :data:`WEAK_SIGMAS` on one object's rotation (identity), centre (origin) and
    log-scale (0): they keep unobserved directions from making the system singular and are
    far too weak to move a constrained solution. Add them once per object."""
    iso = gtsam.noiseModel.Isotropic.Sigma
    graph.add(gtsam.PriorFactorRot3(keys.rot, gtsam.Rot3(), iso(3, WEAK_SIGMAS["rot"])))
    graph.add(gtsam.PriorFactorPoint3(keys.centre, np.zeros(3), iso(3, WEAK_SIGMAS["centre"])))
    graph.add(gtsam.PriorFactorVector(keys.logscale, np.zeros(3),
                                      iso(3, WEAK_SIGMAS["logscale"])))


class LMRun(tuple):
    """``(values, iterations)`` of one Levenberg-Marquardt run, with ``initial_cost`` and
    ``cost``: the graph's error at the start and at the solution, as the optimizer computed
    them (the same numbers as ``graph.error``, without evaluating the graph again)."""

    initial_cost: float
    cost: float

    def __new__(cls, values: gtsam.Values, iterations: int, initial_cost: float,
                cost: float) -> Self:
        run = super().__new__(cls, (values, iterations))
        run.initial_cost, run.cost = float(initial_cost), float(cost)
        return run


def optimize_lm(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
                sol: dict) -> LMRun:
    """Levenberg-Marquardt on ``graph`` from ``values`` with the ``solver`` section's
    stopping rules (``sol``); the solution and the iteration count (an :class:`LMRun`, which
    also carries the costs at the start and the end)."""
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(int(sol["max_iterations"]))
    params.setRelativeErrorTol(float(sol["relative_error_tol"]))
    params.setAbsoluteErrorTol(float(sol["absolute_error_tol"]))
    params.setlambdaInitial(float(sol["lambda_initial"]))
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    initial_cost = optimizer.error()
    result = optimizer.optimize()
    return LMRun(result, int(optimizer.iterations()), initial_cost, optimizer.error())


def yaw_hypotheses(problem: ObjectProblem, R: np.ndarray, symmetry: str,
                   min_support: float) -> list[np.ndarray]:
    """(3, 3) rotations ``R Ry(+-90 deg)`` that at least ``min_support`` of the per-frame
    rotations (score-weighted share) back, within the initialisation's truncation.

    Per-frame networks flip objects by 90 degrees about their up axis; the rotation votes
    alone then cannot tell the two, but the box term can for an object that is longer than
    it is deep. Under ``rot2`` the two copies are one; ``rot4`` and ``inf`` make them
    equivalent to R, so none is made.
    """
    has = problem.has_rotation
    if symmetry in ("rot4", "inf") or min_support <= 0 or not has.any():
        return []
    W = np.einsum("nji,njk->nik", problem.T_cw[has, :3, :3], problem.rotations[has])
    w = problem.scores[has] / problem.scores[has].sum()
    out = []
    for sign in (1.0, -1.0) if symmetry == "none" else (1.0,):
        cand = R @ rot_y(sign * np.pi / 2)
        close = symmetry_distance(cand[None], W, symmetry)[0] < ROT_TRUNCATION
        if w[close].sum() >= min_support:
            out.append(cand)
    return out


def _try_yaw_hypotheses(problem: ObjectProblem, graph: gtsam.NonlinearFactorGraph,
                        first: LMRun, sol: dict, symmetry: str) -> LMRun:
    """Re-solve from each backed +-90 degree yaw copy of the ``first`` run's solution; keep
    the run of the lowest cost (its solution, iteration count and cost)."""
    values = first[0]
    if footprint_aspect(problem, np.exp(values.atVector(LOGSCALE))) < float(
            sol["yaw_hypothesis_aspect"]):
        return first     # a square footprint: boxes cannot tell a 90 deg turn
    best = first
    for cand in yaw_hypotheses(problem, values.atRot3(ROT).matrix(), symmetry,
                               float(sol["yaw_hypothesis_support"])):
        start = gtsam.Values(values)
        start.update(ROT, gtsam.Rot3(cand))
        try:
            trial = optimize_lm(graph, start, sol)
        except (SolverError, RuntimeError) as exc:       # keep the solution there is
            log.debug("object %s: yaw re-solve failed: %s", problem.cls, exc)
            continue
        if trial.cost < best.cost:
            best = trial
    return best


def footprint_aspect(problem: ObjectProblem, s: np.ndarray) -> float:
    """Longer over shorter side of the object's footprint: the CAD x and z extents times the
    (3,) scale ``s``."""
    ex, _, ez = (problem.verts.max(0) - problem.verts.min(0)) * s
    return float(max(ex, ez) / max(min(ex, ez), 1e-9))


def _behind_every_camera(problem: ObjectProblem, centre: np.ndarray, sol: dict) -> bool:
    depth = problem.T_cw[:, 2, :3] @ centre + problem.T_cw[:, 2, 3]
    return bool(np.all(depth < sol["min_depth"]))


def _result(problem: ObjectProblem, values: gtsam.Values, status: str, cost: float,
            initial_cost: float, iterations: int, cov: np.ndarray | None) -> ObjectResult:
    R, centre, s = object_estimate(values)
    t = centre - R @ (s * problem.box_centre)
    return ObjectResult(R=R, centre=centre, s=s, t=t, q=matrix_to_quat(R), status=status,
                        cost=float(cost), initial_cost=float(initial_cost),
                        iterations=iterations, covariance=cov)


def object_covariance(problem: ObjectProblem, cfg: dict, R: np.ndarray, centre: np.ndarray,
                      s: np.ndarray) -> np.ndarray | None:
    """(9, 9) covariance of (rotation, CAD-origin t, s) of the object at the estimate (3, 3)
    ``R``, (3,) box ``centre`` and (3,) scale ``s``, as the batch solve reports it (calibrated
    for the split centre terms), or None where it is unavailable."""
    graph, values = _graph_at(problem, cfg, R, centre, s)
    return _covariance(graph, values, problem, cfg)


def object_cost(problem: ObjectProblem, cfg: dict, R: np.ndarray, centre: np.ndarray,
                s: np.ndarray) -> float:
    """The cost of the object's batch graph (every enabled term and the weak priors) at the
    estimate (3, 3) ``R``, (3,) box ``centre``, (3,) scale ``s``."""
    graph, values = _graph_at(problem, cfg, R, centre, s)
    return float(graph.error(values))


def _graph_at(problem: ObjectProblem, cfg: dict, R: np.ndarray, centre: np.ndarray,
              s: np.ndarray) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """The object's batch graph and Values at an estimate (auxiliaries from the centre)."""
    symmetry = problem.symmetry if cfg["solver"]["use_symmetry"] else "none"
    origins, dirs = centre_rays(problem.K, problem.T_cw, problem.centres)
    values = gtsam.Values()
    insert_object_values(values, R, centre, s)
    if cfg["solver"]["centre_term"] == "paper":
        insert_auxiliaries(values, problem, centre, cfg["solver"]["min_depth"])
    return build_graph(problem, cfg, origins, dirs, symmetry), values


def _covariance(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
                problem: ObjectProblem, cfg: dict) -> np.ndarray | None:
    """(9, 9) marginal covariance of (rotation, CAD-origin t, s), first-order propagated;
    calibrated (:mod:`.uncertainty`) for the centre terms that split per frame."""
    from .frame_terms import SPLIT_CENTRE_TERMS, object_terms
    from .uncertainty import calibrated_covariance

    try:
        if cfg["solver"]["centre_term"] in SPLIT_CENTRE_TERMS:
            C = calibrated_covariance(object_terms(problem, cfg, robust=False), values,
                                      [ROT, CENTRE, LOGSCALE])
        else:
            marginals = gtsam.Marginals(graph, values)
            keys = gtsam.KeyVector([ROT, CENTRE, LOGSCALE])
            C = marginals.jointMarginalCovariance(keys).fullMatrix()
    except (RuntimeError, SolverError) as exc:
        log.warning("covariance unavailable: %s", exc)
        return None
    R, s = values.atRot3(ROT).matrix(), np.exp(values.atVector(LOGSCALE))
    return origin_covariance(C, R, s, problem.box_centre)


def origin_covariance(C: np.ndarray, R: np.ndarray, s: np.ndarray,
                      box_centre: np.ndarray) -> np.ndarray:
    """(9, 9) covariance of (rotation, CAD-origin t, s) from the (9, 9) covariance ``C`` of
    the variables (rotation tangent, box centre, log s), first-order propagated at (3, 3)
    ``R`` and (3,) ``s``, for the CAD's (3,) ``box_centre``."""
    J = origin_jacobian(R, s, box_centre)
    return J @ C @ J.T


def origin_jacobian(R: np.ndarray, s: np.ndarray, box_centre: np.ndarray) -> np.ndarray:
    """(9, 9) Jacobian of (rotation, CAD-origin t, s) w.r.t. the solver's (rotation,
    box centre, log s), at (3, 3) ``R``, (3,) ``s`` and the CAD's (3,) ``box_centre``."""
    sc = s * box_centre
    J = np.eye(9)
    J[3:6, 0:3] = R @ skew(sc)
    J[3:6, 6:9] = -R @ np.diag(sc)
    J[6:9, 6:9] = np.diag(s)
    return J
