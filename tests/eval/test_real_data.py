"""The Scan2CAD errors against a real peer: ROCA's own evaluator's 778 correct pairs."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from tests.real_data import DATA
from vid2cad_fg.core.geometry import normalize_symmetry
from vid2cad_fg.core.types import ObjectPose, Scene
from vid2cad_fg.eval import aggregate, benchmark_class, evaluate, object_errors

ROCA = DATA / "roca" / "roca_eval_output.json"


def _pose(d: dict, sym: str | None = None) -> ObjectPose:
    catid = str(d["catid_cad"]).zfill(8)  # ROCA writes synsets as integers
    return ObjectPose(cls=benchmark_class(catid), t=np.array(d["t"], float),
                      q=np.array(d["q"], float), s=np.array(d["s"], float),
                      symmetry=normalize_symmetry(sym) or "none",
                      cad_id=f"{catid}/{d['id_cad']}")


@pytest.fixture(scope="module")
def roca() -> dict:
    if not ROCA.is_file():
        pytest.skip(f"real data not found at {ROCA}")
    return json.loads(ROCA.read_text())


def _pairs(roca: dict):
    for scene, objects in roca.items():
        for o in objects:
            if o["match"] is not None:
                label = o["match"]["label"]
                yield scene, o, _pose(o), _pose(label, label["sym"])


def test_roca_matched_pairs_pass(roca):
    pairs = list(_pairs(roca))
    assert len(pairs) == 778
    for scene, _, pred, gt in pairs:
        t, r, s = object_errors(pred, gt)
        assert pred.cls == gt.cls
        assert t <= 0.20 and r <= 20.0 and s <= 0.20, (scene, pred.cad_id, t, r, s)


def test_roca_scenes_evaluate(roca):
    """With GT restricted to ROCA's matched labels, greedy matching finds all 778 again."""
    results = []
    for scene, objects in roca.items():
        gts = {o["match"]["index"]: _pose(o["match"]["label"], o["match"]["label"]["sym"])
               for o in objects if o["match"] is not None}
        preds = [_pose(o) for o in objects]
        results.append(evaluate(Scene([gts[k] for k in sorted(gts)], scene=scene),
                                Scene(preds, scene=scene)))
    total = aggregate(results)
    assert sum(total.n_gt.values()) == 778
    assert total.global_average() == 1.0
    assert set(total.per_class()) == {
        "bathtub", "bookshelf", "cabinet", "chair", "display", "sofa", "table", "trashbin",
        "other"}



def _roca_scene(objects: list[dict]):
    """(labels, items, ROCA's {item position: label position}) of one scene of ROCA's file.

    Only the labels ROCA matched are known; they keep annotation order. Predictions are in
    ROCA's order (descending score). A prediction's CAD symmetry is the scene's label of that
    CAD; where the file lacks that label it is None (no symmetry: the strictest case).
    """
    from vid2cad_fg.eval.roca import label_items, pred_items

    known = sorted({o["match"]["index"]: o["match"]["label"] for o in objects
                    if o["match"] is not None}.items())
    gt = Scene([_pose(label, label["sym"]) for _, label in known])
    pred = Scene([replace(_pose(o), score=1.0 - k / len(objects)) for k, o in enumerate(objects)])
    labels = label_items(gt)
    items, outside = pred_items(pred, labels)
    assert not outside
    pos = {idx: j for j, (idx, _) in enumerate(known)}
    expected = {k: pos[o["match"]["index"]] for k, o in enumerate(objects) if o["match"]}
    return labels, items, expected


def test_roca_protocol_reproduces_every_decision(roca):
    """ROCA's evaluator's own decisions on its 2711 predictions (after its duplicate removal
    and top-N): none is a duplicate of a higher one, and the first passing label in annotation
    order, symmetry only when the labels agree, is exactly the label ROCA matched, or none
    where ROCA matched none.

    Where the file lacks the label of a prediction's CAD, its symmetry is unknown: duplicate
    removal then assumes none (the strictest, so ROCA's kept set must stay kept), and a
    prediction ROCA matched gets its label's symmetry (the most lenient: ROCA's match must
    still be the first to pass).
    """
    from vid2cad_fg.eval.roca import match, remove_duplicates

    n_pred = n_match = 0
    for scene, objects in roca.items():
        labels, items, expected = _roca_scene(objects)
        kept, removed = remove_duplicates(items)
        assert not removed, scene
        for k, it in enumerate(items):
            if it.sym is None and k in expected:
                it.sym = labels[expected[k]].sym
        covered, _ = match(kept, labels)
        assert {k: j for j, k in covered.items()} == expected, scene
        n_pred += len(items)
        n_match += len(covered)
    assert (n_pred, n_match) == (2711, 778)


def test_script_rotation_error_agrees_on_real_pairs(roca):
    """The scripts' 2 acos|dot| over sampled symmetries equals the exact error on the 778 real
    pairs for none / rot2 / rot4 (to 1e-3 degrees: the scripts do not normalise ROCA's float32
    quaternions), and is within the 5-degree sampling gap for inf."""
    from vid2cad_fg.eval.official import script_rotation_diff

    for scene, _, pred, gt in _pairs(roca):
        exact = object_errors(pred, gt)[1]
        script = script_rotation_diff(pred.q, gt.q, gt.symmetry)
        if gt.symmetry == "inf":
            assert exact - 1e-3 <= script <= exact + 5.0 + 1e-3, scene
        else:
            assert script == pytest.approx(exact, abs=1e-3), (scene, gt.symmetry)
