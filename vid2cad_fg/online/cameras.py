"""Camera poses as variables in the online mapper (``cameras.refine``; docs/online.md).

Each accepted frame's camera becomes a ``Pose3`` variable ``x_k`` (camera -> world, ``k``
the frame's position in the stream, as :func:`~vid2cad_fg.graph.scene.camera_key` numbers
the frames of a file) in the mapper's iSAM2, with the batch refinement's ``odometry``
model's factors whatever ``cameras.model`` says (:func:`~vid2cad_fg.graph.scene.add_camera_factors`;
the ``drift`` model is used by :meth:`OnlineCameras.finish` only): a prior at the given pose, sigmas
``sqrt(prior^2 + k drift^2)``, and a between-factor from the previous frame at the given
relative motion. Each object's summary in the mapper (docs/online.md) is linearised on the
camera keys of its frames at their current estimates, so every re-linearisation refines the
recent cameras with the objects. The camera variables stay in the iSAM2 (a chain: a new
frame touches the recent cliques).
:meth:`OnlineCameras.finish` runs the batch's joint solve on the finished objects, the
cameras started at the online estimates.
"""

from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np

from ..core.types import Frame
from ..graph import ObjectKeys, ObjectProblem, ObjectResult, add_object_factors
from ..graph.scene import (
    camera_key,
    detection_problem,
    odometry_sigmas,
    prior_sigmas,
    refine_scene,
)

__all__ = ["OnlineCameras"]

CAMERA_CHR = gtsam.Symbol(camera_key(0)).chr()   # the symbol character of camera keys


