"""Property-based fuzzing of ``solve`` (issue 20): structured mutations of a valid
detections.json end in a clean error or a finite result, nothing else.

hypothesis draws a few hundred cases per run (derandomized, so CI is reproducible);
``tools/fuzz.py`` runs the long campaign (benchmarks/fuzz.md).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vid2cad_fg.core.config_schema import SCHEMA
from vid2cad_fg.kit.fuzz import (
    DEEP,
    HOSTILE_NUMBERS,
    HOSTILE_OTHERS,
    OPS,
    check_case,
    dump,
    json_paths,
    mutate,
    random_case,
)
from vid2cad_fg.kit.synth.simulate import synth_video

hypothesis = pytest.importorskip("hypothesis")
st = hypothesis.strategies

VALUES = st.one_of(
    st.sampled_from(HOSTILE_NUMBERS + HOSTILE_OTHERS),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.text(max_size=6), st.none(), st.booleans(),
    st.lists(st.floats(min_value=-1e4, max_value=1e4), max_size=5),
)


@pytest.fixture(scope="module")
def video(tmp_path_factory) -> tuple[Path, dict]:
    folder = tmp_path_factory.mktemp("fuzz")
    doc, _ = synth_video(folder, seed=1, n_objects=3, n_frames=6, profile="noisy")
    return folder, doc


@st.composite
def mutated(draw, doc: dict) -> dict:
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(OPS))
        if op == "config":
            path = (draw(st.sampled_from(sorted(SCHEMA))),)
        else:
            paths = json_paths(doc)
            path = paths[draw(st.integers(0, len(paths) - 1))]
        value = {"duplicate": st.integers(1, 20), "nest": st.integers(2, 60),
                 "deep": st.just(DEEP)}.get(op, VALUES)
        doc = mutate(doc, path, op, draw(value))
    return doc


def test_mutated_files_give_a_clean_error_or_a_finite_result(video):
    folder, doc = video

    @hypothesis.settings(max_examples=300, deadline=None, derandomize=True, database=None,
                         suppress_health_check=list(hypothesis.HealthCheck))
    @hypothesis.given(st.data())
    def prop(data):
        case = data.draw(mutated(doc))
        outcome = check_case(dump(case), folder)
        assert not outcome.failed, (outcome, dump(case)[:2000])

    prop()


def test_the_unmutated_file_solves(video):
    folder, doc = video
    outcome = check_case(dump(doc), folder)
    assert outcome.kind == "ok" and outcome.detail == "3 objects", outcome


def test_check_case_classifies_outcomes(video, monkeypatch):
    folder, doc = video
    assert check_case("{", folder).kind == "error"
    from vid2cad_fg import pipeline

    def broken(*args, **kwargs):
        raise KeyError("bug")

    monkeypatch.setattr(pipeline, "solve", broken)
    assert check_case(dump(doc), folder).kind == "traceback"


def test_mutations_do_what_they_say():
    doc = {"a": [1, {"b": 2}], "c": 3}
    assert mutate(doc, ("a", 1, "b"), "set", None) == {"a": [1, {"b": None}], "c": 3}
    assert mutate(doc, ("c",), "delete", None) == {"a": [1, {"b": 2}]}
    assert mutate(doc, ("a", 0), "duplicate", 2)["a"] == [1, 1, 1, {"b": 2}]
    assert mutate(doc, ("c",), "nest", 3)["c"] == [[[3]]]
    assert mutate(doc, ("weights.t",), "config", 0)["solver_config"] == {"weights": {"t": 0}}
    deep = dump(mutate(doc, ("c",), "deep", DEEP))
    assert "[" * 3000 in deep and json.loads(dump(doc)) == doc
    case, note = random_case(doc, np.random.default_rng(0))
    assert note and isinstance(case, dict)
