"""core/classes.py: the vocabulary that io, eval, the baselines and the simulator share
(the stage order itself is tests/test_layering.py's)."""

from __future__ import annotations

import numpy as np

from vid2cad_fg.core import classes
from vid2cad_fg.core.types import ObjectPose, Scene
from vid2cad_fg.eval import official, roca, scan2cad
from vid2cad_fg.io import export


def test_eval_and_io_names_are_the_vocabularys():
    assert scan2cad.benchmark_class is classes.benchmark_class
    assert scan2cad.score_order is classes.score_order
    assert official.cad_key is classes.cad_key and roca.roca_synset is classes.roca_synset
    assert official.submission_rows is export.submission_rows
    assert official.gt_centres is export.gt_centres


def test_score_order_and_cad_key():
    objs = [ObjectPose("chair", np.zeros(3), np.array([1.0, 0, 0, 0]), np.ones(3),
                       cad_id=c, score=s) for c, s in (("3001627/a", 0.2), ("synth/x", 0.9),
                                                       (None, None))]
    assert classes.score_order(Scene(objs)) == [1, 0, 2]
    assert classes.cad_key(objs[0]) == ("03001627", "a")
    assert classes.cad_key(objs[1]) == ("03001627", "synth/x")
    assert classes.cad_key(objs[2]) is None


def test_class_sizes_and_code_length_are_the_simulators():
    from vid2cad_fg.kit.synth import cads

    assert cads.CLASS_SIZES is classes.CLASS_SIZES and cads.CODE_DIM == classes.CODE_DIM
    assert set(classes.BENCHMARK_CLASSES) - {"other"} <= set(classes.CLASS_SIZES)
