"""The paper's single-frame Mask2CAD baselines (Sec. 4.1, Tab. 1 b2-b5).

Every kept detection of every frame becomes one 3D object on its own:

* rotation ``R = E_R^T R_i`` (the predicted CAD -> camera rotation lifted to the world;
  identity without a prediction); CAD by the detection's own vote (shape code or ``cad_id``);
* variant ``pred`` (b4/b5): the predicted scale (class average where missing) and the depth
  along the ray through the predicted centre that minimises the L1 box reprojection residual
  (paper Sec. 3.3, "Deriving object depth from a single image"): a coarse-to-fine grid search
  over 0.1-20 m (resolution ~3e-6 of the depth);
* variant ``truth`` (b1, a benchmark oracle): the ground-truth scale and the ground-truth
  depth of the box centre (Mask2CAD as its paper evaluates it), from a ``truth`` table;
* variant ``avg`` (b2/b3): the class-average depth ``single_frame.average_depth`` and the
  class-average scale (``single_frame.average_scale[class]``, else the vocabulary's class
  sizes ``vid2cad_fg.core.classes.CLASS_SIZES`` divided by the CAD's extent, else 1).

Depth is the paper's beta: the camera z of the box centre, ``centre = o + beta E_R^T K^-1 [c; 1]``.
Association ``given`` keeps the detections that carry a ``track_id`` (the paper's ground-truth
association, b2/b4); ``auto`` keeps those scoring at least ``single_frame.score_threshold``
(b3/b5). Duplicates are then removed by the 3D clustering of the fragment merger
(``merge`` thresholds, 40 cm / 40 deg / 40 %), keeping the top-scored object of each cluster
(when ``merge.enabled``).
"""

from __future__ import annotations

import numpy as np

from ..cad.mesh import CadModel, model_for
from ..cad.vote import vote_cad
from ..core.classes import CLASS_SIZES
from ..core.errors import ConfigError
from ..core.geometry import matrix_to_quat
from ..core.types import Camera, Detection, DetectionSet, Frame
from ..graph.factors.box import box_mask
from ..merge.cluster import ClusterThresholds, Estimate, cluster_objects

DEPTH_RANGE = (0.1, 20.0)   # metres searched by the box-reprojection depth
GRID_POINTS = 32            # depths per level of the coarse-to-fine search
REFINE_LEVELS = 4           # levels after the first (geometric) grid
VARIANTS = ("pred", "avg", "truth")


def single_frame_objects(detections: DetectionSet, cfg: dict, variant: str,
                         truth: dict | None = None) -> list[dict]:
    """One alignments.json object per kept detection, duplicates removed.

    Args:
        detections: a validated detection set.
        cfg: the resolved configuration (sections ``association``, ``single_frame``,
            ``merge``, ``solver``, ``modal``, ``cad``, ``cad_vote``, ``weights``).
        variant: ``pred`` (b4/b5: predicted scale, depth by box reprojection), ``avg``
            (b2/b3: class-average depth and scale) or ``truth`` (b1).
        truth: for ``truth``: track id -> ((3,) world box centre, (3,) scale) of the
            ground-truth object; detections whose track id is not in it are skipped.

    Returns:
        Object dicts (docs/formats.md keys plus ``n_frames``, ``frames``, ``cost``, ``iterations``,
        ``status`` ``single-frame``, ``box_centre``, ``track_ids``; ``cost`` is a_sb times
        the L1 box residual at the chosen depth), in descending score with duplicate removal,
        else in frame order.
    """
    if variant not in VARIANTS:
        raise ConfigError(f"unknown single-frame variant '{variant}' (pred, avg or truth)")
    truth = truth or {}
    models: dict = {}
    pairs = [(f, d) for f, d in kept_detections(detections, cfg)
             if variant != "truth" or d.track_id in truth]
    views = [frame_view(detections, cfg, variant, frame, det, models,
                        truth.get(det.track_id)) for frame, det in pairs]
    if not views:
        return []
    batch = _stack(views)
    depth = np.array([v.get("depth", float(cfg["single_frame"]["average_depth"]))
                      for v in views])
    search = (variant == "pred") & batch["mask"].any(axis=1)
    if search.any():
        depth[search] = box_depth(*(batch[k][search] for k in BATCH_KEYS), batch["near"])
    cost = box_costs(depth[:, None], *(batch[k] for k in BATCH_KEYS), batch["near"])[:, 0]
    objects = [object_dict(v, d, c * float(cfg["weights"]["sb"]))
               for v, d, c in zip(views, depth, cost)]
    objects = remove_duplicates(objects, cfg) if cfg["merge"]["enabled"] else objects
    for i, obj in enumerate(objects):
        obj["id"] = i
    return objects


