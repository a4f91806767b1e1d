"""The scene priors as hypotheses: kept only where the object's own data accept them, so a
noise-free video comes out exact whatever the room breaks of the priors' assumptions."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tests.box_world import Obj, make_video, sideways
from tests.graph.priors.test_walls import FLIP, ROOM, rotation_errors
from vid2cad_fg.core.config import default_config, merge
from vid2cad_fg.core.geometry import rot_y
from vid2cad_fg.eval.scan2cad import evaluate
from vid2cad_fg.graph.solve import data_cost, solve_object
from vid2cad_fg.io import parse_detections, parse_scene
from vid2cad_fg.kit.synth.room import ALIGNED, VARIANTS
from vid2cad_fg.kit.synth.simulate import generate
from vid2cad_fg.pipeline import solve

TURN = np.radians(14.0)       # table 0 stands this far off the walls


def off_wall_scene():
    """Four tables, table 0 turned by TURN off the room's walls, the others along them."""
    objs = [Obj("table", np.array([-1.2 + 0.8 * k, 0.5, 3.5 + 0.4 * (k % 2)]),
                R=FLIP @ rot_y(ROOM + k * np.pi / 2 + (TURN if k == 0 else 0.0)))
            for k in range(4)]
    ds, truth = make_video(objs, sideways(12, 0.08, yaw_step=0.01, x0=-0.4))
    for frame in ds.frames:
        for det in frame.detections:
            det.track_id = truth[id(det)]
    return ds, objs


def config(**manhattan) -> dict:
    return merge(default_config(), {"association": {"mode": "given"},
                                    "floor": {"enabled": False}, "manhattan": manhattan})


def test_an_object_off_the_walls_keeps_the_yaw_its_frames_agree_on():
    ds, objs = off_wall_scene()
    err, flags = rotation_errors(solve(ds, config()), objs)
    assert np.all(err < 1e-3) and not flags[0]
    forced, flags = rotation_errors(solve(ds, config(max_cost_increase=1e9)), objs)
    assert flags[0] and forced[0] > 5.0               # snapped to a wall: what it costs


def test_data_cost_leaves_the_priors_out():
    ds, _ = off_wall_scene()
    result = solve(ds, config(max_cost_increase=1e9))
    p, = (q for q in result.problems if q.track_ids == [1])
    obj = next(o for o in result.objects if o["track_ids"] == [1])
    assert obj["wall_aligned"] and p.layout is not None
    free = solve_object(replace(p, layout=None), result.config)
    assert data_cost(p, result.config, free) == pytest.approx(
        data_cost(replace(p, layout=None), result.config, free))
    assert data_cost(p, result.config, free) < 1e-4   # noise-free: ~0 (the weak priors)


@pytest.mark.parametrize("mode", ["given", "auto"])
def test_noise_free_rooms_that_break_the_priors_come_out_exact(tmp_path, mode):
    """Free-standing wall-class furniture at any yaw, displays and bins on other furniture:
    with the default configuration every object is within 2 cm / 2 deg / 2 %, as with the
    priors off."""
    broken = {"free": 0, "stacked": 0}
    on = {"association": {"mode": mode}, "solver": {"workers": 1}}
    off = {**on, "floor": {"enabled": False}, "manhattan": {"enabled": False}}
    for seed in (2, 8, 10):
        video = generate(tmp_path / str(seed), seed=seed, n_objects=8, n_frames=30,
                         profile="clean", variant="unaligned")
        broken["stacked"] += sum(o.support is not None for o in video.objects)
        broken["free"] += sum(o.cls in ALIGNED and o.support is None and not o.wall
                              and _off_grid(o.R) > 5.0 for o in video.objects)
        det = parse_detections(video.detections, file="d", base_dir=tmp_path / str(seed))
        gt = parse_scene(video.scene, file="gt")
        for cfg in (on, off):
            pred = parse_scene(solve(det, cfg).to_json(), file="a")
            ev = evaluate(gt, pred, t_thr=0.02, r_thr=2.0, s_thr=0.02)
            assert sum(ev.n_correct.values()) == len(gt.objects), (seed, cfg)
    assert broken["free"] >= 2 and broken["stacked"] >= 2      # the rooms do break them
    assert VARIANTS["unaligned"].free_yaw > 0


def _off_grid(R: np.ndarray) -> float:
    """Degrees from the nearest multiple of 90 of an upright z-up object's yaw."""
    yaw = np.degrees(np.arctan2(R[1, 0], R[0, 0])) % 90.0
    return float(min(yaw, 90.0 - yaw))


