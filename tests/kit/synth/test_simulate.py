"""Whole synthetic videos: determinism, exact ground truth, profiles, documents."""

from __future__ import annotations

import itertools
import json
import logging

import numpy as np
import pytest

from tests.tolerances import NUMERIC
from vid2cad_fg.cad.mesh import load_cad
from vid2cad_fg.core.errors import Vid2CadError
from vid2cad_fg.core.geometry import matrix_to_quat, project_points, quat_to_matrix, rot_y
from vid2cad_fg.io import parse_detections, parse_scene
from vid2cad_fg.kit.synth import PROFILES, NoiseProfile, generate, synth_video
from vid2cad_fg.kit.synth.cads import CLASSES


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    folder = tmp_path_factory.mktemp("clean")
    return folder, generate(folder, seed=3, n_objects=8, n_frames=30, profile="clean")


@pytest.fixture(scope="module")
def high(tmp_path_factory):
    folder = tmp_path_factory.mktemp("high")
    videos = [generate(folder, seed=s, n_objects=8, n_frames=40, profile="high")
              for s in range(4)]
    cleans = [generate(folder, seed=s, n_objects=8, n_frames=40, profile="clean")
              for s in range(4)]
    return folder, videos, cleans


def _dets(doc):
    return [(f, d) for f in doc["frames"] for d in f["detections"]]


def test_same_seed_same_documents(tmp_path):
    a = synth_video(tmp_path / "a", seed=11, n_objects=4, n_frames=12, profile="high")
    b = synth_video(tmp_path / "b", seed=11, n_objects=4, n_frames=12, profile="high")
    assert json.dumps(a) == json.dumps(b)
    c = synth_video(tmp_path / "c", seed=12, n_objects=4, n_frames=12, profile="high")
    assert json.dumps(a[1]) != json.dumps(c[1]) and json.dumps(a[0]) != json.dumps(c[0])


def test_profiles_share_the_room_and_the_camera(tmp_path):
    a = generate(tmp_path, seed=5, n_objects=5, n_frames=10, profile="clean")
    b = generate(tmp_path, seed=5, n_objects=5, n_frames=10, profile="high")
    assert np.array_equal(a.poses, b.poses)
    assert [o["t"] for o in a.scene["objects"]] == [o["t"] for o in b.scene["objects"]]


def test_clean_boxes_are_the_projection_of_the_written_cads(clean):
    folder, video = clean
    doc, scene = video.detections, video.scene
    paths = {m["id"]: folder / m["path"] for m in doc["cad_models"]}
    n = 0
    for frame, det in _dets(doc):
        gt = scene["objects"][det["track_id"]]
        cad = load_cad(paths[gt["cad_id"]])
        R, t, s = quat_to_matrix(gt["q"]), np.asarray(gt["t"]), np.asarray(gt["s"])
        T_cw = np.linalg.inv(np.asarray(frame["camera_to_world"]))
        K = np.asarray(frame["K"])
        uv = project_points(K, T_cw, t + cad.vertices @ (R * s).T)
        centre = project_points(K, T_cw, (t + R @ (s * cad.box_center))[None])[0]
        assert np.abs(np.r_[uv.min(0), uv.max(0)] - det["box"]).max() < 1e-6
        assert np.abs(centre - det["center"]).max() < 1e-6
        assert np.allclose(quat_to_matrix(det["rotation"]), T_cw[:3, :3] @ R, atol=NUMERIC)
        assert np.allclose(det["scale"], s) and det["cad_id"] == gt["cad_id"]
        assert det["class"] == gt["class"]
        n += 1
    assert n > 40


def test_clean_detects_every_detectable_object_and_nothing_else(clean):
    _, video = clean
    assert all("track_id" in d for _, d in _dets(video.detections))
    for obj in video.scene["objects"]:
        assert obj["n_detected"] == obj["n_visible"]
    assert sum(o["n_detected"] >= 2 for o in video.scene["objects"]) >= 6


def test_true_scores_fall_with_occlusion(clean):
    _, video = clean
    occ, score = [], []
    for frame, vis in zip(video.detections["frames"], video.visibility):
        for d in frame["detections"]:
            occ.append(vis.occlusion[d["track_id"]] + vis.truncation[d["track_id"]])
            score.append(d["score"])
    assert np.corrcoef(occ, score)[0, 1] < -0.5


