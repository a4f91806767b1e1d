"""Single-frame baselines b2-b5: box-reprojection depth, class averages, filtering, duplicates."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import vid2cad_fg
from tests.baselines import cameras, detection, truth
from vid2cad_fg.baselines import single_frame as sf
from vid2cad_fg.cad import load_cad
from vid2cad_fg.core.config import default_config, merge
from vid2cad_fg.core.errors import ConfigError
from vid2cad_fg.core.geometry import quat_to_matrix
from vid2cad_fg.core.types import CadModelRef, DetectionSet, Frame


def config(mode: str = "given", **single_frame) -> dict:
    return merge(default_config(), {"association": {"mode": mode},
                                    "single_frame": single_frame})


def offset_cad(tmp_path) -> CadModelRef:
    """A 0.6 x 1.0 x 0.45 box whose box centre is off the origin."""
    mesh = trimesh.creation.box(extents=[0.6, 1.0, 0.45])
    mesh.apply_translation([0.05, 0.2, -0.03])
    path = tmp_path / "cab.obj"
    mesh.export(path)
    return CadModelRef(id="cab", cls="cabinet", path=path, symmetry="none")


def one_view(tmp_path, seed: int = 0, **det_kw):
    """(DetectionSet with one frame and one detection, truth dict, camera)."""
    rng = np.random.default_rng(seed)
    ref = offset_cad(tmp_path)
    obj = truth(rng, load_cad(ref.path))
    cam = cameras(rng, obj["t"], 1)[0]
    det = detection(obj, cam, **det_kw)
    det.cad_id = "cab"
    ds = DetectionSet(frames=[Frame(index=7, camera=cam, detections=[det])], cad_models=[ref])
    return ds, obj, cam


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pred_recovers_depth_from_the_box(tmp_path, seed):
    ds, obj, _ = one_view(tmp_path, seed)
    (out,) = sf.single_frame_objects(ds, config(), "pred")
    assert np.linalg.norm(np.subtract(out["t"], obj["t"])) < 0.01
    assert np.allclose(quat_to_matrix(out["q"]), obj["R"], atol=1e-6)
    assert np.allclose(out["s"], obj["s"])
    assert out["frames"] == [7] and out["n_frames"] == 1 and out["iterations"] == 0
    assert out["status"] == "single-frame" and out["cad_id"] == "cab"
    assert out["cost"] < 1e-3
    centre = np.asarray(obj["t"]) + obj["R"] @ (obj["s"] * load_cad(ds.cad_models[0].path)
                                                   .box_center)
    assert np.allclose(out["box_centre"], centre, atol=0.01)


def test_avg_puts_the_object_at_the_average_depth(tmp_path):
    ds, _, cam = one_view(tmp_path)
    cfg = config(average_depth=4.0, average_scale={"cabinet": [0.5, 0.7, 0.9]})
    (out,) = sf.single_frame_objects(ds, cfg, "avg")
    assert np.allclose(out["s"], [0.5, 0.7, 0.9])
    centre = np.asarray(out["box_centre"])
    cam_pt = cam.world_to_camera[:3, :3] @ centre + cam.world_to_camera[:3, 3]
    assert cam_pt[2] == pytest.approx(4.0)                         # the average depth
    pix = cam.K @ cam_pt
    det = ds.frames[0].detections[0]
    assert np.allclose(pix[:2] / pix[2], det.center, atol=1e-6)    # on the centre's ray
    model = load_cad(ds.cad_models[0].path)
    R = quat_to_matrix(out["q"])
    assert np.allclose(out["t"], centre - R @ (np.asarray(out["s"]) * model.box_center))


def test_truth_uses_the_given_depth_and_scale_on_the_centre_ray(tmp_path):
    ds, obj, cam = one_view(tmp_path, seed=4)
    det = ds.frames[0].detections[0]
    det.scale = obj["s"] * 1.4                      # a wrong prediction, ignored by b1
    det.center = det.center + 6.0                   # an off centre: b1 keeps its ray
    centre = np.array([1.2, 0.4, 0.5])
    (out,) = sf.single_frame_objects(ds, config(), "truth", {0: (centre, [0.3, 0.6, 0.9])})
    assert np.allclose(out["s"], [0.3, 0.6, 0.9])
    got = cam.world_to_camera[:3, :3] @ np.asarray(out["box_centre"]) + \
        cam.world_to_camera[:3, 3]
    want = cam.world_to_camera[:3, :3] @ centre + cam.world_to_camera[:3, 3]
    assert got[2] == pytest.approx(want[2])                        # ground-truth depth
    pix = cam.K @ got
    assert np.allclose(pix[:2] / pix[2], det.center, atol=1e-6)    # predicted centre's ray
    assert sf.single_frame_objects(ds, config(), "truth", {5: (centre, [1, 1, 1])}) == []


def test_class_scale_fallbacks(tmp_path, monkeypatch):
    model = load_cad(offset_cad(tmp_path).path)
    assert np.allclose(sf.class_scale("sink", model, config()), 1.0)     # no typical size
    monkeypatch.setattr(sf, "CLASS_SIZES", {})
    assert np.allclose(sf.class_scale("cabinet", model, config()), 1.0)
    assert np.allclose(sf.class_scale("cabinet", model, config(average_scale={"cabinet": 2})),
                       2.0)
    monkeypatch.setattr(sf, "CLASS_SIZES", {"cabinet": ((1.2, 2.0, 0.9), 0.1)})
    assert np.allclose(sf.class_scale("cabinet", model, config()), [2.0, 2.0, 2.0])
    with pytest.raises(ConfigError, match="average_scale.cabinet"):
        sf.class_scale("cabinet", model, config(average_scale={"cabinet": [1, 2]}))
    with pytest.raises(ConfigError, match="positive"):
        sf.class_scale("cabinet", model, config(average_scale={"cabinet": [1, 0, 1]}))


def test_missing_predictions_use_identity_and_class_scale(tmp_path, monkeypatch):
    monkeypatch.setattr(sf, "CLASS_SIZES", {})
    ds, _, _ = one_view(tmp_path)
    det = ds.frames[0].detections[0]
    det.rotation, det.scale = None, None
    (out,) = sf.single_frame_objects(ds, config(), "pred")
    assert np.allclose(out["q"], [1, 0, 0, 0]) and np.allclose(out["s"], 1.0)
    assert np.all(np.isfinite(out["t"]))


def video(seed: int = 0, n_objects: int = 2, n_frames: int = 6):
    """Objects 1.5 m apart, each seen in every frame with decreasing scores."""
    rng = np.random.default_rng(seed)
    objs = [truth(rng) for _ in range(n_objects)]
    for k, o in enumerate(objs):
        o["t"] = o["t"] + np.array([0.0, 1.5 * k, 0.0])
    cams = cameras(rng, np.mean([o["t"] for o in objs], axis=0), n_frames)
    frames = [Frame(index=i, camera=c, detections=[
        detection(o, c, score=0.9 - 0.05 * i - 0.01 * k, track_id=k) for k, o in enumerate(objs)])
        for i, c in enumerate(cams)]
    return DetectionSet(frames=frames), objs


def test_duplicate_removal_keeps_the_top_scored_of_each_cluster():
    ds, objs = video()
    out = sf.single_frame_objects(ds, config(), "pred")
    assert len(out) == 2
    assert [o["score"] for o in out] == pytest.approx([0.9, 0.89])
    assert [o["frames"] for o in out] == [[0], [0]]
    assert [o["id"] for o in out] == [0, 1]
    for o, k in zip(out, (0, 1)):
        assert np.linalg.norm(np.subtract(o["t"], objs[k]["t"])) < 0.01
    no_merge = merge(config(), {"merge": {"enabled": False}})
    assert len(sf.single_frame_objects(ds, no_merge, "pred")) == 12


def test_given_keeps_tracked_detections_auto_thresholds_scores():
    ds, _ = video(n_frames=4)
    cfg = merge(config(), {"merge": {"enabled": False}})
    ds.frames[1].detections[0].track_id = None
    assert len(sf.single_frame_objects(ds, cfg, "pred")) == 7
    # scores 0.9 .. 0.74: a 0.8 threshold keeps frames 0-1 and frame 2's first object
    auto = merge(config("auto", score_threshold=0.8), {"merge": {"enabled": False}})
    out = sf.single_frame_objects(ds, auto, "avg")
    assert len(out) == 5 and min(o["score"] for o in out) >= 0.8


def test_bad_variant_and_mode_raise():
    ds, _ = video(n_frames=1)
    with pytest.raises(ConfigError, match="variant"):
        sf.single_frame_objects(ds, config(), "gt")
    bad = config()
    bad["association"]["mode"] = "oracle"
    with pytest.raises(ConfigError, match="association.mode"):
        sf.single_frame_objects(ds, bad, "pred")


def test_empty_and_modal_full_image_box(tmp_path):
    ds, _ = video(n_frames=1)
    ds.frames[0].detections = []
    assert sf.single_frame_objects(ds, config(), "pred") == []
    ds, _, cam = one_view(tmp_path)
    ds.boxes = "modal"
    ds.frames[0].detections[0].box = np.array([0.0, 0.0, cam.width, cam.height])
    (out,) = sf.single_frame_objects(ds, config(average_depth=3.0), "pred")
    centre = np.asarray(out["box_centre"])      # no side carries information: average depth
    depth = cam.world_to_camera[2, :3] @ centre + cam.world_to_camera[2, 3]
    assert depth == pytest.approx(3.0)


@pytest.mark.parametrize("method", ["single-frame", "single-frame-avg"])
def test_pipeline_dispatch(method):
    ds, _ = video()
    res = vid2cad_fg.solve(ds, {"solver": {"method": method},
                                "association": {"mode": "given"}})
    assert len(res.objects) >= 2
    assert all(o["status"] == "single-frame" for o in res.objects)
