"""The online mapper (vid2cad_fg/online): equal to the batch solve on a clean video, objects
appear once observable, fragments merge online, bad frames change nothing."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from vid2cad_fg.core.errors import ConfigError, InputError
from vid2cad_fg.graph.factors.centre import centre_rays
from vid2cad_fg.graph.init import geometry_status
from vid2cad_fg.io import parse_detections
from vid2cad_fg.online import OnlineMapper
from vid2cad_fg.pipeline import solve

from .helpers import assert_close_objects, comparable, header, video

ONE = {"solver": {"workers": 1}}
GIVEN = {"solver": {"workers": 1}, "association": {"mode": "given"}}


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    folder = tmp_path_factory.mktemp("clean")
    return folder, video(folder, seed=1, n_objects=4, n_frames=20)


def _fed(folder, doc, config=ONE, frames=None):
    mapper = OnlineMapper(header(doc), config, base_dir=folder)
    updates = [mapper.add_frame(f) for f in (doc["frames"] if frames is None else frames)]
    return mapper, updates


def test_finish_equals_the_batch_solve_on_a_clean_video(clean):
    folder, doc = clean
    mapper, _ = _fed(folder, doc)
    online = mapper.finish()
    batch = solve(parse_detections(doc, base_dir=folder), ONE).to_json()
    assert len(online["objects"]) == len(batch["objects"]) >= 3
    assert_close_objects(online["objects"], batch["objects"], 1e-4, 1e-4)
    assert online["dropped"] == batch["dropped"]
    assert online["config"] == batch["config"]


def test_finish_maps_the_online_ids_to_its_own(clean):
    folder, doc = clean
    mapper, _ = _fed(folder, doc)
    online = mapper.result()["objects"]
    final = mapper.finish()
    ids = final["solver"]["online"]["final_ids"]
    assert len(online) >= 3 and set(ids) >= {str(o["id"]) for o in online}
    mapped = [ids[str(o["id"])] for o in online]
    assert sorted(mapped) == list(range(len(final["objects"])))    # one to one here
    for o, i in zip(online, mapped):
        assert set(o["frames"]) <= set(final["objects"][i]["frames"])
        assert o["class"] == final["objects"][i]["class"]


def test_result_holds_the_online_estimates_with_their_ids(clean):
    folder, doc = clean
    mapper, updates = _fed(folder, doc)
    created = [i for u in updates for i in u.created]
    gone = {i for u in updates for i in u.dropped}
    result = mapper.result()
    assert sorted(o["id"] for o in result["objects"]) == sorted(set(created) - gone)
    assert {o["status"] for o in result["objects"]} <= {"online", "frozen"}
    batch = solve(parse_detections(doc, base_dir=folder), ONE).to_json()
    # a clean video: the online estimates are the truth too, to the millimetre
    by_frames = {tuple(o["frames"]): o for o in batch["objects"]}
    for o in result["objects"]:
        twin = by_frames[tuple(o["frames"])]
        assert np.abs(np.subtract(o["t"], twin["t"])).max() < 5e-3


def test_result_halfway_holds_the_objects_seen_so_far(clean):
    folder, doc = clean
    half = len(doc["frames"]) // 2
    mapper, _ = _fed(folder, doc, frames=doc["frames"][:half])
    doc_half = mapper.result()
    last = doc["frames"][half - 1]["index"]
    assert doc_half["objects"]
    assert all(max(o["frames"]) <= last for o in doc_half["objects"])
    assert doc_half["solver"]["online"]["frames"] == half


def _without_scales(doc: dict) -> dict:
    doc = copy.deepcopy(doc)
    for f in doc["frames"]:
        for d in f["detections"]:
            d.pop("scale", None)
    return doc


def _first_observable(doc: dict, track_id, folder, cfg_deg=(0.02, 2.0)):
    """The frame index at which the track's centre rays first have enough parallax."""
    ds = parse_detections(doc, base_dir=folder)
    K, T, c, frames = [], [], [], []
    for f in ds.frames:
        for d in f.detections:
            if d.track_id == track_id:
                K.append(f.camera.K)
                T.append(f.camera.world_to_camera)
                c.append(d.center)
                frames.append(f.index)
                o, r = centre_rays(np.stack(K), np.stack(T), np.stack(c))
                if len(frames) >= 2 and geometry_status(o, r, *cfg_deg) is None:
                    return f.index
    return None


