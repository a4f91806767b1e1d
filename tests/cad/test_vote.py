"""CAD and class selection by score-weighted vote."""

from __future__ import annotations

import numpy as np

from vid2cad_fg.cad.vote import CadVoter, RunningVote, vote_cad, vote_class
from vid2cad_fg.core.types import CadModelRef, Detection


def det(cls="chair", score=0.5, code=None, cad_id=None) -> Detection:
    return Detection(cls=cls, score=score, box=np.array([0, 0, 1, 1.0]), center=np.zeros(2),
                     shape_code=None if code is None else np.asarray(code, float), cad_id=cad_id)


MODELS = [CadModelRef("a", "chair", code=np.array([1.0, 0])),
          CadModelRef("b", "chair", code=np.array([0.0, 1])),
          CadModelRef("c", "table", code=np.array([0.9, 0.1]))]


def test_shape_codes_vote_for_the_nearest_model_of_the_class():
    dets = [det(code=[0.8, 0.2], score=0.9), det(code=[0.1, 0.9], score=0.3),
            det(code=[0.2, 0.8], score=0.3)]
    # "c" is nearest to the first code but is a table; weights: a 0.9 vs b 0.6
    assert vote_cad(dets, MODELS, "chair") == "a"


def test_score_weighting_beats_majority():
    dets = [det(cad_id="x", score=0.2), det(cad_id="x", score=0.2), det(cad_id="y", score=0.9)]
    assert vote_cad(dets, [], "chair") == "y"


def test_cad_id_is_used_without_codes_and_none_without_anything():
    assert vote_cad([det(cad_id="x")], MODELS, "chair", use_shape_code=False) == "x"
    assert vote_cad([det()], [], "chair") is None


def test_class_vote():
    dets = [det("chair", 0.3), det("chair", 0.3), det("sofa", 0.7)]
    assert vote_class(dets) == "sofa"


def _scan(det: Detection, models: list[CadModelRef]) -> str | None:
    """The model-by-model scan the vectorised lookup must agree with."""
    fits = [m for m in models if len(m.code) == len(det.shape_code)]
    if not fits:
        return None
    return fits[int(np.argmin([float(np.linalg.norm(m.code - det.shape_code))
                               for m in fits]))].id


def test_nearest_code_equals_a_model_by_model_scan_ties_and_lengths_included():
    rng = np.random.default_rng(3)
    codes = rng.normal(size=(30, 8))
    codes[7] = codes[3]                                 # an exact tie: the first one wins
    models = [CadModelRef(f"m{i}", "chair", code=c) for i, c in enumerate(codes)]
    models += [CadModelRef("short", "chair", code=np.zeros(4))]
    for k in range(300):
        code = codes[3] + 1e-12 * rng.normal(size=8) if k % 10 == 0 else rng.normal(size=8)
        det = Detection(cls="chair", score=1.0, box=np.zeros(4), center=np.zeros(2),
                        shape_code=code)
        assert vote_cad([det], models, "chair") == _scan(det, models)
    det = Detection(cls="chair", score=1.0, box=np.zeros(4), center=np.zeros(2),
                    shape_code=np.ones(4))
    assert vote_cad([det], models, "chair") == "short"
    det.shape_code = np.ones(5)                         # no model of that length: cad_id
    det.cad_id = "fallback"
    assert vote_cad([det], models, "chair") == "fallback"


def test_the_voter_of_growing_lists_votes_as_vote_cad():
    rng = np.random.default_rng(3)
    models = [CadModelRef(f"m{i}", ["chair", "table"][i % 2], code=rng.normal(size=2))
              for i in range(6)] + [CadModelRef("long", "chair", code=rng.normal(size=3))]
    dets = [det(["chair", "table"][int(rng.integers(2))], float(rng.uniform(0.1, 1)),
                code=rng.normal(size=int(rng.choice([2, 3]))) if rng.uniform() < 0.8 else None,
                cad_id=str(rng.choice(["x", "y"])) if rng.uniform() < 0.5 else None)
            for _ in range(60)]
    for shape in (True, False):
        voter = CadVoter(models, shape)
        seen = set()
        for n in range(1, len(dets) + 1):          # the list grows; classes alternate
            for cls in ("chair", "table", "sofa"):
                got = voter.vote(dets[:n], cls)
                assert got == vote_cad(dets[:n], models, cls, shape)
                seen.add(got)
        assert len(seen) >= 3                       # the votes did change along the way
    assert CadVoter([], True).vote([det()], "chair") is None


def test_running_votes_equal_the_full_votes_as_the_list_grows():
    rng = np.random.default_rng(5)
    models = [CadModelRef(f"m{i}", ["chair", "table"][i % 2], code=rng.normal(size=2))
              for i in range(6)]
    dets = [det(["chair", "table", "sofa"][int(rng.integers(3))], float(rng.uniform(0.1, 1)),
                code=rng.normal(size=2) if rng.uniform() < 0.7 else None,
                cad_id=str(rng.choice(["x", "y"])) if rng.uniform() < 0.5 else None)
            for _ in range(80)]
    run, classes, cads = RunningVote(CadVoter(models, True)), set(), set()
    done = 0
    for n in range(1, len(dets) + 1, 2):              # two new detections at a time
        run.extend(dets[done:n])
        done = n
        assert run.dets == dets[:n]
        assert run.cls() == vote_class(dets[:n])
        classes.add(run.cls())
        for cls in (("chair", "table", "sofa") if n > 40 else (run.cls(),)):  # late starts
            got = run.cad(cls)
            assert got == vote_cad(dets[:n], models, cls)
            cads.add(got)
    assert len(classes) >= 2 and len(cads) >= 3         # the votes did change along the way


def test_running_class_vote_breaks_ties_alphabetically():
    run = RunningVote(CadVoter([], True))
    run.extend([det("table", 0.5), det("chair", 0.5)])
    assert run.cls() == vote_class(run.dets) == "chair"
    assert run.cad("chair") is None


def test_lookups_together_choose_as_one_at_a_time():
    rng = np.random.default_rng(11)
    codes = rng.normal(size=(40, 6))
    codes[8], codes[9] = codes[2], codes[3]             # exact ties: the first one wins
    models = [CadModelRef(f"m{i}", ["chair", "table"][i % 2], code=c)
              for i, c in enumerate(codes)]
    models += [CadModelRef("short", "chair", code=np.zeros(3))]
    picks = []
    for k in range(400):
        size = int(rng.choice([3, 6, 6, 6, 5]))
        code = rng.normal(size=size)
        if size == 6 and k % 7 == 0:                    # near-ties with the tied pair
            code = codes[2 + k % 2] + 1e-13 * rng.normal(size=6)
        picks.append(det("chair", 0.5, code=code if k % 11 else None,
                         cad_id="fallback" if k % 3 == 0 else None))
    for cls in ("chair", "table"):
        one = CadVoter(models, True)
        expected = [one.choice(d, cls) for d in picks]
        together = CadVoter(models, True)
        assert together.choices(picks[:150], cls) == expected[:150]
        assert together.choices(picks, cls) == expected     # known ones kept, new looked up
        wanted = {"fallback", "short", "m2"} if cls == "chair" else {"fallback", "m3"}
        assert wanted <= set(expected) and None in expected
    assert CadVoter(models, False).choices(picks[:5], "chair") == [d.cad_id for d in picks[:5]]