def test_documents_parse_without_warnings(clean, caplog):
    folder, video = clean
    with caplog.at_level(logging.WARNING):
        ds = parse_detections(video.detections, file="d.json", base_dir=folder)
        scene = parse_scene(video.scene, file="s.json")
    assert not caplog.records
    assert len(ds.frames) == 30 and len(scene.objects) == 8
    assert all(m.path.is_file() and m.code is not None for m in ds.cad_models)
    assert ds.boxes == "amodal" and ds.frames[0].camera.width == 1296


def test_frames_are_ordered_with_distinct_indices(clean):
    _, video = clean
    idx = [f["index"] for f in video.detections["frames"]]
    times = [f["time"] for f in video.detections["frames"]]
    assert idx == sorted(set(idx)) and times == sorted(times) and times[-1] > 10


def test_cameras_inside_the_room(clean):
    _, video = clean
    assert video.room.contains(video.poses[:, :2, 3], 0.0).all()


def test_modal_boxes_lie_inside_the_image_and_the_amodal_box(tmp_path):
    a = generate(tmp_path, seed=2, n_objects=6, n_frames=20, profile="clean")
    m = generate(tmp_path, seed=2, n_objects=6, n_frames=20, profile="clean",
                 box_kind="modal")
    assert m.detections["boxes"] == "modal"
    truncated = 0
    for fa, fm in zip(a.detections["frames"], m.detections["frames"]):
        amodal = {d["track_id"]: np.asarray(d["box"]) for d in fa["detections"]}
        for d in fm["detections"]:
            b, big = np.asarray(d["box"]), amodal[d["track_id"]]
            assert b.min() >= 0 and b[2] <= fm["width"] and b[3] <= fm["height"]
            assert np.all(b[:2] >= big[:2] - 1e-9) and np.all(b[2:] <= big[2:] + 1e-9)
            truncated += not np.allclose(b, big)
    assert truncated > 0
    parse_detections(m.detections, base_dir=tmp_path)


def test_high_profile_has_flips_misses_false_positives_and_confusions(high):
    _, videos, cleans = high
    flips = confused = fps = misses = true = 0
    fp_scores, true_scores = [], []
    for video, clean in zip(videos, cleans):
        objs = video.scene["objects"]
        for frame, ref in zip(video.detections["frames"], clean.detections["frames"]):
            T_cw = np.linalg.inv(np.asarray(frame["camera_to_world"]))
            got = {d.get("track_id") for d in frame["detections"]}
            misses += sum(d["track_id"] not in got for d in ref["detections"])
            for d in frame["detections"]:
                if "track_id" not in d:
                    fps += 1
                    fp_scores.append(d["score"])
                    continue
                true += 1
                true_scores.append(d["score"])
                gt = objs[d["track_id"]]
                confused += d["class"] != gt["class"]
                R_gt = T_cw[:3, :3] @ quat_to_matrix(gt["q"])
                err = np.degrees(np.arccos(np.clip(
                    (np.trace(R_gt.T @ quat_to_matrix(d["rotation"])) - 1) / 2, -1, 1)))
                flips += gt["symmetry"] == "none" and err > 60
    frames = 4 * 40
    assert 0.05 < fps / frames < 1.0
    assert 0.05 < misses / (misses + true) < 0.4
    assert flips / true > 0.08 and confused / true > 0.02
    assert np.mean(fp_scores) < np.mean(true_scores) - 0.3


def test_high_profile_flips_come_in_runs(high):
    _, videos, _ = high
    runs = []
    for video in videos:
        for i, gt in enumerate(video.scene["objects"]):
            if gt["symmetry"] != "none":
                continue
            seq = []
            for frame in video.detections["frames"]:
                T_cw = np.linalg.inv(np.asarray(frame["camera_to_world"]))
                for d in frame["detections"]:
                    if d.get("track_id") == i:
                        R = (T_cw[:3, :3] @ quat_to_matrix(gt["q"])).T @ \
                            quat_to_matrix(d["rotation"])
                        seq.append(abs(np.degrees(np.arctan2(R[0, 2], R[0, 0]))) > 60)
            runs += [len(r) for r in "".join("1" if x else "0" for x in seq).split("0") if r]
    assert runs and max(runs) >= 3