UNLIMITED = {**GIVEN, "online": {"max_new_per_frame": 1000}}


def _created_at(mapper, updates) -> dict:
    """track id -> frame index at which its object was created."""
    objects = {o["id"]: o for o in mapper.result()["objects"]}
    return {objects[oid]["track_ids"][0]: u.frame for u in updates for oid in u.created}


def test_objects_appear_once_observable_not_before(clean):
    folder, doc = clean
    doc = _without_scales(doc)        # no scale prior: parallax alone makes them observable
    created_at = _created_at(*_fed(folder, doc, UNLIMITED))
    assert len(created_at) >= 3
    for track, frame in created_at.items():
        assert frame == _first_observable(doc, track, folder)


def test_start_solves_beyond_the_per_frame_budget_wait_for_the_next_frames(clean):
    folder, doc = clean
    doc = _without_scales(doc)
    free = _created_at(*_fed(folder, doc, UNLIMITED))
    mapper, updates = _fed(folder, doc, {**GIVEN, "online": {"max_new_per_frame": 1}})
    assert max(len(u.created) for u in updates) == 1
    budgeted = _created_at(mapper, updates)
    assert set(budgeted) == set(free)
    assert all(budgeted[k] >= free[k] for k in free)
    frames = [f["index"] for f in doc["frames"]]
    order = sorted(free, key=lambda k: free[k])     # the oldest waiting track goes first
    assert [budgeted[k] for k in order] == sorted(budgeted.values())
    assert any(budgeted[k] > free[k] for k in free) == \
        (len(set(free.values())) < len(free)), frames


def test_a_predicted_scale_makes_an_object_enter_at_its_second_detection(clean):
    folder, doc = clean
    mapper, updates = _fed(folder, doc, UNLIMITED)
    objects = {o["id"]: o for o in mapper.result()["objects"]}
    for u in updates:
        for oid in u.created:
            assert u.frame == objects[oid]["frames"][1]


def test_two_fragments_of_one_object_merge_online(clean):
    folder, doc = clean
    doc = copy.deepcopy(doc)
    counts = {}
    for f in doc["frames"]:
        for d in f["detections"]:
            counts[d["track_id"]] = counts.get(d["track_id"], 0) + 1
    track = max(counts, key=counts.get)         # the longest track, cut in two
    seen = 0
    for f in doc["frames"]:
        for d in f["detections"]:
            if d["track_id"] == track:
                seen += 1
                if seen > counts[track] // 2:
                    d["track_id"] = "fragment"
    mapper, updates = _fed(folder, doc, GIVEN)
    merges = [m for u in updates for m in u.merged]
    assert len(merges) == 1
    (merge,) = merges
    objects = {o["id"]: o for o in mapper.result()["objects"]}
    assert merge["from"][0] not in objects
    assert sorted(map(str, objects[merge["into"]]["track_ids"])) == sorted(
        [str(track), "fragment"])
    assert objects[merge["into"]]["n_frames"] == counts[track]
    no_merge, _ = _fed(folder, doc, {**GIVEN, "online": {"merge": False}})
    assert len(no_merge.result()["objects"]) == len(objects) + 1


def _bad(frame: dict, kind: str) -> tuple[dict, str]:
    frame = copy.deepcopy(frame)
    if kind == "pose":
        frame["camera_to_world"][0][0] = 3.0
        return frame, "camera_to_world"
    if kind == "intrinsics":
        frame["K"][0][0] = -5.0
        return frame, "K"
    box = frame["detections"][0]["box"]
    box[0], box[2] = box[2], box[0]
    return frame, "detections[0].box"


