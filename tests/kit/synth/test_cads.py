"""The procedural CAD library: classes, canonical frame, exact symmetries, sizes, codes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from vid2cad_fg.cad.mesh import load_cad
from vid2cad_fg.core.geometry import rot_y
from vid2cad_fg.eval.scan2cad import BENCHMARK_CLASSES, benchmark_class
from vid2cad_fg.kit.synth import cads

LIBRARY_CLASSES = [c for c in BENCHMARK_CLASSES if c != "other"] + [
    "bed", "lamp", "plant", "nightstand"]


@pytest.mark.parametrize("cls", LIBRARY_CLASSES)
def test_every_class_has_three_variants(cls):
    assert len(cads.variants_of(cls)) >= 3
    assert cls in cads.CLASSES and cls in cads.CLASS_SIZES


def test_extra_classes_count_as_other():
    for cls in ("bed", "lamp", "plant", "nightstand"):
        assert benchmark_class(cls) == "other"


def test_symmetry_labels_cover_all_kinds():
    labels = {sym for _, sym in cads.MODELS.values()}
    assert labels == {"none", "rot2", "rot4", "inf"}
    assert cads.MODELS["synth/table_round"][1] == "inf"
    assert cads.MODELS["synth/table_square"][1] == "rot4"
    assert cads.MODELS["synth/table_rect"][1] == "rot2"
    assert cads.MODELS["synth/trashbin_round"][1] == "inf"


def test_written_models_are_in_the_canonical_frame(tmp_path):
    entries = cads.write_cad_library(tmp_path / "cads")
    assert len(entries) == len(cads.MODELS)
    off = 0
    for e in entries:
        m = load_cad(tmp_path / e["path"])
        assert np.linalg.norm(m.box_max - m.box_min) == pytest.approx(1.0, abs=1e-5)
        if e["symmetry"] != "none":          # the symmetry axis is the CAD's y axis
            assert np.abs(m.box_center[[0, 2]]).max() < 1e-6
        off += np.linalg.norm(m.box_center) > 0.01
        assert e["path"].startswith("cads/") and len(e["code"]) == cads.CODE_DIM
    assert off >= len(entries) // 2          # box centres off the origin, as ShapeNet's


def test_fronts_face_minus_z():
    """Backs (the tall part) at +z, as in the real ShapeNet chairs, sofas and beds."""
    for cad_id in ("synth/chair_plain", "synth/sofa_straight", "synth/bed_double"):
        v = cads.build_mesh(cad_id).vertices
        top = v[v[:, 1] > v[:, 1].max() - 0.05]
        assert top[:, 2].mean() > 0.1


@pytest.mark.parametrize("cad_id", [k for k, (_, s) in cads.MODELS.items() if s != "none"])
def test_symmetric_models_are_exactly_symmetric(cad_id):
    sym = cads.MODELS[cad_id][1]
    verts = cads.build_mesh(cad_id).vertices
    angle = np.pi if sym == "rot2" else np.pi / 2    # inf models: 24-gons, exact at 90 deg
    rotated = verts @ rot_y(angle).T
    dist, _ = cKDTree(verts).query(rotated)
    assert dist.max() < 1e-5


def test_class_sizes_match_the_variants():
    for cls, (mean, rel) in cads.CLASS_SIZES.items():
        nominal = np.array([cads.nominal_extents(k) for k in cads.variants_of(cls)])
        assert np.allclose(nominal.mean(0), mean, atol=0.011), cls
        assert 0.05 < rel < 0.5


def test_shape_codes_are_distinct_and_cluster_by_class():
    ids = list(cads.MODELS)
    codes = np.array([cads.shape_code(k, cads.MODELS[k][0]) for k in ids])
    cls = np.array([cads.MODELS[k][0] for k in ids])
    d = np.linalg.norm(codes[:, None] - codes[None], axis=2)
    same = cls[:, None] == cls[None]
    off_diag = ~np.eye(len(ids), dtype=bool)
    assert d[off_diag].min() > 0.05
    assert d[same & off_diag].mean() < 0.6 * d[~same].mean()
    assert np.array_equal(codes[0], cads.shape_code(ids[0], cls[0]))    # deterministic


def test_rewriting_the_library_keeps_files(tmp_path):
    cads.write_cad_library(tmp_path / "cads")
    path = tmp_path / "cads" / cads.file_name("synth/chair_plain")
    before = path.stat().st_mtime_ns
    cads.write_cad_library(tmp_path / "cads")
    assert path.stat().st_mtime_ns == before
