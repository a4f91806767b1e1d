"""vid2cad_fg.solve over whole videos: parallel = serial, CAD geometry, output keys."""

from __future__ import annotations

import numpy as np
import pytest

import vid2cad_fg
from vid2cad_fg.core.errors import InputError
from vid2cad_fg.io import parse_detections, parse_scene


@pytest.fixture
def video(noisy_video):
    """The session's noisy simulated video (tests/conftest.py)."""
    det, folder = noisy_video.det, noisy_video.folder
    return parse_detections(det, file="d.json", base_dir=folder), noisy_video.scene, det, folder


def test_parallel_equals_serial(video):
    ds, _, _, _ = video
    serial = vid2cad_fg.solve(ds, {"solver": {"workers": 1}})
    parallel = vid2cad_fg.solve(ds, {"solver": {"workers": 2, "parallel_min_frames": 0}})
    assert len(serial.objects) == len(parallel.objects) > 1
    for a, b in zip(serial.objects, parallel.objects):
        assert np.allclose(a["t"], b["t"]) and np.allclose(a["q"], b["q"])


def test_a_costly_video_switches_to_the_pool_midway(video, monkeypatch):
    """Below parallel_min_frames, the measured cost of the first objects decides (issue 20)."""
    from vid2cad_fg import pipeline

    ds, _, _, _ = video
    serial = vid2cad_fg.solve(ds, {"solver": {"workers": 1}})
    pooled = []
    real = pipeline._pooled
    monkeypatch.setattr(pipeline, "_pooled", lambda probs, *a: pooled.append(len(probs))
                        or real(probs, *a))
    monkeypatch.setattr(pipeline, "POOL_WORTH_S", 0.0)       # any cost is worth a pool
    switched = vid2cad_fg.solve(ds, {"solver": {"workers": 2}})
    assert pooled and pooled[0] < len(switched.objects) + 2
    for a, b in zip(serial.objects, switched.objects):
        assert np.allclose(a["t"], b["t"]) and np.allclose(a["q"], b["q"])
    pooled.clear()
    monkeypatch.setattr(pipeline, "POOL_WORTH_S", 1e9)       # never worth it
    vid2cad_fg.solve(ds, {"solver": {"workers": 2}})
    assert not pooled


def test_output_is_a_valid_prediction_file(video):
    ds, scene, _, _ = video
    doc = vid2cad_fg.solve(ds).to_json()
    pred = parse_scene(doc, file="alignments.json")
    assert len(pred.objects) == len(doc["objects"])
    assert doc["config"]["weights"] == {"t": 7.0, "kappa": 3.0, "R": 1.0, "sb": 10.0,
                                        "floor": 10.0, "manhattan": 10.0, "s": 0.3}
    assert all(isinstance(o["on_floor"], bool) for o in doc["objects"])
    assert all(isinstance(o["wall_aligned"], bool) for o in doc["objects"])
    # t is the CAD origin: the box centre differs from it by R diag(s) c for an off-centre CAD
    gt = {o["cad_id"]: o for o in scene["objects"]}
    for obj in doc["objects"]:
        assert obj["cad_id"] in gt
        assert not np.allclose(obj["t"], obj["box_centre"], atol=1e-3)


def _without_track_ids(det: dict, frames) -> dict:
    det = {**det, "frames": [dict(f) for f in det["frames"]]}
    for i in frames:
        det["frames"][i]["detections"] = [{k: v for k, v in d.items() if k != "track_id"}
                                          for d in det["frames"][i]["detections"]]
    return det


def test_given_association_skips_detections_without_track_id(video):
    _, _, det, folder = video
    given = {"association": {"mode": "given"}}
    full = vid2cad_fg.solve(parse_detections(det, file="d.json", base_dir=folder), given)
    part = vid2cad_fg.solve(parse_detections(_without_track_ids(det, [0, 1]), file="d.json",
                                             base_dir=folder), given)
    dropped = len(det["frames"][0]["detections"]) + len(det["frames"][1]["detections"])
    assert dropped > 0
    n = sum(o["n_frames"] for o in full.objects)
    assert sum(o["n_frames"] for o in part.objects) == n - dropped


def test_given_association_needs_track_ids(video):
    _, _, det, folder = video
    ds = parse_detections(_without_track_ids(det, range(len(det["frames"]))), file="d.json",
                          base_dir=folder)
    with pytest.raises(InputError, match="track_id"):
        vid2cad_fg.solve(ds, {"association": {"mode": "given"}})
    assert vid2cad_fg.solve(ds).objects          # the default (auto) needs none


def test_ablations_change_the_graph(video):
    ds, _, _, _ = video
    full = vid2cad_fg.solve(ds).objects
    no_box = vid2cad_fg.solve(ds, {"solver": {"use_box_term": False}}).objects
    no_prior = vid2cad_fg.solve(ds, {"solver": {"use_scale_prior": False}}).objects
    assert any(not np.allclose(a["s"], b["s"]) for a, b in zip(full, no_box))
    assert any(not np.allclose(a["s"], b["s"]) for a, b in zip(full, no_prior))