def test_object_noise_jitter_is_an_ar1_process():
    from vid2cad_fg.kit.synth.noise import ObjectNoise

    state = ObjectNoise(0.0, np.zeros(3), False, "chair")
    rng, ref = np.random.default_rng(0), np.random.default_rng(0)
    assert np.array_equal(state.normal(rng, "box", 4, 0.0), ref.standard_normal(4))
    z = np.array([state.normal(rng, "yaw", 1, 0.9)[0] for _ in range(20000)])
    assert abs(np.std(z) - 1.0) < 0.05                           # stationary unit variance
    assert abs(np.corrcoef(z[:-1], z[1:])[0, 1] - 0.9) < 0.02    # lag-1 correlation rho


@pytest.mark.parametrize("rho", [0.0, 0.9])
def test_jitter_corr_correlates_successive_box_errors(tmp_path, rho):
    p = NoiseProfile(box_rel=0.05, jitter_corr=rho)
    noisy = generate(tmp_path / "n", seed=2, n_objects=4, n_frames=40, profile=p)
    clean = generate(tmp_path / "c", seed=2, n_objects=4, n_frames=40, profile="clean")
    pairs = []
    for i in range(4):
        err = [np.subtract(d["box"], r["box"])[0] / (r["box"][2] - r["box"][0])
               for f, g in zip(noisy.detections["frames"], clean.detections["frames"])
               for d in f["detections"] for r in g["detections"]
               if d.get("track_id") == i and r["track_id"] == i]
        pairs += list(itertools.pairwise(err))
    corr = np.corrcoef(np.array(pairs).T)[0, 1]
    assert (corr > 0.6) if rho else (abs(corr) < 0.3)


def test_flips_are_about_the_cad_up_axis(tmp_path):
    p = NoiseProfile(flip_rate=0.5)
    video = generate(tmp_path, seed=1, n_objects=3, n_frames=20, profile=p)
    for frame, det in _dets(video.detections):
        gt = video.scene["objects"][det["track_id"]]
        T_cw = np.linalg.inv(np.asarray(frame["camera_to_world"]))
        R = (T_cw[:3, :3] @ quat_to_matrix(gt["q"])).T @ quat_to_matrix(det["rotation"])
        assert np.allclose(R, np.eye(3), atol=NUMERIC) or np.allclose(R, rot_y(np.pi), atol=NUMERIC)


def test_false_positives_have_no_track_and_valid_fields(high):
    folder, videos, _ = high
    ds = parse_detections(videos[0].detections, base_dir=folder)
    fps = [d for f in ds.frames for d in f.detections if d.track_id is None]
    assert fps
    for d in fps:
        assert d.cls in CLASSES and d.cad_id is not None and d.scale.min() > 0
        assert np.all(d.box[2:] > d.box[:2])


def test_shape_codes_usually_retrieve_the_true_model(high):
    _, videos, _ = high
    right = total = 0
    for video in videos:
        for _, d in _dets(video.detections):
            if "track_id" in d:
                gt = video.scene["objects"][d["track_id"]]
                total += 1
                right += d["cad_id"] == gt["cad_id"]
    assert 0.6 < right / total < 0.99


def test_mask2cad_is_high_with_harsher_rotation_box_scale_and_rare_objects():
    high, m2c = PROFILES["high"].to_json(), PROFILES["mask2cad"].to_json()
    changed = {k for k in high if high[k] != m2c[k]}
    assert changed == {"rot_deg", "yaw_deg", "rare_rate", "box_rel", "scale_rel",
                       "scale_bias_rel"}
    assert all(m2c[k] > high[k] for k in changed)


