"""Calibrated covariances of the online mapper's objects, from the stacked terms.

The iSAM2 holds each object's terms with their Huber weights, so its marginal covariance is
the uncalibrated one (docs/uncertainty: about 30x too large in variance on noisy videos).
The batch solve calibrates per term (:mod:`vid2cad_fg.graph.uncertainty`) over per-frame
factors, 4 per detection; its variance factors depend on the frames only through sums over
their rows (``sum psi^2``, rows inside the kink, ``sum dof_f - tr(C H_g) / v_g``), so one
stacked factor per term gives the same covariance: here the stacked factors of
:func:`~vid2cad_fg.graph.add_object_factors` (4 Python calls per object), linearised with
their Huber weights and brought back to the Gaussian core row by row (a Scalar-reweighted
row ``b_w = sqrt(min(1, k / |b|)) b`` gives ``|b| = b_w^2 / k`` beyond the kink ``k``).
"""

from __future__ import annotations

import gtsam
import numpy as np

from ..graph import ObjectKeys, add_object_factors, insert_object_values
from ..graph.factors.box import box_mask
from ..graph.frame_terms import SPLIT_CENTRE_TERMS, Term, kink, symmetry_of, weak_priors
from ..graph.problem import ObjectProblem
from ..graph.solve import object_covariance, origin_covariance
from ..graph.uncertainty import calibrated_covariance


class _CoreLinear:
    """A robust factor whose ``linearize`` gives the Gaussian core's JacobianFactor."""

    def __init__(self, factor: gtsam.NonlinearFactor, k: float):
        self.factor, self.k = factor, k

    def linearize(self, values: gtsam.Values) -> gtsam.JacobianFactor:
        lin = self.factor.linearize(values)
        A, b = lin.jacobian()
        b = np.asarray(b, dtype=float)
        scale = np.where(np.abs(b) > self.k, np.abs(b) / self.k, 1.0)
        A, b = A * scale[:, None], b * scale
        keys = list(lin.keys())
        unit = gtsam.noiseModel.Unit.Create(len(b))
        if len(keys) == 1:
            return gtsam.JacobianFactor(keys[0], A, b, unit)
        blocks, col = [], 0
        for key in keys:
            d = int(values.zeroVectors().at(key).shape[0])
            blocks += [key, A[:, col:col + d]]
            col += d
        return gtsam.JacobianFactor(*blocks, b, unit)


def _term_info(problem: ObjectProblem, cfg: dict) -> list[tuple[str, int, float]]:
    """(name, summed dof, kink) of each stacked term, in add_object_factors' order."""
    sol, w, rb = cfg["solver"], cfg["weights"], cfg["robust"]
    out = [("t", 2 * problem.n, kink(w["t"], rb["t"]))]
    if problem.has_rotation.any():
        dof = 2 if symmetry_of(problem, cfg) == "inf" else 3
        out.append(("R", dof * int(problem.has_rotation.sum()), kink(w["R"], rb["R"])))
    if sol["use_box_term"]:
        mask = box_mask(problem.boxes, problem.size[:, 0], problem.size[:, 1],
                        problem.box_kind, cfg["modal"]["border_margin"])
        out.append(("sb", int(mask.sum()), kink(w["sb"], rb["sb"])))
    if sol["use_scale_prior"] and problem.has_scale.any():
        out.append(("s", 3 * int(problem.has_scale.sum()), kink(w["s"], rb["s"])))
    return out


def object_covariance_online(problem: ObjectProblem, cfg: dict, R: np.ndarray,
                             centre: np.ndarray, s: np.ndarray) -> np.ndarray | None:
    """(9, 9) calibrated covariance of (rotation, CAD-origin t, s) at the estimate (3, 3)
    ``R``, (3,) box ``centre``, (3,) ``s``: the batch solve's
    (:func:`~vid2cad_fg.graph.solve.object_covariance`) from 4 stacked factors instead of
    4 per detection; None where it is unavailable. Centre forms other than the split ones
    (angular, ray) and problems with floor or layout priors take the batch path."""
    if cfg["solver"]["centre_term"] not in SPLIT_CENTRE_TERMS or \
            problem.floor is not None or problem.layout is not None:
        return object_covariance(problem, cfg, R, centre, s)
    keys = ObjectKeys()
    graph = gtsam.NonlinearFactorGraph()
    add_object_factors(graph, problem, cfg, keys=keys)
    info = _term_info(problem, cfg)
    terms = [Term(name, _CoreLinear(graph.at(i), k), None, dof, k)
             for i, (name, dof, k) in enumerate(info)] + weak_priors(keys)
    values = gtsam.Values()
    insert_object_values(values, R, centre, s, keys)
    try:
        C = calibrated_covariance(terms, values, [keys.rot, keys.centre, keys.logscale])
    except RuntimeError:
        return None
    return origin_covariance(C, R, s, problem.box_centre)