@pytest.mark.parametrize("kind", ["pose", "intrinsics", "detection"])
def test_a_bad_frame_raises_and_changes_nothing(clean, kind):
    folder, doc = clean
    frames = doc["frames"]
    mapper, _ = _fed(folder, doc, frames=frames[:6])
    before = comparable(mapper.result())
    bad, field = _bad(frames[6], kind)
    with pytest.raises(InputError) as err:
        mapper.add_frame(bad)
    assert err.value.path.startswith(f"frames[6].{field}")
    assert comparable(mapper.result()) == before
    for f in frames[6:]:
        mapper.add_frame(f)                     # the next good frame is accepted
    clean_run, _ = _fed(folder, doc)
    assert comparable(mapper.result()) == comparable(clean_run.result())


@pytest.mark.parametrize("index", ["repeat", "earlier"])
def test_frames_out_of_order_or_repeated_are_an_error(clean, index):
    folder, doc = clean
    frames = doc["frames"]
    mapper, _ = _fed(folder, doc, frames=frames[:5])
    before = comparable(mapper.result())
    frame = copy.deepcopy(frames[5])
    frame["index"] = frames[4]["index"] if index == "repeat" else frames[2]["index"]
    with pytest.raises(InputError) as err:
        mapper.add_frame(frame)
    assert err.value.path == "frames[5].index"
    assert "in order" in str(err.value)
    assert comparable(mapper.result()) == before
    mapper.add_frame(frames[5])


def test_a_bad_header_or_method_is_refused(clean):
    folder, doc = clean
    with pytest.raises(InputError, match="frames"):
        OnlineMapper(doc, base_dir=folder)
    with pytest.raises(InputError, match="version"):
        OnlineMapper({**header(doc), "version": 7}, base_dir=folder)
    with pytest.raises(ConfigError, match="fg"):
        OnlineMapper(header(doc), {"solver": {"method": "paper-gd"}}, base_dir=folder)


def test_ended_objects_are_frozen_and_leave_the_estimator(clean):
    folder, doc = clean
    # objects out of view stay live for track.max_unseen frames: count those frames as misses
    mapper, updates = _fed(folder, doc, {**ONE, "track": {"max_gap": 1, "max_unseen": 0}})
    last = {}                       # object id -> its last event: frozen or back (merged)
    for u in updates:
        last.update({i: "frozen" for i in u.frozen})
        last.update({i: "online" for i in u.updated + u.created})
    assert "frozen" in last.values()
    statuses = {o["id"]: o["status"] for o in mapper.result()["objects"]}
    assert all(statuses[i] == state for i, state in last.items() if i in statuses)
    live = sum(s == "online" for s in statuses.values())
    assert mapper.stats()["live"] == live
    assert mapper._isam.getFactorsUnsafe().nrFactors() == sum(
        len(o.factors) for o in mapper._objects.values())


def test_the_numpy_summaries_equal_the_factor_graphs_linearisation(tmp_path):
    # a noisy video (Huber kinks active), a short window (histories retire), both paths
    doc = video(tmp_path, seed=3, n_objects=3, n_frames=24, profile="medium")
    cfg = {**ONE, "online": {"window": 4, "linearize_every": 3}}
    fast = OnlineMapper(header(doc), cfg, base_dir=tmp_path)
    slow = OnlineMapper(header(doc), cfg, base_dir=tmp_path)
    assert fast._stacked
    slow._stacked = False                      # the graph of add_object_factors, linearised
    for frame in doc["frames"]:
        fast.add_frame(frame)
        slow.add_frame(frame)
    assert any(o.history is not None for o in fast._objects.values())
    assert fast._cache and not slow._cache
    a, b = fast.result()["objects"], slow.result()["objects"]
    assert len(a) >= 2
    assert_close_objects(a, b, 1e-7, 1e-7)
    np.testing.assert_allclose([o["cost"] for o in a], [o["cost"] for o in b], rtol=1e-7)


