"""io is the first stage: none of its modules imports a later one (eval, graph, viz, ...)."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np

from vid2cad_fg.core import classes
from vid2cad_fg.core.types import ObjectPose, Scene
from vid2cad_fg.eval import official, roca, scan2cad
from vid2cad_fg.io import export

IO = Path(__file__).resolve().parents[2] / "vid2cad_fg" / "io"
ALLOWED = {"io", "core", "schemas"}


def _imported(tree: ast.AST) -> set[str]:
    """The vid2cad_fg modules a module of vid2cad_fg/io imports (``..x`` -> ``x``)."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level >= 2:
            out.add((node.module or "").split(".")[0])
        elif isinstance(node, ast.ImportFrom) and node.level == 1:
            out.add("io")
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [
                node.module or ""]
            out |= {n.split(".")[1] for n in names if n.startswith("vid2cad_fg.")}
    return out


def test_io_imports_no_later_stage():
    bad = {p.name: sorted(_imported(ast.parse(p.read_text())) - ALLOWED)
           for p in sorted(IO.glob("*.py"))}
    assert {k: v for k, v in bad.items() if v} == {}


def test_the_checker_sees_a_lazy_import():
    tree = ast.parse("def f():\n    from ..eval.official import gt_centres\n")
    assert _imported(tree) - ALLOWED == {"eval"}


def test_eval_names_are_the_io_ones():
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
