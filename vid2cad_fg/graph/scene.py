"""Camera poses as variables: all objects and every frame's pose in one scene graph.

After the batch solve, :func:`refine_scene` builds one graph of the whole video: each frame's
camera is a ``Pose3`` variable ``x_k`` (camera -> world, ``k`` the frame's position in the
video) with the camera model of ``cameras.model``:

* ``drift`` (the default; :mod:`.drift`): the given pose is the true camera times a random
  walk of the relative motion times a per-frame jitter; a ``Pose3`` ``y_k`` per frame k >= 1
  (the drifting estimate without its jitter), a prior at the given pose on it (jitter sigmas)
  and a walk factor per frame (walk sigmas);
* ``odometry``: a ``PriorFactorPose3`` at the given pose, sigmas ``sqrt(prior^2 + k
  drift^2)`` for the k-th frame (k = 0 for the first), and a ``BetweenFactorPose3`` from each
  frame to the next with the given relative motion ``G_k^-1 G_(k+1)``, sigmas ``odometry``;

and every object's terms (the per-object solve's, :func:`~.solve.add_object_factors` frame by
frame with the camera keys, under :meth:`~.factors.base.ObjectKeys.for_object`), started from
the per-object solutions and the given poses, solved jointly by Levenberg-Marquardt with the
solver's stopping rules. Sigmas and the switch live in the ``cameras`` section of
configs/default.yaml; the model and the measured effect: docs/refine.md.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace

import gtsam
import numpy as np

from ..core.geometry import matrix_to_quat
from .drift import add_drift_factors, insert_drift_values
from .factors.base import AUX_FRAME_BITS, ObjectKeys, custom_factor, robust_noise
from .factors.floor import floor_residual
from .problem import ObjectProblem
from .solve import (
    FAILURES,
    ObjectResult,
    _covariance,
    add_object_factors,
    add_weak_priors,
    build_graph,
    insert_auxiliaries,
    insert_object_values,
    object_estimate,
    optimize_lm,
    origin_jacobian,
    solve_object,
)

log = logging.getLogger(__name__)
FLOOR_AGREE_M = 1e-6    # floored objects whose heights differ by more share one floor
                        #   variable with a warning (the scene pass gives them one)

JOINT_STATUSES = ("converged", "max-iterations")
"""Objects of these per-object statuses join the scene graph; the others (degenerate,
behind the cameras, failed) constrain no camera reliably: they are re-solved alone with the
refined cameras."""

PER_FRAME = ("frames", "K", "T_cw", "size", "boxes", "centres", "scores", "rotations",
             "has_rotation", "scales")
"""The ObjectProblem fields with one entry per detection."""


CAMERA_CHR = ord("x")
"""The symbol character of :func:`camera_key`."""


def camera_key(position: int) -> int:
    """gtsam key ``x<position>`` of the ``Pose3`` camera -> world variable of the video's
    frame at ``position`` (0, 1, ... in the file's, i.e. temporal, order). Keyed by position,
    not by frame ``index``, which may be any unique integer (negative, huge, unsorted)."""
    return gtsam.symbol(chr(CAMERA_CHR), int(position))


@dataclass
class SceneRefinement:
    """The joint solution.

    Attributes:
        problems, results: every object, its problem's ``T_cw`` the refined cameras.
        frames: (T,) frame indices in the video's order. poses: (T, 4, 4) refined camera
        -> world.
        cost, initial_cost: of the scene graph. iterations: of the joint LM.
        status: ``converged``, ``max-iterations``, or ``failed`` (then the given poses and
            the batch results are returned unchanged).
        reference: the objects solved on the given poses (problem, result pairs) that
            :func:`keep_unimproved` compared with (None: given none).
    """

    problems: list[ObjectProblem]
    results: list[ObjectResult]
    frames: np.ndarray
    poses: np.ndarray
    cost: float
    initial_cost: float
    iterations: int
    status: str
    reference: list[tuple[ObjectProblem, ObjectResult]] | None = None


def refine_scene(problems: list[ObjectProblem], results: list[ObjectResult],
                 frames: np.ndarray, poses: np.ndarray, cfg: dict,
                 start: np.ndarray | None = None,
                 reference: list[tuple[ObjectProblem, ObjectResult]] | None = None
                 ) -> SceneRefinement:
    """Solve the objects and the cameras of a video together.

    Args:
        problems, results: the batch solve's objects (problem ``T_cw`` = the given poses).
        frames: (T,) frame indices of the video, in its (temporal) order: the odometry
            links consecutive entries and the prior widens along them. poses: (T, 4, 4)
            their given camera -> world poses.
        cfg: resolved configuration (``cameras``, ``solver``, ``weights``, ``robust``, ...).
        start: (T, 4, 4) camera -> world poses to start the cameras from, in the order of
            ``poses`` (default: ``poses``); the priors and odometry stay at ``poses``.
        reference: the objects solved on the given ``poses`` (problem, result pairs), which
            :func:`keep_unimproved` compares with; default: ``problems`` and ``results``
            (solved on them). A later round, whose batch ran on refined poses, passes the
            first round's :attr:`SceneRefinement.reference`.

    Never raises for a numerical failure of the joint solve: it is logged and the given
    poses and batch results come back (status ``failed``).
    """
    frames, poses = np.asarray(frames), np.asarray(poses, dtype=float)
    start = poses if start is None else np.asarray(start, dtype=float)
    joint = [i for i, r in enumerate(results) if r.status in JOINT_STATUSES]
    graph, values = scene_graph(problems, results, joint, frames, poses, cfg, start)
    initial_cost = graph.error(values)
    try:
        out, iterations = optimize_lm(graph, values, cfg["solver"])
        cost = graph.error(out)
        if not np.isfinite(cost):
            raise ArithmeticError("non-finite cost")
    except FAILURES as exc:
        log.warning("camera refinement failed, given poses kept: %s", exc)
        return SceneRefinement(list(problems), list(results), frames, poses, float("nan"),
                               float(initial_cost), 0, "failed", reference)
    kept: list[int] = []
    reference = list(zip(problems, results)) if reference is None else reference
    if cfg["cameras"]["check_objects"]:
        given = given_pose_values(problems, results, joint, values, frames, poses,
                                  reference, cfg)
        out, kept = keep_unimproved(graph, given, out, joint, problems, frames,
                                    cfg["cameras"])
    if kept:
        log.info("camera refinement: objects %s keep their batch pose (moved with their "
                 "cameras): their own terms improved too little", kept)
    refined = np.stack([out.atPose3(camera_key(k)).matrix() for k in range(len(frames))])
    status = "max-iterations" if iterations >= cfg["solver"]["max_iterations"] else "converged"
    new_p, new_r = _objects(problems, results, joint, graph, values, out, frames, refined,
                            iterations, cfg)
    return SceneRefinement(new_p, new_r, frames, refined, float(cost), float(initial_cost),
                           iterations, status, reference)


def given_pose_values(problems: list[ObjectProblem], results: list[ObjectResult],
                      joint: list[int], values: gtsam.Values, frames: np.ndarray,
                      poses: np.ndarray, reference: list[tuple[ObjectProblem, ObjectResult]],
                      cfg: dict) -> gtsam.Values:
    """The scene graph's ``values`` with the cameras at the (T, 4, 4) given ``poses`` of the
    (T,) ``frames`` and every ``joint`` object at its solution on them: the ``reference``
    result of the same detections, else (an object a later round's association made anew)
    the object re-solved alone on them from its result. One whose reference or re-solve is
    not a joint status keeps its value in ``values`` (on the refined cameras, so its start
    cost is high and :func:`keep_unimproved` in effect never keeps it). The paper form's
    auxiliaries keep their values in ``values`` too (a known approximation)."""
    out = gtsam.Values(values)
    for k, T in enumerate(poses):
        out.update(camera_key(k), gtsam.Pose3(T))
    table = {detection_key(p): r for p, r in reference}
    position = {int(f): k for k, f in enumerate(frames)}
    T_cw = np.linalg.inv(poses)
    for i in joint:
        problem = problems[i]
        res = table.get(detection_key(problem))
        if res is None:
            on_given = replace(problem, T_cw=T_cw[[position[int(f)] for f in problem.frames]])
            res = solve_object(as_solved(on_given), cfg, start=results[i])
        if res.status not in JOINT_STATUSES:
            continue
        keys = ObjectKeys.for_object(i)
        out.update(keys.rot, gtsam.Rot3(res.R))
        out.update(keys.centre, res.centre)
        out.update(keys.logscale, np.log(res.s))
    return out


def detection_key(problem: ObjectProblem) -> tuple[bytes, bytes]:
    """What identifies an object's detections across rounds: its frames and boxes."""
    return (np.asarray(problem.frames).tobytes(), np.asarray(problem.boxes, float).tobytes())


def keep_unimproved(graph: gtsam.NonlinearFactorGraph, start: gtsam.Values,
                    out: gtsam.Values, joint: list[int], problems: list[ObjectProblem],
                    frames: np.ndarray, cams: dict) -> tuple[gtsam.Values, list[int]]:
    """The joint solution ``out`` with every ``joint`` object whose image terms' cost (its
    frames' centre, rotation and box terms; not the priors) fell by less than the fraction
    ``cams["min_improvement"]`` (from ``start``) put back at its start
    (batch) pose moved rigidly with its cameras (:func:`moved_with_cameras`): the refined
    cameras did not make its frames agree better, so its pose relative to them stays.
    ``start`` holds the objects' solutions on the given poses and those poses. Off
    without ``cams["check_objects"]``. Returns the values and those objects' indices."""
    if not cams["check_objects"]:
        return out, []
    costs = _object_costs(graph, start, out, joint, frames_only=True)
    kept = [i for i, (a, b) in costs.items() if b > (1.0 - cams["min_improvement"]) * a]
    if not kept:
        return out, kept
    out = gtsam.Values(out)
    position = {int(f): k for k, f in enumerate(frames)}
    moves = [out.atPose3(camera_key(k)).compose(start.atPose3(camera_key(k)).inverse()).matrix()
             for k in range(len(frames))]
    for i in kept:
        keys = ObjectKeys.for_object(i)
        C = np.stack([moves[position[int(f)]] for f in problems[i].frames])
        R, centre = moved_with_cameras(C, *object_estimate(start, keys)[:2])
        out.update(keys.rot, gtsam.Rot3(R))
        out.update(keys.centre, centre)
        out.update(keys.logscale, start.atVector(keys.logscale))
        for j in range(problems[i].n):              # the paper form's auxiliaries, if any
            for aux in (keys.kappa(j), keys.beta(j)):
                if start.exists(aux):
                    out.update(aux, start.atVector(aux))
    return out, kept


def moved_with_cameras(C: np.ndarray, R: np.ndarray, centre: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
    """An object's (3, 3) rotation and (3,) box centre moved by the (n, 4, 4) world-frame
    motions ``C`` of its n detections' cameras (refined pose times the inverse of the start
    pose): the mean of the moved centres and the chordal mean of the moved rotations."""
    moved = np.einsum("nij,j->ni", C[:, :3, :3], centre) + C[:, :3, 3]
    U, _, Vt = np.linalg.svd(np.einsum("nij,jk->ik", C[:, :3, :3], R))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt, moved.mean(axis=0)


def scene_graph(problems: list[ObjectProblem], results: list[ObjectResult], joint: list[int],
                frames: np.ndarray, poses: np.ndarray, cfg: dict,
                start: np.ndarray | None = None
                ) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """The scene graph and its initial values: camera priors and odometry over the (T,)
    ``frames`` (in the video's order) at (T, 4, 4) camera -> world ``poses`` (cameras
    started there, or at ``start``), and the terms of the objects ``joint`` (indices into
    ``problems``) under ``ObjectKeys.for_object(index)``, started at their ``results``."""
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    add_camera_factors(graph, frames, poses, cfg["cameras"])
    insert_camera_values(values, poses, poses if start is None else start, cfg["cameras"])
    position = {int(f): k for k, f in enumerate(frames)}
    for i in joint:
        add_object(graph, values, problems[i], results[i], ObjectKeys.for_object(i), cfg,
                   position)
    return graph, values


def add_camera_factors(graph: gtsam.NonlinearFactorGraph, frames: np.ndarray,
                       poses: np.ndarray, cams: dict) -> None:
    """The camera model of the (T, 4, 4) given camera -> world ``poses`` of the (T,)
    ``frames`` (in the video's order; camera ``k`` is :func:`camera_key` ``(k)``), sigmas of
    the ``cameras`` config section: ``model: drift`` the walk and jitter of
    :mod:`~vid2cad_fg.graph.drift` (its ``Y_k`` variables: :func:`insert_camera_values`),
    ``model: odometry`` priors at the given poses and between-factors of consecutive frames
    at their given relative motion."""
    keys = [camera_key(k) for k in range(len(frames))]
    if cams["model"] == "drift":
        add_drift_factors(graph, keys, poses, walk_sigmas(cams), jitter_sigmas(cams))
        return
    odometry = gtsam.noiseModel.Diagonal.Sigmas(odometry_sigmas(cams))
    pose = [gtsam.Pose3(T) for T in poses]
    for k in range(len(frames)):
        graph.add(gtsam.PriorFactorPose3(keys[k], pose[k], gtsam.noiseModel.Diagonal.Sigmas(
            prior_sigmas(cams, k))))
        if k:
            graph.add(gtsam.BetweenFactorPose3(keys[k - 1], keys[k],
                                               pose[k - 1].between(pose[k]), odometry))


def insert_camera_values(values: gtsam.Values, poses: np.ndarray, start: np.ndarray,
                         cams: dict) -> None:
    """The cameras' variables into ``values``: camera ``k`` at the (T, 4, 4) ``start``, and
    with ``model: drift`` the drifting estimates ``Y_k`` at the given ``poses``."""
    for k, T in enumerate(start):
        values.insert(camera_key(k), gtsam.Pose3(T))
    if cams["model"] == "drift":
        insert_drift_values(values, poses)


def walk_sigmas(cams: dict) -> np.ndarray:
    """(6,) sigmas of the drift model's per-frame walk step, rotation (rad) first."""
    return _sigmas(cams["walk_rotation_deg"], cams["walk_translation_m"])


def jitter_sigmas(cams: dict) -> np.ndarray:
    """(6,) sigmas of the drift model's per-frame jitter, rotation (rad) first."""
    return _sigmas(cams["jitter_rotation_deg"], cams["jitter_translation_m"])


def prior_sigmas(cams: dict, k: int) -> np.ndarray:
    """(6,) sigmas of the prior of the ``k``-th frame (0: the first), rotation (rad) first:
    ``sqrt(prior^2 + k drift^2)`` of the ``cameras`` config section."""
    prior = _sigmas(cams["prior_rotation_deg"], cams["prior_translation_m"])
    drift = _sigmas(cams["drift_rotation_deg"], cams["drift_translation_m"])
    return np.sqrt(prior ** 2 + k * drift ** 2)


def odometry_sigmas(cams: dict) -> np.ndarray:
    """(6,) sigmas of the between-factor of consecutive frames, rotation (rad) first."""
    return _sigmas(cams["odometry_rotation_deg"], cams["odometry_translation_m"])


def _sigmas(deg: float, metres: float) -> np.ndarray:
    """(6,) Pose3 tangent sigmas, rotation (rad) first."""
    return np.r_[np.full(3, np.radians(float(deg))), np.full(3, float(metres))]


def add_object(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
               problem: ObjectProblem, result: ObjectResult, keys: ObjectKeys,
               cfg: dict, position: dict[int, int]) -> None:
    """One object's terms, detection by detection on the camera keys of its frames
    (``position``: frame index -> the frame's position in the video), its weak priors, and
    its variables at ``result``. With ``cameras.floor_sigma_m`` > 0 its floor prior holds the
    scene's floor height variable (:func:`floor_key`) instead of the constant height."""
    problem = as_solved(problem)
    keyed = problem.floor is not None and cfg["cameras"]["floor_sigma_m"] > 0
    terms = replace(problem, floor=None) if keyed else problem
    for j in range(problem.n):
        add_object_factors(graph, detection_problem(terms, j), cfg, keys=keys,
                           cameras=[camera_key(position[int(problem.frames[j])])],
                           aux_ids=[j])
    if keyed:
        up, height = problem.floor
        if not values.exists(floor_key()):
            values.insert(floor_key(), np.array([float(height)]))
            graph.add(gtsam.PriorFactorVector(floor_key(), np.array([float(height)]),
                      gtsam.noiseModel.Isotropic.Sigma(1, cfg["cameras"]["floor_sigma_m"])))
        elif abs(float(values.atVector(floor_key())[0]) - float(height)) > FLOOR_AGREE_M:
            log.warning("object %s: floor height %.3f m joins the scene's %.3f m (one floor "
                        "variable)", problem.cls, float(height),
                        float(values.atVector(floor_key())[0]))
        graph.add(keyed_floor_factor(problem.verts, up, cfg["weights"]["floor"] * problem.n,
                                     cfg["robust"]["floor"], keys, floor_key()))
    add_weak_priors(graph, keys)
    insert_object_values(values, result.R, result.centre, result.s, keys)
    if cfg["solver"]["centre_term"] == "paper":
        insert_auxiliaries(values, problem, result.centre, cfg["solver"]["min_depth"], keys)


def floor_key() -> int:
    """gtsam key ``h0`` of the scene graph's floor height (Vector1, metres along up), a
    variable with ``cameras.floor_sigma_m`` > 0, started and held by a prior at the batch's
    height (the first floored object's; the scene pass gives every object one floor)."""
    return gtsam.symbol("h", 0)


def keyed_floor_factor(verts: np.ndarray, up: np.ndarray, weight: float, threshold: float,
                       keys: ObjectKeys, height: int) -> gtsam.CustomFactor:
    """The support prior of :mod:`.factors.floor` (``verts`` (M, 3) about the CAD's box
    centre, ``up`` (3,) unit world up) with the floor height a Vector1 variable ``height``."""
    noise = robust_noise(weight, threshold, np.ones(1))
    up = np.asarray(up, dtype=float)

    def residual(values: gtsam.Values, want: bool):
        r, jac = floor_residual(values.atRot3(keys.rot).matrix(), values.atPoint3(keys.centre),
                                values.atVector(keys.logscale), verts, up,
                                float(values.atVector(height)[0]))
        return r, jac + [-np.ones((1, 1))]

    return custom_factor(noise, [keys.rot, keys.centre, keys.logscale, height], [3, 3, 3, 1],
                         residual, "keyed floor factor")


def as_solved(problem: ObjectProblem) -> ObjectProblem:
    """The problem as the batch solve solved it: without the floor / layout priors that
    the scene-prior pass offered but did not solve it under (``priors_solved`` False: it
    already satisfied them), so that the joint solve makes the batch's prior decisions."""
    if problem.priors_solved:
        return problem
    return replace(problem, floor=None, layout=None)


def detection_problem(problem: ObjectProblem, j: int) -> ObjectProblem:
    """The one-detection problem of detection ``j`` (floor and layout priors kept: added
    per detection they weigh what the whole problem's do)."""
    return replace(problem, **{name: getattr(problem, name)[j:j + 1] for name in PER_FRAME})


def _objects(problems: list[ObjectProblem], results: list[ObjectResult], joint: list[int],
             graph: gtsam.NonlinearFactorGraph, start: gtsam.Values, out: gtsam.Values,
             frames: np.ndarray, refined: np.ndarray, iterations: int,
             cfg: dict) -> tuple[list[ObjectProblem], list[ObjectResult]]:
    """Every object with the refined cameras: the joint ones at the joint solution, the
    others re-solved alone from their batch solution."""
    T_cw = {int(f): np.linalg.inv(T) for f, T in zip(frames, refined)}
    new_p = [replace(p, T_cw=np.stack([T_cw[int(f)] for f in p.frames])) for p in problems]
    new_r = list(results)
    costs = _object_costs(graph, start, out, joint)
    added = camera_covariances(graph, out, joint) if cfg["solver"]["covariance"] else {}
    for i in range(len(problems)):
        if i in costs:
            new_r[i] = _joint_result(new_p[i], results[i], out, ObjectKeys.for_object(i),
                                     costs[i], iterations, cfg, added.get(i))
        else:
            new_r[i] = solve_object(as_solved(new_p[i]), cfg, start=results[i])
    return new_p, new_r


def _object_costs(graph: gtsam.NonlinearFactorGraph, start: gtsam.Values, out: gtsam.Values,
                  joint: list[int], frames_only: bool = False) -> dict[int, tuple[float, float]]:
    """``{object: (initial cost, cost)}``: the errors of the factors on each object's
    variables (its terms, auxiliaries and weak priors; camera factors excluded), or with
    ``frames_only`` those of its image terms only (the factors on a camera key: centre,
    rotation, box; not the scale, floor, layout and weak priors)."""
    costs = {i: [0.0, 0.0] for i in joint}
    for k in range(graph.size()):
        factor = graph.at(k)
        variables = factor.keys()            # a gtsam KeyVector
        owner = {object_of(key) for key in variables}
        if frames_only and not any(is_camera(key) for key in variables):
            continue
        owner -= {None}
        if owner:
            i = owner.pop()
            costs[i][0] += factor.error(start)
            costs[i][1] += factor.error(out)
    return {i: (a, b) for i, (a, b) in costs.items()}


def is_camera(key: int) -> bool:
    """Whether ``key`` is a camera's (:func:`camera_key`)."""
    return gtsam.Symbol(key).chr() == CAMERA_CHR


def object_of(key: int) -> int | None:
    """The object index of a key of :meth:`ObjectKeys.for_object` (its R, t, log s or a
    per-frame auxiliary), None for a camera."""
    sym = gtsam.Symbol(key)
    name = chr(sym.chr())
    if name in "rts":
        return int(sym.index())
    if name in "kb":
        return int(sym.index()) >> AUX_FRAME_BITS
    return None


def _joint_result(problem: ObjectProblem, batch: ObjectResult, values: gtsam.Values,
                  keys: ObjectKeys, costs: tuple[float, float], iterations: int,
                  cfg: dict, added: np.ndarray | None = None) -> ObjectResult:
    """An object at the joint solution: its batch status (``max-iterations`` if the joint
    solve hit the cap), its own terms' cost, the joint iteration count, and its covariance
    (when asked for): the batch solve's with the refined cameras held fixed, plus ``added``,
    the (9, 9) part the cameras' uncertainty adds (:func:`camera_covariances`, in the
    solver's rotation, box centre, log s)."""
    R, centre, s = object_estimate(values, keys)
    status = batch.status
    if status == "converged" and iterations >= cfg["solver"]["max_iterations"]:
        status = "max-iterations"
    res = ObjectResult(R=R, centre=centre, s=s, t=centre - R @ (s * problem.box_centre),
                       q=matrix_to_quat(R), status=status, cost=costs[1],
                       initial_cost=costs[0], iterations=iterations)
    if cfg["solver"]["covariance"]:
        res.covariance = _fixed_camera_covariance(problem, res, values, keys, cfg)
        if res.covariance is not None and added is not None:
            J = origin_jacobian(R, s, problem.box_centre)
            res.covariance = res.covariance + J @ added @ J.T
    return res


def camera_covariances(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
                       joint: list[int]) -> dict[int, np.ndarray]:
    """``{object: (9, 9)}``: what the cameras' uncertainty adds to the covariance of each
    ``joint`` object's (rotation, box centre, log s): its marginal with the cameras free minus
    its marginal with them held, both from the scene graph linearised at ``values`` (first
    order: the object's sensitivity to its cameras times their marginal covariance, which the
    camera priors and odometry dominate). Empty if the information matrix is singular. Dense:
    the scene's whole information matrix is inverted, so memory grows with the square of
    the frames (fine for videos of hundreds of frames, not for thousands)."""
    keys = list(values.keys())
    zero = values.zeroVectors()                 # once: the tangent dimension of every key
    ordering, layout, n = gtsam.Ordering(), {}, 0
    for key in keys:
        ordering.push_back(key)
        d = int(zero.at(key).shape[0])
        layout[key], n = np.arange(n, n + d), n + d
    H = graph.linearize(values).hessian(ordering)[0]
    try:
        C = _spd_inverse(H)
        out = {}
        for i in joint:
            ks = ObjectKeys.for_object(i)
            own = np.concatenate([layout[k] for k in keys if object_of(k) == i])
            main = np.concatenate([layout[ks.rot], layout[ks.centre], layout[ks.logscale]])
            fixed = _spd_inverse(H[np.ix_(own, own)])
            at = np.searchsorted(own, main) if np.all(np.diff(own) > 0) else \
                np.array([int(np.flatnonzero(own == m)[0]) for m in main])
            extra = C[np.ix_(main, main)] - fixed[np.ix_(at, at)]
            out[i] = 0.5 * (extra + extra.T)
    except np.linalg.LinAlgError as exc:
        log.warning("camera part of the covariances unavailable: %s", exc)
        return {}
    return out


def _spd_inverse(H: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive definite matrix (LinAlgError if it is not)."""
    L = np.linalg.cholesky(H)
    Linv = np.linalg.inv(L)
    return Linv.T @ Linv


def _fixed_camera_covariance(problem: ObjectProblem, res: ObjectResult, values: gtsam.Values,
                             keys: ObjectKeys, cfg: dict) -> np.ndarray | None:
    """The batch solve's (9, 9) covariance of the object at ``res`` (auxiliaries from the
    joint ``values`` under ``keys``), cameras ``problem.T_cw`` taken as exact."""
    from .factors.base import DEFAULT_KEYS
    from .factors.centre import centre_rays

    own = gtsam.Values()
    insert_object_values(own, res.R, res.centre, res.s)
    if cfg["solver"]["centre_term"] == "paper":
        for j in range(problem.n):
            own.insert(DEFAULT_KEYS.kappa(j), values.atVector(keys.kappa(j)))
            own.insert(DEFAULT_KEYS.beta(j), values.atVector(keys.beta(j)))
    problem = as_solved(problem)
    symmetry = problem.symmetry if cfg["solver"]["use_symmetry"] else "none"
    rays = centre_rays(problem.K, problem.T_cw, problem.centres)
    return _covariance(build_graph(problem, cfg, *rays, symmetry), own, problem, cfg)