def kept_detections(detections: DetectionSet, cfg: dict) -> list[tuple[Frame, Detection]]:
    """(frame, detection) pairs kept by the association mode (``given``: with a track id;
    ``auto``: score >= ``single_frame.score_threshold``)."""
    mode = cfg["association"]["mode"]
    if mode == "given":
        return [(f, d) for f in detections.frames for d in f.detections
                if d.track_id is not None]
    if mode == "auto":
        thr = float(cfg["single_frame"]["score_threshold"])
        return [(f, d) for f in detections.frames for d in f.detections if d.score >= thr]
    raise ConfigError(f"unknown association.mode '{mode}' (auto or given)")


def remove_duplicates(objects: list[dict], cfg: dict) -> list[dict]:
    """The top-scored object of each 3D cluster (paper Sec. 4.1, "Duplicate removal")."""
    estimates = [Estimate.from_json(o) for o in objects]
    clusters = cluster_objects(estimates, ClusterThresholds.from_config(cfg))
    return [objects[members[0]] for members in clusters]


def frame_view(detections: DetectionSet, cfg: dict, variant: str, frame: Frame,
               det: Detection, models: dict, truth: tuple | None = None) -> dict:
    """Everything about one detection that fixes its object up to the depth.

    ``models`` caches cad id -> (CadModel, symmetry); ``truth`` is the object's (box centre,
    scale) for variant ``truth``, which also sets key ``depth``. Keys: the object's ``R`` (3, 3) world,
    ``s`` (3,), ``model``, and the camera-frame arrays of :func:`box_costs`: ``ray`` (3,)
    ``K^-1 [c; 1]``, ``V`` (M, 3) CAD vertices about the box centre in the camera frame,
    ``K``, ``box``, ``mask``, ``units`` (4,).
    """
    cad_id = vote_cad([det], detections.cad_models, det.cls, cfg["cad_vote"]["use_shape_code"])
    model, symmetry = _model(detections, cad_id, cfg, models)
    cam = frame.camera
    E_R = cam.world_to_camera[:3, :3]
    R_cam = det.rotation if det.rotation is not None else E_R     # world identity if absent
    s = (np.asarray(det.scale, dtype=float) if variant == "pred" and det.scale is not None
         else class_scale(det.cls, model, cfg))
    extra = {}
    if variant == "truth":
        s = np.asarray(truth[1], dtype=float)
        extra["depth"] = float(cam.world_to_camera[2, :3] @ truth[0] + cam.world_to_camera[2, 3])
    mask = box_mask(det.box[None], np.array([cam.width]), np.array([cam.height]),
                    detections.boxes, cfg["modal"]["border_margin"])[0]
    return {"frame": frame, "det": det, "cad_id": cad_id, "symmetry": symmetry,
            "model": model, "R": E_R.T @ R_cam, "s": s, "E_R": E_R,
            "ray": np.linalg.solve(cam.K, np.array([det.center[0], det.center[1], 1.0])),
            "V": (model.vertices - model.box_center) @ (R_cam * s).T,
            "K": cam.K, "box": det.box, "mask": mask,
            "units": _units(cam, cfg["solver"]["image_units"]),
            "near": float(cfg["solver"]["near_clip"]), **extra}


BATCH_KEYS = ("ray", "V", "K", "box", "mask", "units")


def _stack(views: list[dict]) -> dict:
    """Stack the views' arrays; vertex sets are padded by repeating their first vertex
    (which changes no projected box)."""
    m = max(len(v["V"]) for v in views)
    out = {k: np.stack([v[k] for v in views]) for k in BATCH_KEYS if k != "V"}
    out["V"] = np.stack([np.concatenate([v["V"], np.repeat(v["V"][:1], m - len(v["V"]), 0)])
                         for v in views])
    out["near"] = views[0]["near"]
    return out