def test_harsh_is_mask2cad_with_more_flips_false_positives_confusion_bias_and_misses(tmp_path):
    m2c, harsh = PROFILES["mask2cad"].to_json(), PROFILES["harsh"].to_json()
    changed = {k for k in m2c if m2c[k] != harsh[k]}
    assert changed == {"flip_rate", "fp_rate", "confusion_rate", "scale_bias_rel", "miss_rate"}
    assert all(harsh[k] > m2c[k] for k in changed)
    fps = {}
    for name in ("mask2cad", "harsh"):
        det, _ = synth_video(tmp_path / name, seed=4, n_objects=6, n_frames=30, profile=name)
        fps[name] = sum("track_id" not in d for f in det["frames"] for d in f["detections"])
    assert fps["harsh"] > 1.3 * fps["mask2cad"]


def test_mask2cad_detects_rare_objects_less_often(tmp_path):
    counts = {}
    for name in ("high", "mask2cad"):
        det, _ = synth_video(tmp_path / name, seed=2, n_objects=8, n_frames=30, profile=name)
        counts[name] = sum("track_id" in d for f in det["frames"] for d in f["detections"])
    assert counts["mask2cad"] < 0.9 * counts["high"]


def test_legacy_profiles_and_constructor_still_work(tmp_path):
    for name in ("clean", "low", "medium", "high", "noisy", "outliers"):
        assert name in PROFILES
    p = NoiseProfile(box_px=1.0, centre_px=1.0, rot_deg=1.0, scale_rel=0.01, flip_rate=0.1,
                     box_outlier_rate=0.1, scale_outlier_rate=0.1)
    det, scene = synth_video(tmp_path, seed=0, n_objects=1, n_frames=20, profile=p,
                             cad_ids=["synth/table_square"])
    assert [o["cad_id"] for o in scene["objects"]] == ["synth/table_square"]
    assert sum(len(f["detections"]) for f in det["frames"]) == 20   # one object, every frame
    assert all("track_id" in d for _, d in _dets(det))


def test_vga_intrinsics_and_resizing(tmp_path):
    det, _ = synth_video(tmp_path, seed=0, n_objects=3, n_frames=5, intrinsics="vga")
    assert (det["frames"][0]["width"], det["frames"][0]["height"]) == (640, 480)
    det, _ = synth_video(tmp_path, seed=0, n_objects=3, n_frames=5, width=320, height=240)
    assert det["frames"][0]["K"][0][0] == pytest.approx(1169.6 * 320 / 1296)


def test_without_a_folder_objects_are_canonical_boxes():
    det, _scene = synth_video(None, seed=1, n_objects=3, n_frames=10)
    assert det["cad_models"] == []
    ds = parse_detections(det)
    assert sum(len(f.detections) for f in ds.frames) > 0


@pytest.mark.parametrize("kwargs, message", [
    ({"profile": "nope"}, "unknown noise profile"),
    ({"box_kind": "round"}, "box_kind"),
    ({"cad_ids": ["synth/nope"]}, "unknown cad id"),
    ({"n_frames": 0}, "n_frames"),
    ({"intrinsics": "fisheye"}, "unknown intrinsics"),
    ({"seed": -1}, "seed must be a non-negative integer"),
])
def test_bad_arguments_raise_one_line_errors(tmp_path, kwargs, message):
    with pytest.raises(Vid2CadError, match=message):
        synth_video(tmp_path, **kwargs)


def test_track_ids_are_ground_truth_indices(high):
    _, videos, _ = high
    for video in videos:
        ids = {o["id"] for o in video.scene["objects"]}
        tracks = {d["track_id"] for _, d in _dets(video.detections) if "track_id" in d}
        assert tracks <= ids == set(range(len(video.scene["objects"])))


def test_solver_recovers_the_clean_video(clean):
    import vid2cad_fg
    from vid2cad_fg.eval import evaluate

    folder, video = clean
    ds = parse_detections(video.detections, base_dir=folder)
    result = vid2cad_fg.solve(ds, {"association": {"mode": "given"}})
    seen = [o for o in video.scene["objects"] if o["n_detected"] >= 2]
    gt = parse_scene({**video.scene, "objects": seen})
    assert evaluate(gt, parse_scene(result.to_json())).global_average() == 1.0


def test_quaternions_are_canonical(clean):
    _, video = clean
    for obj in video.scene["objects"]:
        q = np.asarray(obj["q"])
        assert q[0] >= 0 and np.isclose(np.linalg.norm(q), 1)
        assert np.allclose(matrix_to_quat(quat_to_matrix(q)), q)
