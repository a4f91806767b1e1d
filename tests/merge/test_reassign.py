"""Reassignment (vid2cad_fg/merge/reassign.py): a neighbour's detection linked into a track
moves back to the neighbour; a detection that fits its own object stays."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tests.box_world import Obj, camera_at, make_video
from vid2cad_fg.associate.boxes import row_iou
from vid2cad_fg.core.config import default_config, merge
from vid2cad_fg.graph.solve import solve_object
from vid2cad_fg.merge.fragments import reassign_detections
from vid2cad_fg.merge.reassign import proposed_moves, reassigned
from vid2cad_fg.merge.verify import boxes_in
from vid2cad_fg.pipeline import problem_for

CFG = merge(default_config(), {"association": {"mode": "auto"}})
NEAR = CFG["solver"]["near_clip"]
SWAPPED = (4, 5, 6, 7)                   # the frames whose right-table detections are misfiled


@pytest.fixture(scope="module")
def two_tables():
    """Two tables 1.2 m apart seen in 12 frames; the right one's detections of four frames
    are in the left one's track (and missing from its own)."""
    cams = [camera_at([-0.6 + 0.1 * i, -0.5, 0.0], 0.0) for i in range(12)]
    left = Obj("table", np.array([-0.6, 0.3, 3.5]), s=np.array([1.0, 0.7, 0.8]))
    right = Obj("table", np.array([0.6, 0.3, 3.5]), s=np.array([1.0, 0.7, 0.8]))
    ds, truth = make_video([left, right], cams, noise=1.0, seed=3)
    tracks = [[], []]
    for f in ds.frames:
        for d in f.detections:
            j = truth[id(d)]
            tracks[0 if (j == 0 or f.index in SWAPPED) else 1].append((f.index, f.camera, d))
    problems = [problem_for(ds, CFG, obs) for obs in tracks]
    results = [solve_object(p, CFG) for p in problems]
    return ds, (left, right), problems, results, truth


def misfiled_rows(problem, truth) -> list[int]:
    """The rows of ``problem`` (the left track) that hold the right table's detections."""
    return [k for k, (_, _, d) in enumerate(problem.observations) if truth[id(d)] == 1]


def solve_all(ds, problems, results, margin=0.1):
    return reassigned(problems, results, lambda obs: problem_for(ds, CFG, obs),
                      lambda p: solve_object(p, CFG), margin, NEAR)


def test_row_iou_matches_hand_values():
    a = np.array([[0, 0, 2, 2], [0, 0, 1, 1], [0, 0, 0, 0]], float)
    b = np.array([[1, 1, 3, 3], [0, 0, 1, 1], [0, 0, 0, 0]], float)
    np.testing.assert_allclose(row_iou(a, b), [1 / 7, 1.0, 0.0])


def test_boxes_in_another_objects_frames_match_its_own_projection(two_tables):
    _, _, problems, results, _ = two_tables
    boxes, front = boxes_in(problems[1], results[1], problems[1], NEAR)
    assert front.all()
    assert np.median(row_iou(boxes, problems[1].boxes)) > 0.9   # 1 px noise: a close fit


def test_the_misfiled_detections_move_back(two_tables):
    ds, (left, right), problems, results, truth = two_tables
    assert [p.n for p in problems] == [16, 8]
    moves = proposed_moves(problems, results, 0.1, NEAR)
    rows = misfiled_rows(problems[0], truth)
    assert [(m.src, m.row, m.dst) for m in moves] == [(0, k, 1) for k in rows]
    out_p, out_r = solve_all(ds, problems, results)
    assert [p.n for p in out_p] == [12, 12]
    for p, r, obj in zip(out_p, out_r, (0, 1)):             # unchanged order, pure tracks
        assert {truth[id(d)] for _, _, d in p.observations} == {obj}
        assert np.linalg.norm(r.centre - (left, right)[obj].t) < 0.02


def test_nothing_moves_when_tracks_are_right(two_tables):
    ds, _, problems, results, _ = two_tables
    fixed, fixed_r = solve_all(ds, problems, results)
    assert proposed_moves(fixed, fixed_r, 0.1, NEAR) == []
    again, _ = solve_all(ds, fixed, fixed_r)
    assert [p.n for p in again] == [p.n for p in fixed]


def test_no_move_into_a_frame_the_other_object_already_has(two_tables):
    ds, _, problems, results, truth = two_tables
    # the right track holds a detection of the swapped frame too: nothing may go there
    misfiled = [problems[0].observations[k] for k in misfiled_rows(problems[0], truth)]
    right = problem_for(ds, CFG, sorted(problems[1].observations + misfiled,
                                        key=lambda o: o[0]))
    assert proposed_moves([problems[0], right], results, 0.1, NEAR) == []


def test_pipeline_step_reads_the_config(two_tables):
    ds, _, problems, results, _ = two_tables
    build = lambda obs: problem_for(ds, CFG, obs)
    out, _ = reassign_detections(problems, results, build, lambda p: solve_object(p, CFG), CFG)
    assert [p.n for p in out] == [12, 12]
    strict = merge(CFG, {"merge": {"reassign_margin": 1.01}})     # IoU gains are at most 1
    kept, _ = reassign_detections(problems, results, build, lambda p: solve_object(p, strict),
                                  strict)
    assert [p.n for p in kept] == [16, 8]


