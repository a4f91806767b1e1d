"""One object's factors split per frame, on keys of the caller's choosing.

The batch solve stacks each term over all frames into one factor on the keys r0, t0, s0
(:func:`vid2cad_fg.graph.solve.build_graph`). An incremental estimator adds one frame at a
time, and a covariance calibrated per term needs each frame's rows apart; both use the
per-frame factors here. They are the same residuals (the pure functions of
:mod:`vid2cad_fg.graph.factors`) with the same noise models, so the sum of their costs is the
stacked graph's (rows are reweighted one by one: splitting a stacked factor changes
nothing). Only the ``angular`` and ``ray`` centre terms (the defaults) are split.

Keys: :class:`~.factors.base.ObjectKeys` (``Rot3`` R, CAD -> world, right perturbation;
``Point3`` box centre t, world, metres; ``Vector3`` log s), as every factor constructor of
:mod:`vid2cad_fg.graph` takes them. Cameras are the problem's constant ``T_cw`` (world ->
camera).
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from ..core.errors import SolverError
from .factors.base import (
    DEFAULT_KEYS,
    MIN_WEIGHT,
    WEAK_SIGMAS,
    ObjectKeys,
    custom_factor,
    robust_noise,
)
from .factors.box import box_mask, box_residual
from .factors.centre import angular_ray_residual, centre_rays, ray_residual
from .factors.floor import floor_factor
from .factors.manhattan import manhattan_factor
from .factors.rotation import rotation_residual, rows_per_frame
from .factors.scale import scale_residual
from .problem import ObjectProblem

SPLIT_CENTRE_TERMS = ("angular", "ray")
"""``solver.centre_term`` values whose centre factor splits per frame."""
Keys = ObjectKeys
"""One object's keys: the factor constructors' :class:`~.factors.base.ObjectKeys` (the
default, ``Keys()``, is the batch solve's r0, t0, s0)."""


@dataclass
class Term:
    """One factor with what calibration needs: its term name (``t``, ``R``, ``sb``, ``s``,
    ``prior``), the frame position it belongs to (None: the whole object) and its degrees of
    freedom (independent residual directions one frame's noise can take; 0: not rescaled)."""

    name: str
    factor: gtsam.NonlinearFactor
    frame: int | None = None
    dof: int = 0
    kink: float | None = None


def frame_terms(problem: ObjectProblem, cfg: dict, i: int, keys: Keys = DEFAULT_KEYS,
                robust: bool = True) -> list[Term]:
    """The factors of detection ``i`` (a position in ``problem``'s arrays): centre ray,
    rotation (when predicted), box (when enabled), scale prior (when predicted and enabled).
    ``robust=False``: the same factors with the Huber kernels' Gaussian core only (what the
    covariance calibration of :mod:`.uncertainty` linearises).

    Raises:
        SolverError: a ``solver.centre_term`` other than :data:`SPLIT_CENTRE_TERMS`.
    """
    sol = cfg["solver"]
    noise = robust_noise if robust else gaussian_noise
    terms = [_ray_term(problem, cfg, i, keys, noise)]
    if problem.has_rotation[i]:
        terms.append(_rotation_term(problem, cfg, i, keys, noise))
    if sol["use_box_term"]:
        terms.append(_box_term(problem, cfg, i, keys, noise))
    if sol["use_scale_prior"] and problem.has_scale[i]:
        terms.append(_scale_term(problem, cfg, i, keys, noise))
    return terms


def object_terms(problem: ObjectProblem, cfg: dict, keys: Keys = DEFAULT_KEYS,
                 robust: bool = True) -> list[Term]:
    """Every detection's :func:`frame_terms` plus the weak priors and, on the batch keys, the
    problem's floor and layout priors (:func:`scene_prior_terms`)."""
    terms = [t for i in range(problem.n) for t in frame_terms(problem, cfg, i, keys, robust)]
    return terms + weak_priors(keys) + (scene_prior_terms(problem, cfg) if keys == DEFAULT_KEYS
                                        else [])


def scene_prior_terms(problem: ObjectProblem, cfg: dict) -> list[Term]:
    """The floor and layout priors of ``problem`` (when it carries them) on the batch keys,
    as the batch graph holds them."""
    w, rb, out = cfg["weights"], cfg["robust"], []
    if problem.floor is not None:
        up, height = problem.floor
        out.append(Term("prior", floor_factor(problem.verts, up, height,
                                              w["floor"] * problem.n, rb["floor"])))
    if problem.layout is not None:
        direction, up = problem.layout
        out.append(Term("prior", manhattan_factor(direction, up, w["manhattan"] * problem.n,
                                                  rb["manhattan"])))
    return out


def kink(weight: float, threshold: float) -> float:
    """The Huber kink ``k = sqrt(weight * threshold)`` of :func:`~.factors.base.robust_noise`
    in whitened units."""
    return float(np.sqrt(max(float(weight), MIN_WEIGHT) * threshold))


def gaussian_noise(weight: float, threshold: float,
                   unit_scale: np.ndarray) -> gtsam.noiseModel.Base:
    """The Gaussian core of :func:`~.factors.base.robust_noise` (same sigmas, no kernel)."""
    weight = max(float(weight), MIN_WEIGHT)
    sigmas = np.sqrt(threshold / weight) * np.asarray(unit_scale, dtype=float)
    return gtsam.noiseModel.Diagonal.Sigmas(sigmas)


def weak_priors(keys: Keys) -> list[Term]:
    """The batch solve's weak priors on the object's three variables."""
    iso = gtsam.noiseModel.Isotropic.Sigma
    return [Term("prior", gtsam.PriorFactorRot3(keys.rot, gtsam.Rot3(),
                                                iso(3, WEAK_SIGMAS["rot"]))),
            Term("prior", gtsam.PriorFactorPoint3(keys.centre, np.zeros(3),
                                                  iso(3, WEAK_SIGMAS["centre"]))),
            Term("prior", gtsam.PriorFactorVector(keys.logscale, np.zeros(3),
                                                  iso(3, WEAK_SIGMAS["logscale"])))]


def symmetry_of(problem: ObjectProblem, cfg: dict) -> str:
    """The symmetry the rotation term uses (``none`` when ``solver.use_symmetry`` is off)."""
    return problem.symmetry if cfg["solver"]["use_symmetry"] else "none"


def units_of(problem: ObjectProblem, cfg: dict) -> np.ndarray:
    """(N, 2) per-axis scale of the image residuals: 1 (pixels) or (W, H) (normalized)."""
    units = cfg["solver"]["image_units"]
    if units == "pixels":
        return np.ones((problem.n, 2))
    if units == "normalized":
        return problem.size.astype(float)
    raise SolverError(f"unknown solver.image_units '{units}' (pixels or normalized)")


def _ray_term(problem: ObjectProblem, cfg: dict, i: int, keys: Keys,
              noise_model=robust_noise) -> Term:
    sol, w, rb = cfg["solver"], cfg["weights"], cfg["robust"]
    mode = sol["centre_term"]
    if mode not in SPLIT_CENTRE_TERMS:
        raise SolverError(f"solver.centre_term '{mode}' has no per-frame form "
                          f"({', '.join(SPLIT_CENTRE_TERMS)})")
    origins, dirs = centre_rays(problem.K[i:i + 1], problem.T_cw[i:i + 1],
                                problem.centres[i:i + 1])
    min_depth, ref = float(sol["min_depth"]), float(sol["ray_ref_depth"])

    def residual(values: gtsam.Values, _want: bool):
        t = values.atPoint3(keys.centre)
        if mode == "ray":
            r, J = ray_residual(t, origins, dirs, min_depth)
        else:
            r, J = angular_ray_residual(t, origins, dirs, min_depth, ref)
        return r, [J]

    noise = noise_model(w["t"], rb["t"], np.ones(3))
    factor = custom_factor(noise, [keys.centre], [3], residual, f"ray factor {i}")
    return Term("t", factor, i, 2, kink(w["t"], rb["t"]))


def _rotation_term(problem: ObjectProblem, cfg: dict, i: int, keys: Keys,
                   noise_model=robust_noise) -> Term:
    symmetry = symmetry_of(problem, cfg)
    E_R, R_pred = problem.T_cw[i:i + 1, :3, :3], problem.rotations[i:i + 1]

    def residual(values: gtsam.Values, _want: bool):
        r, J = rotation_residual(values.atRot3(keys.rot).matrix(), E_R, R_pred, symmetry)
        return r, [J]

    rows = rows_per_frame(symmetry)
    noise = noise_model(cfg["weights"]["R"], cfg["robust"]["R"], np.ones(rows))
    factor = custom_factor(noise, [keys.rot], [3], residual, f"rotation factor {i}")
    return Term("R", factor, i, 2 if symmetry == "inf" else 3,
                kink(cfg["weights"]["R"], cfg["robust"]["R"]))


def _box_term(problem: ObjectProblem, cfg: dict, i: int, keys: Keys,
              noise_model=robust_noise) -> Term:
    sol = cfg["solver"]
    sl = slice(i, i + 1)
    mask = box_mask(problem.boxes[sl], problem.size[sl, 0], problem.size[sl, 1],
                    problem.box_kind, cfg["modal"]["border_margin"])
    verts, K, T_cw, boxes = problem.verts, problem.K[sl], problem.T_cw[sl], problem.boxes[sl]
    near = float(sol["near_clip"])

    def residual(values: gtsam.Values, want: bool):
        return box_residual(values.atRot3(keys.rot).matrix(), values.atPoint3(keys.centre),
                            values.atVector(keys.logscale), verts, K, T_cw, boxes, mask,
                            near, want)

    noise = noise_model(cfg["weights"]["sb"], cfg["robust"]["sb"],
                        np.tile(units_of(problem, cfg)[i], 2))
    factor = custom_factor(noise, [keys.rot, keys.centre, keys.logscale], [3, 3, 3], residual,
                           f"box factor {i}")
    return Term("sb", factor, i, int(mask.sum()), kink(cfg["weights"]["sb"],
                                                       cfg["robust"]["sb"]))


def _scale_term(problem: ObjectProblem, cfg: dict, i: int, keys: Keys,
                noise_model=robust_noise) -> Term:
    s_pred = problem.scales[i:i + 1]

    def residual(values: gtsam.Values, _want: bool):
        r, J = scale_residual(values.atVector(keys.logscale), s_pred)
        return r, [J]

    noise = noise_model(cfg["weights"]["s"], cfg["robust"]["s"], np.ones(3))
    factor = custom_factor(noise, [keys.logscale], [3], residual, f"scale prior {i}")
    return Term("s", factor, i, 3, kink(cfg["weights"]["s"], cfg["robust"]["s"]))
