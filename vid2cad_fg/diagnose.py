"""What a solve did, in words: drop reasons, per-class summaries, and warnings about input
that runs but is likely wrong (inverted poses, objects behind the cameras).

Everything here returns strings; :func:`vid2cad_fg.pipeline.solve` logs the warnings and the
CLI prints the rest.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

import numpy as np

from .core.types import DetectionSet
from .io.poses import intrinsics_problem

INVERTED_MARGIN = 0.1   # the inverted poses' down axes must agree this much better (resultant
                        #   length, 0..1) than the given ones before the poses are called
                        #   inverted. Simulated handheld videos, seeds 100-159 (none used to
                        #   choose it): 0 of 60 correct trajectories flagged, 34 of 60 inverted
                        #   ones (the others turn too little to tell); examples/rendered_room:
                        #   0.93 given vs 0.32 inverted (python tools/check_inverted_poses.py)
MIN_POSE_FRAMES = 5     # fewer frames: no judgement on the poses
DEGENERATE = ("single-frame", "static-camera", "collinear-views", "behind-cameras")
CAD_WITHOUT_MESHES = ("the CAD library has no mesh files (ids and codes only): every object is "
                      "solved as its class's canonical box; give cad_models entries with a "
                      "'path' to a mesh file")


def down_axis_agreement(rotations: Sequence[np.ndarray]) -> float:
    """Resultant length in [0, 1] of the cameras' down axes (+y, the second column of each
    (3, 3) camera-to-world rotation) over the frames: 1 when they all point the same way.

    Gravity is fixed in any world frame and a handheld or mounted camera keeps its image rows
    roughly level, so true camera-to-world poses give a value near 1 whenever the camera
    turns; inverted ones (world-to-camera read as camera-to-world) turn that axis with it.
    """
    axes = np.array([np.asarray(R)[:3, 1] for R in rotations])
    return float(np.linalg.norm(axes.mean(axis=0))) if len(axes) else 1.0


def poses_look_inverted(camera_to_world: Sequence[np.ndarray]) -> tuple[bool, float, float]:
    """Whether the (4, 4) poses look like world-to-camera matrices given as camera-to-world.

    Returns:
        (verdict, agreement of the given poses, agreement of their inverses), see
        :func:`down_axis_agreement`.
    """
    rotations = [np.asarray(T)[:3, :3] for T in camera_to_world]
    given = down_axis_agreement(rotations)
    inverse = down_axis_agreement([R.T for R in rotations])
    verdict = len(rotations) >= MIN_POSE_FRAMES and inverse > given + INVERTED_MARGIN
    return verdict, given, inverse


def solve_warnings(detections: DetectionSet, objects: Sequence[dict]) -> list[str]:
    """One-line warnings about a solved video: inverted poses, intrinsics that do not fit
    the image size, most objects behind the cameras, and a CAD library without meshes."""
    out = []
    inverted, given, inverse = poses_look_inverted(
        [f.camera.camera_to_world for f in detections.frames])
    if inverted:
        out.append(f"the camera poses look inverted: their down axes agree {given:.2f}, their "
                   f"inverses' {inverse:.2f} (1 = level camera); are they world-to-camera "
                   "where camera-to-world is expected? (docs/formats.md, Conventions)")
    if detections.frames:
        cam = detections.frames[0].camera
        problem = intrinsics_problem(cam.K, cam.width, cam.height)
        if problem:
            out.append(f"the intrinsics do not fit the {cam.width}x{cam.height} images: "
                       f"{problem}")
    behind = sum(o.get("status") == "behind-cameras" for o in objects)
    if objects and behind * 2 >= len(objects) and behind:
        out.append(f"{behind} of {len(objects)} objects are behind the cameras: check that "
                   "the poses are camera-to-world and the camera looks along +z (OpenCV)")
    if detections.cad_models and all(m.path is None for m in detections.cad_models):
        out.append(CAD_WITHOUT_MESHES)
    return out


DROP_REASONS = ("below-score-threshold", "too-short", "low-score", "not-static", "weak-in-track",
                "short-weak")
"""Every ``reason`` code of a ``dropped`` record (docs/formats.md)."""


def drop_reason(record: dict, cfg: dict) -> str:
    """The reason of an alignments.json ``dropped`` record, in words with the config keys."""
    return _reason_texts(cfg).get(record["reason"], record["reason"])


def _reason_texts(cfg: dict) -> dict[str, str]:
    """Reason code -> words, with the values of the config keys involved."""
    t, m = cfg.get("track", {}), cfg.get("merge", {})
    return {
        "below-score-threshold": f"scores below track.score_threshold="
                                 f"{t.get('score_threshold')} (never tracked)",
        "too-short": f"fewer detections than track.min_length={t.get('min_length')}",
        "low-score": f"mean score below track.min_mean_score={t.get('min_mean_score')}",
        "not-static": "its centres fit no static 3D point (a moving object, a tracking "
                      "mix-up or wrong poses)",
        "weak-in-track": f"scores below track.min_relative_score="
                         f"{t.get('min_relative_score')} times its track's median score",
        "short-weak": f"fewer than merge.min_detections={m.get('min_detections')} detections "
                      f"and mean score below merge.short_min_score={m.get('short_min_score')}",
    }


def describe_drop(record: dict, cfg: dict) -> str:
    """``chair: 1 detection (frame 12, mean score 0.41) dropped by the tracker: <reason>``."""
    n, frames = record["n_detections"], record["frames"]
    shown = ", ".join(str(f) for f in frames[:8]) + (", ..." if len(frames) > 8 else "")
    stage = "the tracker" if record["stage"] == "track" else "fragment merging"
    return (f"{record['class']}: {n} detection{'s' if n != 1 else ''} "
            f"(frame{'s' if len(frames) != 1 else ''} {shown}, mean score "
            f"{record['mean_score']:.2f}) dropped by {stage}: {drop_reason(record, cfg)}")


DEGENERATE_TEXT = {
    "single-frame": "seen in one frame: depth from its box and predicted scale only",
    "static-camera": "the camera did not move while it was seen: no triangulation",
    "collinear-views": "no parallax on it: depth from its box and predicted scale only",
    "behind-cameras": "its centre rays meet behind the cameras (poses inverted?)",
}


def describe_degenerate(obj: dict) -> str | None:
    """``3 chair: single-frame (seen in one frame: ...)`` for a degenerate object, else None."""
    text = DEGENERATE_TEXT.get(obj.get("status"))
    if text is None:
        return None
    return f"{obj['id']} {obj['class']}: {obj['status']} ({text})"


def class_summary(objects: Sequence[dict], dropped: Sequence[dict]) -> list[str]:
    """One line per class: objects by status, and groups dropped by reason."""
    classes = sorted({o["class"] for o in objects} | {d["class"] for d in dropped})
    out = []
    for cls in classes:
        status = Counter(o["status"] for o in objects if o["class"] == cls)
        reasons = Counter(d["reason"] for d in dropped if d["class"] == cls)
        n = sum(status.values())
        line = f"{cls}: {n} object{'s' if n != 1 else ''}"
        if status:
            line += " (" + ", ".join(f"{k} {v}" for k, v in sorted(status.items())) + ")"
        if reasons:
            line += "; dropped " + ", ".join(f"{k} {v}" for k, v in sorted(reasons.items()))
        out.append(line)
    return out


def detection_summary(doc: dict) -> list[str]:
    """Per class of a detections.json document: detections, frames with one, best score."""
    frames = doc.get("frames", [])
    per: dict[str, list] = {}
    for k, f in enumerate(frames):
        for d in f.get("detections", []):
            per.setdefault(d["class"], []).append((k, d["score"]))
    empty = sum(not f.get("detections") for f in frames)
    out = [f"{cls}: {len(v)} detections in {len({k for k, _ in v})} of {len(frames)} frames, "
           f"best score {max(s for _, s in v):.2f}" for cls, v in sorted(per.items())]
    out.append(f"{empty} of {len(frames)} frames without a detection")
    return out
