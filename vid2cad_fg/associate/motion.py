"""Where a track's object should appear in a new frame: the tracker's motion model.

A tracked object is static in the world; only the camera moves. So the prediction for a new
frame is the reprojection of the track's 3D centre with that frame's camera:

* ``triangulated``: once the track's centre rays (:func:`centre_rays`) have enough baseline and
  parallax (the solver's degeneracy test, :func:`geometry_status`, at
  :data:`MIN_PARALLAX_DEG`), their robust intersection (:func:`triangulate_normal`) -- the running
  3D centre of the track -- if it lies in front of the cameras and reprojects onto the
  track's centres within :data:`MAX_CENTRE_ERROR`;
* ``ray``: before that, a point on the newest detection's centre ray at a single-view depth
  (object size over box size when the detection predicts a scale, else
  :data:`DEFAULT_DEPTH`). Under a pure camera rotation this is exact at any depth;
* ``2d``: the newest box as it is (``use_3d`` off).

A point less than ``min_depth`` in front of the new camera cannot be seen there: no prediction,
so the track is not linked in that frame (under a pure rotation this holds at any depth).

The box is the newest box moved to the predicted centre and scaled by the depth ratio
``z_last / z_new`` about it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..core.geometry import project_points
from ..core.rays import centre_rays, geometry_status, single_view_depth, triangulate_normal
from ..core.types import Camera, Detection, Observation
from .boxes import scale_about

MAX_RAYS = 64             # a track's centre is triangulated from at most this many rays
RAY_PREDICTION = True     # before triangulation, predict along the newest ray (else 2D)
DEFAULT_DEPTH = 2.0       # metres: single-view depth of a detection without a scale
BOX_DIAG_RATIO = 0.9      # projected box diagonal / (f * 3D diagonal / depth) of a box (the
                          #   solver's start uses 0.8: graph/init.py BOX_DEPTH_RATIO)
MIN_PARALLAX_DEG = 5.0    # a track is triangulated once its rays spread this much (or the
                          #   solver's degenerate.min_parallax_deg if larger): depth error is
                          #   about centre noise / parallax, so 2 degrees is too few for ~1
                          #   degree of detector noise
FAR = 1.0e4               # metres: the "point at infinity" of :func:`static_error`
STATIC_QUANTILE = 0.75    # :func:`reprojection_error` is this quantile of a track's errors
MAX_CENTRE_ERROR = 0.15   # a triangulated centre is used for prediction only if its
                          #   reprojection error (box diagonals) is at most this
MIN_BOX_DIAG = 0.05       # reprojection errors are over box diagonals of at least this
                          #   fraction of the image diagonal
COS_MARGIN = 1e-9         # RayTable.min_cos must exceed cos(min_parallax) by this to skip the
                          #   degeneracy test (rounding moves a cosine by ~1e-16)


@dataclass(frozen=True)
class Prediction:
    """A track's expected detection in a new frame.

    Attributes:
        box: (4,) pixels. centre: (2,) pixels. kind: ``triangulated``, ``ray`` or ``2d``.
    """

    box: np.ndarray
    centre: np.ndarray
    kind: str


class RayTable:
    """Per-observation arrays of a track, computed once per observation: the centre ray
    (:func:`centre_rays`), the camera, the detected centre and the error scales of
    :func:`reprojection_error`. The tracker keeps one per track and grows it as the track
    grows, so a refit does not rebuild them from the camera objects.

    Attributes (views of the first ``n`` rows): origins, dirs (N, 3); T_cw (N, 4, 4); K
    (N, 3, 3); centres (N, 2) pixels; box (N,) box diagonals; image (N,) image diagonals.
    :meth:`all_within` keeps the smallest cosine between two rows' ``dirs`` as rows come.
    """

    FIELDS = (("origins", (3,)), ("dirs", (3,)), ("T_cw", (4, 4)), ("K", (3, 3)),
              ("centres", (2,)), ("box", ()), ("image", ()))

    def __init__(self, obs: list[Observation] = (), capacity: int = 8) -> None:
        self.n = 0
        self._cos: float | None = 1.0        # min cosine of two of the first _cos_rows rows
        self._cos_rows = 0
        self._a = {k: np.empty((max(capacity, len(obs)), *shape)) for k, shape in self.FIELDS}
        self.extend(obs)

    def __len__(self) -> int:
        return self.n

    def extend(self, obs: list[Observation]) -> None:
        """Append the rows of ``obs``."""
        if not len(obs):
            return
        self._grow(self.n + len(obs))
        cams = [c for _, c, _ in obs]
        if all(c is cams[0] for c in cams):          # one frame's detections
            K = np.repeat(cams[0].K[None], len(cams), axis=0)
            T = np.repeat(cams[0].world_to_camera[None], len(cams), axis=0)
            image = np.hypot(cams[0].width, cams[0].height)
        else:
            K, T = np.array([c.K for c in cams]), np.array([c.world_to_camera for c in cams])
            image = [np.hypot(c.width, c.height) for c in cams]
        centres = np.array([d.center for _, _, d in obs])
        origins, dirs = centre_rays(K, T, centres)
        rows = slice(self.n, self.n + len(obs))
        for key, value in (("origins", origins), ("dirs", dirs), ("T_cw", T), ("K", K),
                           ("centres", centres)):
            self._a[key][rows] = value
        boxes = np.array([d.box for _, _, d in obs])
        side = boxes[:, 2:] - boxes[:, :2]
        # |side| summed as np.linalg.norm sums a 2-vector (the tests hold it bit for bit)
        self._a["box"][rows] = np.sqrt(side[:, 0] * side[:, 0] + side[:, 1] * side[:, 1])
        self._a["image"][rows] = image
        self.n += len(obs)

    def all_within(self, cos_bound: float) -> bool:
        """Whether the cosine between every two rows' ``dirs`` exceeds ``cos_bound`` (False
        for a :meth:`take`); see :func:`lower_cos`."""
        if self._cos is None or self._cos <= cos_bound:
            return False
        self._cos = lower_cos(self._a["dirs"][:self.n], self._cos, self._cos_rows)
        self._cos_rows = self.n
        return self._cos > cos_bound

    def _grow(self, need: int) -> None:
        cap = len(self._a["box"])
        if need > cap:
            cap = max(need, 2 * cap)
            for k, shape in self.FIELDS:
                new = np.empty((cap, *shape))
                new[:self.n] = self._a[k][:self.n]
                self._a[k] = new

    def __getattr__(self, key: str) -> np.ndarray:
        a = self.__dict__.get("_a")
        if a is None or key not in a:
            raise AttributeError(key)
        return a[key][:self.n]

    def take(self, rows: np.ndarray | slice) -> RayTable:
        """A table of the rows ``rows`` (indices or a slice)."""
        out = RayTable(capacity=0)
        out._a = {k: self._a[k][:self.n][rows] for k, _ in self.FIELDS}
        out.n = len(out._a["box"])
        out._cos = None
        return out


class RaySpread:
    """The unit directions of a track's centre rays, added one at a time (the tracker computes
    a frame's at once), for :meth:`all_within` without a :class:`RayTable`; their per-axis
    bounds answer most calls without numpy.

    Attributes: n, the number of directions.
    """

    def __init__(self) -> None:
        self.n = 0
        self._rows: list[np.ndarray] = []
        self._dirs = np.empty((0, 3))                 # the rows stacked so far
        self._lo: list[float] = []
        self._hi: list[float] = []
        self._cos, self._done = 1.0, 0

    def add(self, direction: np.ndarray) -> None:
        """Append a (3,) unit direction."""
        self._rows.append(direction)
        x = direction.tolist()
        if not self.n:
            self._lo, self._hi = x, list(x)
        lo, hi = self._lo, self._hi
        for k in range(3):
            if x[k] < lo[k]:
                lo[k] = x[k]
            elif x[k] > hi[k]:
                hi[k] = x[k]
        self.n += 1

    def all_within(self, cos_bound: float) -> bool:
        """Whether the cosine between every two directions exceeds ``cos_bound``: at once
        when the bounding box of the directions is small enough (every chord is at most its
        diagonal, and ``|a - b|^2 = 2 - 2 a.b`` for unit vectors; with a relative margin of
        1e-6), else exactly (:func:`lower_cos`)."""
        if self._cos <= cos_bound:
            return False
        (a, b, c), (d, e, f) = self._lo, self._hi
        diag2 = (d - a) * (d - a) + (e - b) * (e - b) + (f - c) * (f - c)
        if diag2 < (2.0 - 2.0 * cos_bound) * (1.0 - 1e-6):
            return True
        if len(self._dirs) < self.n:
            self._dirs = np.concatenate([self._dirs, np.stack(self._rows[len(self._dirs):])])
        self._cos, self._done = lower_cos(self._dirs, self._cos, self._done), self.n
        return self._cos > cos_bound


def lower_cos(dirs: np.ndarray, cos: float, done: int) -> float:
    """``cos`` (the smallest cosine between two of the first ``done`` rows of (N, 3) unit
    ``dirs``) lowered by the cosines of the later rows with every row: the smallest cosine
    of any two rows, kept as rows come. The products are rounded, so a caller compares it
    with a margin (:data:`COS_MARGIN`); once it fails a bound, it can only fail it again."""
    if done >= len(dirs) or len(dirs) < 2:
        return cos
    return min(cos, float(np.min(dirs @ dirs[done:].T)))


def track_centre(obs: list[Observation], min_baseline: float, min_parallax_deg: float,
                 min_depth: float, max_error: float = np.inf,
                 table: RayTable | None = None) -> np.ndarray | None:
    """(3,) robust intersection of the centre rays of a track, or None.

    None when the rays are degenerate (one frame, camera centres within ``min_baseline``, all
    rays within ``min_parallax_deg``), when the point is not at least ``min_depth`` in front
    of every camera that saw it, or when its :func:`reprojection_error` exceeds ``max_error``
    (noisy rays of little parallax meet near the cameras, where metric ray distances are
    small but reprojection errors are not). At most :data:`MAX_RAYS` rays, evenly spaced over
    the track, are used. ``table``: the :class:`RayTable` of ``obs``, if the caller keeps one;
    when every two of its rays are within ``min_parallax_deg`` (:func:`collinear`, by
    :data:`COS_MARGIN`), so are those of any subset: None at once, as the test would say.
    """
    return fit_centre(obs, min_baseline, min_parallax_deg, min_depth, max_error, table)[0]


def fit_centre(obs: list[Observation], min_baseline: float, min_parallax_deg: float,
               min_depth: float, max_error: float = np.inf,
               table: RayTable | None = None) -> tuple[np.ndarray | None, bool]:
    """:func:`track_centre`, and whether a None came from degenerate rays (True: the views
    cannot triangulate yet; False: they can, but no point in front of them fits them)."""
    if table is not None and collinear(table, min_parallax_deg):
        return None, True
    n = len(obs)
    idx = (np.unique(np.linspace(0, n - 1, MAX_RAYS).round().astype(int)) if n > MAX_RAYS
           else slice(None))                   # every row (what the spacing gives then)
    if table is None:
        table, idx = RayTable(obs[idx] if n <= MAX_RAYS else [obs[i] for i in idx]), slice(None)
    sub = table.take(idx)
    if geometry_status(sub.origins, sub.dirs, min_baseline, min_parallax_deg) is not None:
        return None, True
    X = triangulate_normal(sub.origins, sub.dirs)
    T = sub.T_cw
    if not np.all(T[:, 2, :3] @ X + T[:, 2, 3] > min_depth):
        return None, False
    return (X, False) if _reprojection_error(sub, X) <= max_error else (None, False)


def collinear(rays: RayTable | RaySpread, min_parallax_deg: float) -> bool:
    """Whether every two rays of ``rays`` (so of any subset of its rows) are surely within
    ``min_parallax_deg`` of each other: their cosines above the angle's by
    :data:`COS_MARGIN`, where rounding cannot move :func:`geometry_status`'s own test (which
    then finds them degenerate)."""
    return rays.all_within(_cos_bound(min_parallax_deg))


@lru_cache(maxsize=16)
def _cos_bound(min_parallax_deg: float) -> float:
    return math.cos(math.radians(min_parallax_deg)) + COS_MARGIN


def static_error(obs: list[Observation], min_baseline: float, min_depth: float,
                 table: RayTable | None = None) -> float:
    """How far a track is from one static 3D point: the :func:`reprojection_error` of the
    better of two candidates, the triangulated centre and a point at infinity along the mean
    centre ray (which explains any track with too little parallax to place it). ``table``:
    the :class:`RayTable` of ``obs``, if the caller keeps one.
    """
    table = table if table is not None else RayTable(obs)
    dirs = table.dirs
    mean_dir = dirs.sum(0) / max(np.linalg.norm(dirs.sum(0)), 1e-12)
    candidates = [table.origins.mean(0) + FAR * mean_dir]
    X = track_centre(obs, min_baseline, 0.0, min_depth, table=table)
    if X is not None:
        candidates.append(X)
    return min(_reprojection_error(table, Y) for Y in candidates)


def reprojection_error(obs: list[Observation], X: np.ndarray) -> float:
    """The :data:`STATIC_QUANTILE` quantile, over a track's N observations, of the distance of
    each detected centre from the world point ``X`` (3,) projected into its camera, in units
    of the detection's box diagonal (detector errors grow with the object's image size; at
    least :data:`MIN_BOX_DIAG` of the image diagonal); ``inf`` if ``X`` is behind a camera.
    The quantile tolerates a few wrong links in a long track, not in a short one."""
    return _reprojection_error(RayTable(obs), X)


def _reprojection_error(table: RayTable, X: np.ndarray) -> float:
    """:func:`reprojection_error` of the observations of ``table``."""
    T_cw = table.T_cw
    P = T_cw[:, :3, :3] @ X + T_cw[:, :3, 3]                        # (N, 3) camera frame
    if not np.all(P[:, 2] > 0):
        return float("inf")
    q = np.einsum("nij,nj->ni", table.K, P)
    err = np.linalg.norm(q[:, :2] / q[:, 2:] - table.centres, axis=1)
    scale = np.maximum(table.box, MIN_BOX_DIAG * table.image)
    return quantile(err / scale, STATIC_QUANTILE)


def quantile(values: np.ndarray, q: float) -> float:
    """``float(np.quantile(values, q))`` of (N,) finite values (N >= 1; the default
    ``linear`` method, the same operations, so the same rounding) from one sort, without
    numpy's general machinery (most of a refit's cost); non-finite values go to numpy."""
    n = len(values)
    if not np.isfinite(values).all():
        return float(np.quantile(values, q))
    v = np.sort(values)
    at = (n - 1) * q                                  # the virtual index
    if at >= n - 1:
        return float(v[-1])
    i = math.floor(at)
    a, b, t = float(v[i]), float(v[i + 1]), at - i
    d = b - a
    return b - d * (1 - t) if t >= 0.5 else a + d * t


def single_view_point(camera: Camera, det: Detection) -> np.ndarray:
    """(3,) a world point on the centre ray of ``det`` at its single-view depth.

    The depth (along the optical axis) is ``BOX_DIAG_RATIO * f * d3 / d2``
    (:func:`~vid2cad_fg.core.rays.single_view_depth`) with ``d3`` the object's 3D diagonal for
    a unit-diagonal CAD, ``|s| / sqrt(3)``, and ``d2`` the box diagonal; :data:`DEFAULT_DEPTH`
    without a predicted scale.
    """
    depth = DEFAULT_DEPTH
    d2 = float(np.linalg.norm(det.box[2:] - det.box[:2]))
    if det.scale is not None and d2 > 1.0:
        f = 0.5 * (camera.K[0, 0] + camera.K[1, 1])
        depth = single_view_depth(f, float(np.linalg.norm(det.scale)), d2, BOX_DIAG_RATIO,
                                  np.sqrt(3.0))
    cam = np.linalg.solve(camera.K, np.array([det.center[0], det.center[1], 1.0]))
    R, t = camera.world_to_camera[:3, :3], camera.world_to_camera[:3, 3]
    return R.T @ (cam * depth - t)          # cam has z = 1, so cam * depth is at that depth


def camera_depth(camera: Camera, X: np.ndarray) -> float:
    """Depth (camera z) of the world point ``X`` (3,) in ``camera``."""
    T = camera.world_to_camera
    return float(T[2, :3] @ X + T[2, 3])


def predict(last: Observation, centre: np.ndarray | None, camera: Camera, use_3d: bool,
            min_depth: float) -> Prediction | None:
    """The expected detection of a track in ``camera``, or None if it cannot be seen there.

    Parameters
    ----------
    last : the track's newest observation ``(frame index, camera, detection)``.
    centre : (3,) its triangulated world centre, or None.
    camera : the new frame's camera.
    use_3d : reproject 3D points (else always the newest box).
    min_depth : metres; a 3D point nearer than this to the new camera (or behind it) is not
        visible, so the track cannot be matched (None).
    """
    _, last_cam, det = last
    flat = Prediction(np.asarray(det.box, float), np.asarray(det.center, float), "2d")
    if not use_3d:
        return flat
    kind, X = ("triangulated", centre) if centre is not None else ("ray", None)
    if X is None and RAY_PREDICTION:
        X = single_view_point(last_cam, det)
    if X is None:
        return flat
    z_new, z_last = camera_depth(camera, X), max(camera_depth(last_cam, X), min_depth)
    if z_new <= min_depth:
        return None
    c = project_points(camera.K, camera.world_to_camera, X[None])[0]
    return Prediction(scale_about(det.box, det.center, z_last / z_new, c), c, kind)
