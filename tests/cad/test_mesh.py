"""CAD loading: formats, box, hull subset, cache, errors, canonical box."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from tests.tolerances import FLOAT32
from vid2cad_fg.cad import CadModel, canonical_box, load_cad
from vid2cad_fg.cad.mesh import clear_cache, farthest_point_subset
from vid2cad_fg.core.errors import CadError

LO = np.array([0.0, -2.0, -0.5])
HI = np.array([2.3, 0.3, 3.5])


def _mesh() -> trimesh.Trimesh:
    """Off-centre box + cylinder; bounds LO..HI."""
    box = trimesh.creation.box(extents=[1.0, 2.0, 3.0])
    box.apply_translation([0.5, -1.0, 2.0])
    cyl = trimesh.creation.cylinder(radius=0.3, height=1.0, sections=48)
    cyl.apply_translation([2.0, 0.0, 0.0])
    return box + cyl


@pytest.fixture(autouse=True)
def _fresh_cache():
    clear_cache()
    yield
    clear_cache()


@pytest.mark.parametrize("ext", ["obj", "ply", "off", "glb"])
def test_formats_box(tmp_path, ext):
    path = tmp_path / f"m.{ext}"
    _mesh().export(path)
    m = load_cad(path)
    assert isinstance(m, CadModel) and m.source == path
    np.testing.assert_allclose(m.box_min, LO, atol=FLOAT32)
    np.testing.assert_allclose(m.box_max, HI, atol=FLOAT32)
    np.testing.assert_allclose(m.box_center, (LO + HI) / 2, atol=FLOAT32)
    assert m.vertices.dtype == np.float64 and m.vertices.shape[1] == 3
    assert 6 <= len(m.vertices) <= 64
    np.testing.assert_allclose(m.vertices.min(axis=0), m.box_min, atol=0)
    np.testing.assert_allclose(m.vertices.max(axis=0), m.box_max, atol=0)


def test_glb_scene_is_concatenated(tmp_path):
    box = trimesh.creation.box(extents=[1.0, 1.0, 1.0])
    cyl = trimesh.creation.cylinder(radius=0.5, height=2.0)
    cyl.apply_translation([3.0, 0.0, 0.0])
    path = tmp_path / "s.glb"
    trimesh.Scene([box, cyl]).export(path)
    m = load_cad(path)
    np.testing.assert_allclose(m.box_min, [-0.5, -0.5, -1.0], atol=FLOAT32)
    np.testing.assert_allclose(m.box_max, [3.5, 0.5, 1.0], atol=FLOAT32)


def test_vertices_are_hull_subset(tmp_path):
    path = tmp_path / "m.obj"
    mesh = _mesh()
    mesh.export(path)
    m = load_cad(path, vertex_count=20)
    assert len(m.vertices) == 20
    hull = np.asarray(mesh.convex_hull.vertices)
    dist = np.linalg.norm(m.vertices[:, None] - hull[None], axis=2).min(axis=1)
    assert dist.max() < 1e-6  # every chosen vertex is a hull vertex (obj keeps 8 digits)
    assert len(np.unique(m.vertices, axis=0)) == 20
    np.testing.assert_allclose(m.vertices.min(axis=0), LO, atol=FLOAT32)
    np.testing.assert_allclose(m.vertices.max(axis=0), HI, atol=FLOAT32)


def test_few_vertices_keep_box():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(500, 3))
    sub = farthest_point_subset(pts, 6)
    np.testing.assert_array_equal(sub.min(axis=0), pts.min(axis=0))
    np.testing.assert_array_equal(sub.max(axis=0), pts.max(axis=0))
    assert len(sub) == 6
    with pytest.raises(ValueError):
        load_cad("whatever.obj", vertex_count=5)


def test_deterministic(tmp_path):
    path = tmp_path / "m.ply"
    _mesh().export(path)
    a = load_cad(path)
    clear_cache()
    b = load_cad(path)
    assert a is not b
    np.testing.assert_array_equal(a.vertices, b.vertices)


def test_cache_by_content(tmp_path):
    p1, p2 = tmp_path / "a.obj", tmp_path / "b.obj"
    _mesh().export(p1)
    p2.write_bytes(p1.read_bytes())
    a, b = load_cad(p1), load_cad(p2)
    assert a.vertices is b.vertices and b.source == p2
    assert load_cad(p1) is a
    assert len(load_cad(p1, vertex_count=10).vertices) == 10
    with pytest.raises(ValueError):
        a.vertices[0, 0] = 1.0  # shared arrays are read-only


@pytest.mark.parametrize("name, data", [
    ("g.ply", b"garbage\x00\x01\x02"), ("e.obj", b""), ("t.obj", b"hello\nworld\n"),
    ("g.glb", b"not a gltf"), ("g.off", b"OFF\nbad"),
])
def test_bad_file(tmp_path, name, data):
    path = tmp_path / name
    path.write_bytes(data)
    with pytest.raises(CadError) as info:
        load_cad(path)
    msg = str(info.value)
    assert name in msg and "\n" not in msg


def test_missing_and_unsupported(tmp_path):
    with pytest.raises(CadError, match="nope.obj"):
        load_cad(tmp_path / "nope.obj")
    (tmp_path / "x.xyz").write_text("1 2 3")
    with pytest.raises(CadError, match="x.xyz"):
        load_cad(tmp_path / "x.xyz")


def test_canonical_box():
    m = canonical_box()
    assert m.vertices.shape == (8, 3) and m.source is None
    assert np.linalg.norm(m.box_max - m.box_min) == pytest.approx(1.0)
    np.testing.assert_allclose(m.box_center, 0.0)
    np.testing.assert_allclose(m.half_extent, 1 / (2 * np.sqrt(3)))


def test_flat_mesh_falls_back_to_all_vertices(tmp_path):
    path = tmp_path / "quad.obj"
    path.write_text("v 0 0 0\nv 2 0 0\nv 2 0 1\nv 0 0 1\nv 1 0 0.5\nf 1 2 5\nf 2 3 5\nf 3 4 5\n")
    m = load_cad(path)
    assert len(m.vertices) == 5
    np.testing.assert_allclose(m.box_min, [0, 0, 0])
    np.testing.assert_allclose(m.box_max, [2, 0, 1])


# --- issue 20: vertices only, any encoding, bounded coordinates, disk cache --------------------

def test_an_obj_with_a_latin1_byte_loads(tmp_path):
    path = tmp_path / "m.obj"
    path.write_bytes(b"# mod\xe8le en latin-1\nmtllib caf\xe9.mtl\nv 0 0 0\nv 1 0 0\r\n"
                     b"v 0 2 0 1.0\nv 0 0 3 0.5 0.5 0.5\nvt 9 9\nvn 0 0 1\nf 1 2 3\n")
    model = load_cad(path)
    np.testing.assert_array_equal(model.box_min, [0, 0, 0])
    np.testing.assert_array_equal(model.box_max, [1, 2, 3])


def test_the_obj_reader_matches_trimesh(tmp_path):
    path = tmp_path / "m.obj"
    _mesh().export(path)
    ours = load_cad(path, 16)
    mesh = trimesh.load(path, force="mesh", process=False)
    np.testing.assert_array_equal(ours.box_min, mesh.vertices.min(0))
    assert all(any(np.array_equal(v, w) for w in mesh.vertices) for v in ours.vertices)


@pytest.mark.parametrize("text", [b"v 1e200 0 0\nv 0 1 0\nv 0 0 1\nv 1 1 1\n",
                                  b"v 1 two 3\n"])
def test_hostile_vertices_are_a_cad_error(tmp_path, text):
    path = tmp_path / "h.obj"
    path.write_bytes(text)
    with pytest.raises(CadError, match="h.obj") as info:
        load_cad(path)
    assert info.value.reason and str(tmp_path) not in info.value.reason


def test_the_hull_subset_is_cached_on_disk_by_content(tmp_path, monkeypatch):
    from vid2cad_fg.cad import mesh

    monkeypatch.setenv(mesh.CACHE_ENV, str(tmp_path / "cache"))
    path = tmp_path / "m.obj"
    _mesh().export(path)
    first = load_cad(path, 16)
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 1
    clear_cache()
    monkeypatch.setattr(mesh, "hull_vertices", lambda p: pytest.fail("recomputed"))
    copy = tmp_path / "copy.obj"
    copy.write_bytes(path.read_bytes())           # same content, other name: one entry
    again = load_cad(copy, 16)
    np.testing.assert_array_equal(again.vertices, first.vertices)
    np.testing.assert_array_equal(again.box_center, first.box_center)
    assert again.source == copy


def test_a_corrupt_cache_entry_is_recomputed(tmp_path, monkeypatch):
    from vid2cad_fg.cad import mesh

    monkeypatch.setenv(mesh.CACHE_ENV, str(tmp_path / "cache"))
    path = tmp_path / "m.obj"
    _mesh().export(path)
    first = load_cad(path, 16)
    for entry in (tmp_path / "cache").glob("*.npz"):
        entry.write_bytes(b"garbage")
    clear_cache()
    np.testing.assert_array_equal(load_cad(path, 16).vertices, first.vertices)


def test_the_disk_cache_can_be_turned_off(tmp_path, monkeypatch):
    from vid2cad_fg.cad import mesh

    monkeypatch.setenv(mesh.CACHE_ENV, "off")
    assert mesh.cache_dir() is None
    monkeypatch.delenv(mesh.CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert mesh.cache_dir() == tmp_path / "vid2cad-fg" / "cad"