def object_dict(view: dict, depth: float, cost: float) -> dict:
    """The alignments.json object of a view with its box centre at ``depth``."""
    frame, det, R, s = view["frame"], view["det"], view["R"], view["s"]
    centre = frame.camera.center + depth * (view["E_R"].T @ view["ray"])
    return {"id": 0, "class": det.cls, "cad_id": view["cad_id"], "symmetry": view["symmetry"],
            "score": float(det.score), "t": (centre - R @ (s * view["model"].box_center)).tolist(),
            "q": matrix_to_quat(R).tolist(), "s": s.tolist(), "n_frames": 1,
            "frames": [int(frame.index)], "cost": float(cost), "iterations": 0,
            "status": "single-frame", "box_centre": centre.tolist(),
            "track_ids": [det.track_id] if det.track_id is not None else []}


def box_depth(ray: np.ndarray, V: np.ndarray, K: np.ndarray, box: np.ndarray,
              mask: np.ndarray, units: np.ndarray, near: float) -> np.ndarray:
    """(D,) depths (camera z of the box centre, metres) minimising each L1 box residual.

    A geometric grid over :data:`DEPTH_RANGE`, then :data:`REFINE_LEVELS` linear grids
    between the neighbours of the best depth so far; arguments as :func:`box_costs`.
    """
    d = len(ray)
    grid = np.broadcast_to(np.geomspace(*DEPTH_RANGE, GRID_POINTS), (d, GRID_POINTS))
    rows = np.arange(d)
    for level in range(REFINE_LEVELS + 1):
        i = np.argmin(box_costs(grid, ray, V, K, box, mask, units, near), axis=1)
        if level == REFINE_LEVELS:
            break
        lo = grid[rows, np.maximum(i - 1, 0)]
        hi = grid[rows, np.minimum(i + 1, GRID_POINTS - 1)]
        grid = lo[:, None] + (hi - lo)[:, None] * np.linspace(0.0, 1.0, GRID_POINTS)
    return grid[rows, i]


def box_costs(depths: np.ndarray, ray: np.ndarray, V: np.ndarray, K: np.ndarray,
              box: np.ndarray, mask: np.ndarray, units: np.ndarray, near: float) -> np.ndarray:
    """(D, G) L1 box residuals (image units) of D detections with the centre at (D, G) depths.

    Args:
        depths: (D, G) metres. ray: (D, 3) ``K^-1 [c; 1]``. V: (D, M, 3) camera-frame CAD
            vertices about the box centre. K: (D, 3, 3). box: (D, 4) pixels. mask: (D, 4)
            sides that count. units: (D, 4) divisors. near: depth clamp, metres.
    """
    P = depths[..., None, None] * ray[:, None, None, :] + V[:, None]   # (D, G, M, 3)
    z = np.maximum(P[..., 2], near)
    k = K[:, None, None]
    u = (k[..., 0, 0] * P[..., 0] + k[..., 0, 1] * P[..., 1]) / z + k[..., 0, 2]
    v = k[..., 1, 1] * P[..., 1] / z + k[..., 1, 2]
    sides = np.stack([u.min(2), v.min(2), u.max(2), v.max(2)], axis=2)  # (D, G, 4)
    return (np.abs(sides - box[:, None]) * (mask / units)[:, None]).sum(2)


def class_scale(cls: str, model: CadModel, cfg: dict) -> np.ndarray:
    """(3,) class-average scale: the config's table, else the class's typical size
    (:data:`~vid2cad_fg.core.classes.CLASS_SIZES`) over the CAD's extent, else ones."""
    table = cfg["single_frame"]["average_scale"] or {}
    if cls in table:
        try:
            s = np.broadcast_to(np.asarray(table[cls], dtype=float), (3,)).copy()
        except (TypeError, ValueError):
            s = np.zeros(3)
        if not np.all(np.isfinite(s) & (s > 0)):
            raise ConfigError(f"config key 'single_frame.average_scale.{cls}' must be a positive "
                              f"number or three, got {table[cls]!r}")
        return s
    if cls in CLASS_SIZES:
        extent = np.asarray(CLASS_SIZES[cls][0], dtype=float)
        return extent / np.maximum(model.box_max - model.box_min, 1e-9)
    return np.ones(3)


def _model(detections: DetectionSet, cad_id: str | None, cfg: dict,
           cache: dict) -> tuple[CadModel, str]:
    if cad_id not in cache:
        cache[cad_id] = model_for(detections.cad_by_id().get(cad_id),
                                  cfg["cad"]["vertex_count"])
    return cache[cad_id]


def _units(cam: Camera, units: str) -> np.ndarray:
    if units == "pixels":
        return np.ones(4)
    if units == "normalized":
        return np.array([cam.width, cam.height, cam.width, cam.height], dtype=float)
    raise ConfigError(f"unknown solver.image_units '{units}' (pixels or normalized)")
