"""The factor graph of CAD objects seen in posed video: terms usable in anyone's gtsam graph.

Conventions (every constructor below; details and an example in ``docs/factors.md``):

* Object variables, named by :class:`ObjectKeys` (:meth:`ObjectKeys.for_object` for object i;
  the defaults r0, t0, s0 are the batch solve's): ``Rot3`` R, CAD -> world; ``Point3`` t, the
  world position of the CAD's box centre in metres; ``Vector3`` log s, the log of the per-axis
  scale along the CAD axes. The paper form's per-frame auxiliaries are ``keys.kappa(f)``
  (Vector2, pixels) and ``keys.beta(f)`` (Vector1 u, depth ``min_depth + exp(u)`` metres).
* Cameras, in the image terms (centre, box, rotation): either a constant (N, 4, 4) stack of
  ``T_cw`` (world -> camera, ``X_c = T_cw X_w``), or N keys of ``Pose3`` variables holding
  ``T_wc`` (camera -> world, gtsam's usual pose and what a SLAM system holds).
* Jacobians follow gtsam's retractions: ``Rot3`` ``R Exp(w)`` (right perturbation, ``w`` about
  the CAD axes), ``Pose3`` ``T_wc Exp([omega, v])`` (right perturbation, rotation first, both
  in the camera frame), points and vectors ``x + d``.
* Units: centre terms in metres (``ray``; ``angular`` in metres at a reference depth) or
  pixels (``paper``'s kappa, ``reprojection``), box sides in pixels, both divisible by the
  image size (``unit_scale``); rotation in Frobenius units; scale in scale units; floor in
  metres; layout as the sine of the yaw. Each term is robust (:func:`robust_noise`: cost
  ``weight * |r|`` beyond ``threshold``, quadratic below).

:func:`add_object_factors` adds all enabled terms of one object (an :class:`ObjectProblem`)
under given keys and cameras to a given graph; :func:`add_weak_priors`,
:func:`insert_object_values` and :func:`object_estimate` complete it. :func:`solve_object` is
the per-object batch solve built on the same functions.
"""

from .factors.base import (
    DEFAULT_KEYS,
    Cameras,
    ObjectKeys,
    camera_keys,
    custom_factor,
    robust_noise,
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
from .problem import ObjectProblem
from .solve import (
    WEAK_SIGMAS,
    ObjectResult,
    add_object_factors,
    add_weak_priors,
    insert_auxiliaries,
    insert_object_values,
    object_estimate,
    solve_object,
)

__all__ = [
    "DEFAULT_KEYS",
    "WEAK_SIGMAS",
    "Cameras",
    "ObjectKeys",
    "ObjectProblem",
    "ObjectResult",
    "add_object_factors",
    "add_weak_priors",
    "box_factor",
    "box_mask",
    "camera_keys",
    "centre_ray_factor",
    "centre_rays",
    "custom_factor",
    "floor_factor",
    "insert_auxiliaries",
    "insert_object_values",
    "manhattan_factor",
    "object_estimate",
    "paper_centre_factors",
    "ray_factor",
    "reprojection_factors",
    "robust_noise",
    "rotation_factor",
    "scale_factor",
    "solve_object",
]