def _with_false_pairs(det: dict, n_pairs: int, score: float = 0.5) -> dict:
    """``n_pairs`` false positives of ``score``, each seen in two successive frames at the
    same box."""
    det = {**det, "frames": [dict(f, detections=list(f["detections"])) for f in det["frames"]]}
    rng = np.random.default_rng(0)
    for k in range(n_pairs):
        i = 3 * k
        x, y = rng.uniform([60, 60], [det["frames"][i]["width"] - 60, 300])
        fp = {"class": "lamp", "score": score, "box": [x - 40, y - 50, x + 40, y + 50]}
        det["frames"][i]["detections"].append(fp)
        det["frames"][i + 1]["detections"].append(dict(fp))
    return det


def test_objects_of_fewer_than_min_detections_are_dropped_after_merging(video):
    _, _, det, folder = video
    ds = parse_detections(_with_false_pairs(det, 4), file="d.json", base_dir=folder)
    keep_all = vid2cad_fg.solve(ds, {"merge": {"min_detections": 1}}).objects
    default = vid2cad_fg.solve(ds).objects
    assert any(o["class"] == "lamp" for o in keep_all)           # the tracker keeps the pairs
    assert not any(o["class"] == "lamp" for o in default)        # ... the merger drops them
    assert all(o["n_frames"] >= 3 for o in default)
    truth = {d["track_id"] for f in det["frames"] for d in f["detections"]}
    assert len(default) == len(truth)


def test_short_objects_are_kept_when_their_detections_score_high(video):
    _, _, det, folder = video
    confident = parse_detections(_with_false_pairs(det, 4, score=0.9), file="d.json",
                                 base_dir=folder)
    alone = {"merge": {"verify": False}}     # verify may join two pairs into one 4-frame lamp
    kept = vid2cad_fg.solve(confident, alone).objects            # short_min_score 0.7
    keep_all = vid2cad_fg.solve(confident, {"merge": {"verify": False, "min_detections": 1}}).objects
    n_lamps = sum(o["class"] == "lamp" for o in keep_all)
    assert n_lamps > 0 and sum(o["class"] == "lamp" for o in kept) == n_lamps
    assert all(o["n_frames"] < 3 for o in kept if o["class"] == "lamp")     # all short
    strict = vid2cad_fg.solve(confident, {"merge": {"verify": False, "short_min_score": 2.0}}).objects
    assert not any(o["class"] == "lamp" for o in strict)


def test_detections_solver_config_sits_between_defaults_and_the_callers(video):
    _, _, det, folder = video
    ds = parse_detections({**det, "solver_config": {"weights": {"sb": 2.0, "R": 4.0}}},
                          file="d.json", base_dir=folder)
    weights = vid2cad_fg.solve(ds, {"weights": {"R": 0.5}}).config["weights"]
    assert weights["sb"] == 2.0 and weights["R"] == 0.5 and weights["t"] == 7.0


def test_automatic_association_gives_the_same_bits_with_its_passes_pooled(tmp_path,
                                                                          monkeypatch):
    """The merging, reassignment and scene-prior batches (and verification's solves ahead)
    go to the one process pool of the solve, and change no bit of the output."""
    from vid2cad_fg import pipeline
    from vid2cad_fg.kit.synth.simulate import synth_video

    det, _ = synth_video(tmp_path, seed=0, n_objects=10, n_frames=30, profile="medium")
    ds = parse_detections(det, file="d.json", base_dir=tmp_path)
    cfg = {"association": {"mode": "auto"}, "solver": {"workers": 2},
           "track": {"max_unseen": 0}}        # fragments at each re-entry: merging re-solves
    monkeypatch.setattr(pipeline, "POOL_WORTH_S", 1e9)       # never worth a pool
    serial = vid2cad_fg.solve(ds, cfg)
    batches, real = [], pipeline.Runner.map

    def counted(self, fn, tasks, weights):
        batches.append((fn.__name__, len(tasks), self._pool is not None))
        return real(self, fn, tasks, weights)

    monkeypatch.setattr(pipeline.Runner, "map", counted)
    monkeypatch.setattr(pipeline, "POOL_WORTH_S", 0.0)       # any cost is worth a pool
    monkeypatch.setattr(pipeline, "POOL_REUSE_S", 0.0)
    pooled = vid2cad_fg.solve(ds, cfg)
    assert {name for name, n, _ in batches if n > 1} >= {"_solve_one", "_accepted"}
    assert all(open_ for name, n, open_ in batches if n > 1)
    assert pooled.objects == serial.objects and pooled.dropped == serial.dropped


def test_runner_maps_in_order_in_process_or_pooled(monkeypatch):
    from vid2cad_fg import pipeline

    tasks = [(k,) for k in range(7)]
    with pipeline.Runner(1) as one:
        assert one.map(_square, tasks, [1] * 7) == [k * k for k in range(7)]
        assert one._pool is None
    monkeypatch.setattr(pipeline, "POOL_WORTH_S", 0.0)
    with pipeline.Runner(2) as two:
        two.rate = 1.0                                    # measured: anything pays
        assert two.map(_square, tasks, [1] * 7) == [k * k for k in range(7)]
        assert two._pool is not None
    assert two._pool is None                              # closed with the solve


def _square(args: tuple) -> int:
    return args[0] * args[0]
