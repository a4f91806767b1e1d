"""A false positive linked into a well-detected track (track.min_relative_score)."""

from __future__ import annotations

import numpy as np

import vid2cad_fg
from tests.box_world import Obj, make_video, sideways
from vid2cad_fg.core.geometry import quat_to_matrix, rot_y, rotation_angle

GHOSTS = (6, 13)


def ghosted_video():
    """Three objects; in frames 6 and 13 the table's detection is a weak ghost: its box 1.3x
    too large, its rotation 50 degrees off, its scale 1.6x, score 0.28 (a false positive the
    tracker links into the table's track: the box overlaps the prediction)."""
    objs = [Obj("chair", np.array([-0.3, 0.3, 3.0])),
            Obj("table", np.array([0.5, -0.2, 4.0]), s=np.full(3, 1.2), R=rot_y(0.3)),
            Obj("chair", np.array([1.0, 0.2, 2.5]))]
    ds, truth = make_video(objs, sideways(20, 0.05))
    for f in GHOSTS:
        (det,) = [d for d in ds.frames[f].detections if truth[id(d)] == 1]
        mid = 0.5 * (det.box[:2] + det.box[2:])
        det.box = np.concatenate([mid + 1.3 * (det.box[:2] - mid), mid + 1.3 * (det.box[2:] - mid)])
        det.rotation = det.rotation @ rot_y(np.radians(50.0))
        det.scale = det.scale * 1.6
        det.score = 0.28
    return ds, objs[1]


def table_errors(cfg: dict) -> tuple[float, float, float, list[int]]:
    ds, table = ghosted_video()
    (out,) = [o for o in vid2cad_fg.solve(ds, {"association": {"mode": "auto"}, **cfg}).objects
              if o["class"] == "table"]
    t_err = float(np.linalg.norm(np.subtract(out["t"], table.t)))
    r_err = float(np.degrees(rotation_angle(quat_to_matrix(out["q"]), table.R)))
    s_err = float(np.max(np.abs(np.divide(out["s"], table.s) - 1.0)))
    return t_err, r_err, s_err, out["frames"]


def test_ghosts_leave_the_track_and_the_table_is_exact():
    t_err, r_err, s_err, frames = table_errors({"track": {"min_relative_score": 0.5}})
    assert not set(GHOSTS) & set(frames) and len(frames) == 18
    assert t_err < 1e-4 and r_err < 0.01 and s_err < 1e-4          # noise-free: exact


def test_by_default_the_ghosts_pull_the_table():
    """The rule is off by default (it did not win on the confirmation seeds)."""
    t_err, r_err, s_err, frames = table_errors({})
    assert set(GHOSTS) <= set(frames)
    assert r_err > 1.0 and t_err > 1e-3 and s_err > 1e-3           # 1.6 deg, 9 mm, 0.4 %