def test_summaries_evaluated_together_equal_one_object_at_a_time(tmp_path):
    # several objects due in a frame share one StackedBatch; their histories retire too
    doc = video(tmp_path, seed=5, n_objects=6, n_frames=30, profile="medium")
    cfg = {**ONE, "online": {"window": 4, "linearize_every": 2}}
    together = OnlineMapper(header(doc), cfg, base_dir=tmp_path)
    alone = OnlineMapper(header(doc), cfg, base_dir=tmp_path)
    sizes = []
    stacked = together._stacked_terms

    def spy(items):
        sizes.append(len(items))
        return stacked(items)

    together._stacked_terms = spy
    alone._stacked_terms = lambda items: [
        factor for item in items for factor in OnlineMapper._stacked_terms(alone, [item])]
    for frame in doc["frames"]:
        together.add_frame(frame)
        alone.add_frame(frame)
    assert max(sizes) >= 3
    assert any(o.history is not None for o in together._objects.values())
    a, b = together.result()["objects"], alone.result()["objects"]
    assert len(a) >= 4
    assert_close_objects(a, b, 1e-9, 1e-9)
    np.testing.assert_allclose([o["cost"] for o in a], [o["cost"] for o in b], rtol=1e-9)
    assert comparable(together.finish()) == comparable(alone.finish())


def test_the_running_votes_of_a_track_equal_the_full_votes_each_frame(tmp_path):
    from vid2cad_fg.cad.vote import vote_class

    doc = video(tmp_path, seed=2, n_objects=3, n_frames=16, profile="medium")
    mapper = OnlineMapper(header(doc), ONE, base_dir=tmp_path)
    checked = 0
    for frame in doc["frames"]:
        mapper.add_frame(frame)
        for key in mapper._votes:
            dets = [d for _, _, d in mapper._assoc.observations(key)]
            run = mapper._running(key)
            assert run.dets == dets
            cls = vote_class(dets)
            assert (run.cls(), run.cad(cls)) == (cls, mapper._voter.vote(dets, cls))
            checked += 1
    assert checked > 20
    key = next(iter(mapper._votes))
    old = mapper._votes[key]
    obs = mapper._assoc.observations(key)
    obs[-1] = (obs[-1][0], obs[-1][1], copy.copy(obs[-1][2]))   # the list changed in place
    assert mapper._running(key) is not old
    assert mapper._running(key).dets == [d for _, _, d in obs]


def test_grown_rows_equal_the_concatenation_and_keep_earlier_views():
    from vid2cad_fg.online.mapper import _Rows

    rng = np.random.default_rng(0)
    parts = [{"a": rng.normal(size=(k, 3, 3)), "b": rng.integers(0, 9, size=k)}
             for k in (3, 1, 4, 1, 5, 9, 2)]
    parts[-1]["b"] = parts[-1]["b"] + 0.5                # a wider dtype arrives last
    rows, views = _Rows(parts[0]), []
    for i in range(1, len(parts)):
        views.append((i, rows.append(parts[i])))
    for i, got in views:                                  # each view as it was handed out
        for name in ("a", "b"):
            want = np.concatenate([p[name] for p in parts[:i + 1]])
            assert got[name].dtype == want.dtype and np.array_equal(got[name], want)
            with pytest.raises(ValueError):
                got[name][0] = 0                          # read-only
    assert rows.n == sum(len(p["b"]) for p in parts)
    assert parts[0]["a"].flags.writeable                  # the first rows are not written


def test_the_cached_arrays_grow_by_the_new_detections_only(tmp_path):
    from vid2cad_fg.graph.scene import PER_FRAME

    doc = video(tmp_path, seed=2, n_objects=3, n_frames=24, profile="medium")
    mapper = OnlineMapper(header(doc), ONE, base_dir=tmp_path)
    grown = 0
    for frame in doc["frames"]:
        mapper.add_frame(frame)
        for seen, problem, rays, mask, rows in mapper._cache.values():
            fresh = mapper._problem(seen, problem.cls, problem.cad_id)
            for name in PER_FRAME:                        # as a problem built afresh
                assert np.array_equal(getattr(problem, name), getattr(fresh, name),
                                      equal_nan=name == "scales")
            assert problem.observations == seen and problem.track_ids == fresh.track_ids
            assert all(np.array_equal(a, b) for a, b in zip(rays, mapper_rays(fresh)))
            assert np.array_equal(mask, mapper._mask(fresh))
            grown += rows is not None
    assert grown > 5


def mapper_rays(problem):
    from vid2cad_fg.online.mapper import _rays

    return _rays(problem)