def test_an_object_whose_detections_all_move_is_dropped(two_tables):
    ds, _, problems, _, truth = two_tables
    rows = misfiled_rows(problems[0], truth)
    misfiled = [problems[0].observations[k] for k in rows]
    rest = [o for k, o in enumerate(problems[0].observations) if k not in rows]
    parts = [problem_for(ds, CFG, obs) for obs in (rest, problems[1].observations, misfiled)]
    solved = [solve_object(p, CFG) for p in parts]
    # the four-frame fragment's own solution is poor: 0.5 m off
    solved[2] = replace(solved[2], centre=solved[2].centre + [0.0, 0.0, 0.5])
    assert [p.n for p in parts] == [12, 8, 4]
    out_p, _ = solve_all(ds, parts, solved)
    assert [p.n for p in out_p] == [12, 12]
    assert {truth[id(d)] for _, _, d in out_p[1].observations} == {1}


# --- issue 20: one projection per object and frame, the same moves as pair by pair ------------

def _pairwise_moves(problems, results, margin, near):
    """The former O(objects^2) search, kept as the reference."""
    from vid2cad_fg.merge.reassign import Move
    from vid2cad_fg.merge.verify import projected_boxes

    best = {}
    for i, p in enumerate(problems):
        own = row_iou(projected_boxes(p, results[i], near), p.boxes)
        for j, q in enumerate(problems):
            if j == i:
                continue
            boxes, front = boxes_in(q, results[j], p, near)
            gain = np.where(front & ~np.isin(p.frames, q.frames),
                            row_iou(boxes, p.boxes) - own, -np.inf)
            for k in np.flatnonzero(gain >= margin):
                move = Move(i, int(k), j, float(gain[k]))
                if best.get((i, k), move).gain <= move.gain:
                    best[(i, k)] = move
    into = {}
    for move in best.values():
        key = (move.dst, int(problems[move.src].frames[move.row]))
        if into.get(key, move).gain <= move.gain:
            into[key] = move
    return sorted(into.values(), key=lambda m: (m.src, m.row))


@pytest.mark.parametrize("margin", [-0.5, 0.0, 0.1])
def test_moves_equal_the_pairwise_search(two_tables, tmp_path, margin):
    from vid2cad_fg.associate import associate
    from vid2cad_fg.io import parse_detections
    from vid2cad_fg.kit.synth.simulate import synth_video
    from vid2cad_fg.pipeline import build_problems

    _, _, problems, results, _ = two_tables
    moves = proposed_moves(problems, results, margin, NEAR)
    assert moves and moves == _pairwise_moves(problems, results, margin, NEAR)
    det, _ = synth_video(tmp_path, seed=6, n_objects=12, n_frames=15, profile="mask2cad")
    ds = parse_detections(det, base_dir=tmp_path)
    problems = build_problems(ds, CFG, associate(ds, CFG))
    results = [solve_object(p, CFG) for p in problems]
    moves = proposed_moves(problems, results, margin, NEAR)
    assert moves == _pairwise_moves(problems, results, margin, NEAR)
    assert margin >= 0 or moves         # a negative margin moves many: a real comparison


def test_no_objects_no_moves() -> None:
    """A video whose every detection was dropped before the solve has nothing to move (the
    projection table of no object used to fail to stack)."""
    assert proposed_moves([], [], margin=0.1, near=0.1) == []
    assert reassigned([], [], lambda obs: None, lambda p: None, 0.1, 0.1) == ([], [])


def test_a_move_that_drags_its_receiver_off_its_own_boxes_is_undone(two_tables):
    """The receiving object's re-solve is made to go 0.5 m astray: the receiving table's own
    detections no longer fit it, so the moves are undone and both objects stay as they were;
    without ``max_drop`` (the former rule) they are kept."""
    ds, _, problems, results, truth = two_tables
    build = lambda obs: problem_for(ds, CFG, obs)

    def astray(p):
        r = solve_object(p, CFG)
        whose = {truth[id(d)] for _, _, d in p.observations}
        grown = whose == {1} and p.n > problems[1].n
        return replace(r, centre=r.centre + [0.5, 0.0, 0.0]) if grown else r

    out_p, out_r = reassigned(problems, results, build, astray, 0.1, NEAR, max_drop=0.1)
    assert [p.n for p in out_p] == [16, 8]
    assert out_r[0] is results[0] and out_r[1] is results[1]
    kept, _ = reassigned(problems, results, build, astray, 0.1, NEAR)
    assert [p.n for p in kept] == [12, 12]


def test_only_the_moves_into_the_receiver_that_fails_are_undone(two_tables):
    """The right table split in two fragments, both receiving misfiled detections: the one
    whose re-solve goes astray keeps its detections and solution, the other takes its moves,
    and the source gives up only those."""
    ds, _, problems, results, _ = two_tables
    second = [o for o in problems[1].observations if o[0] < 8]
    third = [o for o in problems[1].observations if o[0] >= 8]
    parts = [problems[0], problem_for(ds, CFG, second), problem_for(ds, CFG, third)]
    solved = [results[0]] + [solve_object(p, CFG) for p in parts[1:]]
    moves = proposed_moves(parts, solved, 0.1, NEAR)
    into = {d: sum(m.dst == d for m in moves) for d in (1, 2)}
    assert into[1] > 0 and into[2] > 0 and len(moves) == into[1] + into[2]
    own = {id(o) for o in second}

    def astray(p):
        r = solve_object(p, CFG)
        grown = own < {id(o) for o in p.observations}
        return replace(r, centre=r.centre + [0.5, 0.0, 0.0]) if grown else r

    out_p, out_r = reassigned(parts, solved, lambda obs: problem_for(ds, CFG, obs), astray,
                              0.1, NEAR, max_drop=0.1)
    assert [p.n for p in out_p] == [16 - into[2], parts[1].n, parts[2].n + into[2]]
    assert out_r[1] is solved[1]