class OnlineCameras:
    """The camera chain of one mapper: frame indices, given poses and their factors.

    Args:
        cfg: the mapper's resolved configuration (``cameras`` sigmas, ``solver``, ...).
    """

    def __init__(self, cfg: dict):
        self.cfg = cfg
        self.frames: list[int] = []            # frame index of each position
        self.given: list[np.ndarray] = []      # (4, 4) given camera -> world per position
        self.position: dict[int, int] = {}     # frame index -> position
        self.start: list[gtsam.Pose3] = []     # the value each camera entered the iSAM2 at

    def add_frame(self, values: gtsam.Values, frame: Frame, isam: gtsam.ISAM2) -> None:
        """Register the frame's camera and put its variable into the next iSAM2 update's
        ``values``: at the previous camera's current estimate moved by the given relative
        motion (the given pose for the first frame); :meth:`add_factors` adds its factors."""
        k = len(self.frames)
        pose = np.asarray(frame.camera.camera_to_world, dtype=float)
        start = gtsam.Pose3(pose)
        if k:
            step = gtsam.Pose3(self.given[k - 1]).between(start)
            start = self.pose(k - 1, isam).compose(step)
        self.frames.append(int(frame.index))
        self.given.append(pose)
        self.start.append(start)
        self.position[int(frame.index)] = k
        values.insert(camera_key(k), start)

    def add_factors(self, graph: gtsam.NonlinearFactorGraph) -> None:
        """The latest frame's prior and odometry into the update's ``graph``, after the
        objects' factors (the mapper maps the first new factor indices to its objects)."""
        self._factors(graph, len(self.frames) - 1)

    def _factors(self, graph: gtsam.NonlinearFactorGraph, k: int) -> None:
        """Camera ``k``'s prior and the between-factor from camera ``k - 1``."""
        cams = self.cfg["cameras"]
        given = gtsam.Pose3(self.given[k])
        graph.add(gtsam.PriorFactorPose3(camera_key(k), given,
                                         gtsam.noiseModel.Diagonal.Sigmas(prior_sigmas(cams, k))))
        if k:
            odometry = gtsam.noiseModel.Diagonal.Sigmas(odometry_sigmas(cams))
            previous = gtsam.Pose3(self.given[k - 1])
            graph.add(gtsam.BetweenFactorPose3(camera_key(k - 1), camera_key(k),
                                               previous.between(given), odometry))

    def reinsert_values(self, values: gtsam.Values, old: gtsam.ISAM2) -> None:
        """Every camera so far into a rebuilt iSAM2's first ``values``, at its estimate in
        the ``old`` iSAM2 (where it has one; else where it entered), which then stands for
        the camera until the new iSAM2 holds it (:meth:`pose`)."""
        for k in range(len(self.frames)):
            key = camera_key(k)
            try:
                self.start[k] = old.calculateEstimatePose3(key) if old.valueExists(key) \
                    else self.start[k]
            except RuntimeError:            # the old estimator cannot say: where it entered
                pass
            values.insert(key, self.start[k])

    def reinsert_factors(self, graph: gtsam.NonlinearFactorGraph) -> None:
        """Every camera's prior and odometry into a rebuilt iSAM2's first ``graph``."""
        for k in range(len(self.given)):
            self._factors(graph, k)

    def pose(self, k: int, isam: gtsam.ISAM2) -> gtsam.Pose3:
        """Camera ``k``'s current estimate: the iSAM2's, or the value it enters the iSAM2 at
        for a camera the iSAM2 does not hold yet (added in the update being built)."""
        key = camera_key(k)
        if isam.valueExists(key):
            return isam.calculateEstimatePose3(key)
        return self.start[k]

    def insert_current(self, values: gtsam.Values, graph: gtsam.NonlinearFactorGraph,
                       isam: gtsam.ISAM2) -> set[int]:
        """Insert into ``values`` the current estimate of every camera ``graph`` touches that
        ``values`` lacks; the camera keys of ``graph``."""
        touched = {key for key in graph.keyVector() if gtsam.Symbol(key).chr() == CAMERA_CHR}
        for key in touched:
            if not values.exists(key):
                values.insert(key, self.pose(gtsam.Symbol(key).index(), isam))
        return touched

    def current(self, problem: ObjectProblem, isam: gtsam.ISAM2) -> ObjectProblem:
        """``problem`` with the world -> camera of its frames at the current estimates."""
        T_cw = [self.pose(self.position[int(f)], isam).inverse().matrix()
                for f in problem.frames]
        return replace(problem, T_cw=np.stack(T_cw) if T_cw else problem.T_cw)

    def add_object_factors(self, graph: gtsam.NonlinearFactorGraph, problem: ObjectProblem,
                           keys: ObjectKeys, aux: np.ndarray) -> None:
        """``problem``'s image terms on ``keys``, one detection at a time on the camera
        key of its frame (``aux``: (N,) the detections' auxiliary ids)."""
        for j in range(problem.n):
            add_object_factors(graph, detection_problem(problem, j), self.cfg, keys=keys,
                               cameras=[camera_key(self.position[int(problem.frames[j])])],
                               aux_ids=np.asarray(aux)[j:j + 1])

    def estimates(self, values: gtsam.Values) -> np.ndarray:
        """(T, 4, 4) the current camera -> world estimates from the iSAM2's ``values``
        ((0, 4, 4) before the first frame)."""
        if not self.frames:
            return np.empty((0, 4, 4))
        return np.stack([values.atPose3(camera_key(k)).matrix()
                         for k in range(len(self.frames))])

    def refined(self, problem: ObjectProblem, poses: np.ndarray) -> ObjectProblem:
        """``problem`` with the world -> camera of its frames from (T, 4, 4) camera -> world
        ``poses`` (positions as in :attr:`frames`)."""
        T_cw = [np.linalg.inv(poses[self.position[int(f)]]) for f in problem.frames]
        return replace(problem, T_cw=np.stack(T_cw) if T_cw else problem.T_cw)

    def json(self, poses: np.ndarray) -> list[dict]:
        """The alignments.json ``cameras`` list of (T, 4, 4) camera -> world ``poses``."""
        return [{"frame": f, "camera_to_world": T.tolist()} for f, T in zip(self.frames, poses)]

    def finish(self, problems: list[ObjectProblem], results: list[ObjectResult],
               start: np.ndarray) -> tuple[list[ObjectProblem], list[ObjectResult], list[dict]]:
        """The batch joint solve (:func:`~vid2cad_fg.graph.scene.refine_scene`) of the
        finished objects (solved on the given poses) with every camera, started at the
        (T, 4, 4) online estimates ``start``: the refined problems, results and the
        ``cameras`` list (no frames: everything as it is, no cameras)."""
        if not self.frames:
            return problems, results, []
        out = refine_scene(problems, results, np.array(self.frames, dtype=int),
                           np.stack(self.given), self.cfg, start=start)
        return out.problems, out.results, self.json(out.poses)
