"""Every configuration key has a declared range; every entry point checks it (issue 20)."""

from __future__ import annotations

import pytest

from vid2cad_fg.core.config import (
    check_recommendation,
    check_tree,
    default_config,
    default_config_path,
    leaves,
    load_config,
    merge,
)
from vid2cad_fg.core.config_schema import RECOMMENDABLE, SCHEMA, is_recommendable
from vid2cad_fg.core.errors import ConfigError

# The absurd values the fuzzing of issue 20 got through (type-checked only, then a crash,
# a hang or NaN output).
HOSTILE = [
    ("weights.t", -1e-3), ("weights.sb", -1.0), ("weights.R", float("nan")),
    ("robust.t", 0), ("solver.lambda_initial", -1), ("paper_gd.iterations", 1e7),
    ("solver.max_iterations", float("inf")), ("solver.max_iterations", 2.5),
    ("floor.classes", "chair"), ("solver.workers", -3), ("solver.method", "nope"),
    ("cad.vertex_count", 3), ("track.min_iou", 1.5), ("detect.providers", []),
    ("single_frame.average_scale", {"chair": [1, 2]}), ("detect.model", 3),
]


def test_every_default_key_has_a_declared_range_and_meets_it():
    names = set(leaves(default_config()))
    assert names == set(SCHEMA), (names ^ set(SCHEMA))
    check_tree(default_config())
    check_tree(load_config(default_config_path().parent / "paper.yaml"))


def test_a_key_without_a_declared_range_fails_the_packaged_check():
    cfg = default_config()
    cfg["solver"]["brand_new_key"] = 1
    with pytest.raises(ConfigError, match="solver.brand_new_key.*no declared range"):
        check_tree(cfg)


def _nested(name: str, value) -> dict:
    section, key = name.split(".")
    return {section: {key: value}}


@pytest.mark.parametrize("name, value", HOSTILE, ids=[f"{n}={v!r}" for n, v in HOSTILE])
def test_merge_rejects_values_out_of_range(name, value):
    with pytest.raises(ConfigError, match=name.replace(".", r"\.")):
        merge(default_config(), _nested(name, value))


@pytest.mark.parametrize("name, value", HOSTILE[:11])
def test_set_and_config_file_reject_them_too(tmp_path, name, value):
    text = {"inf": "inf", "nan": "nan"}.get(str(value), repr(value))
    with pytest.raises(ConfigError, match=name.replace(".", r"\.")):
        load_config(None, [f"{name}={text}"])
    section, key = name.split(".")
    (tmp_path / "c.yaml").write_text(f"{section}:\n  {key}: {text}\n")
    with pytest.raises(ConfigError, match=name.replace(".", r"\.")):
        load_config(tmp_path / "c.yaml")


def test_integers_given_as_floats_become_ints():
    cfg = merge(default_config(), {"solver": {"max_iterations": 50.0}})
    assert cfg["solver"]["max_iterations"] == 50 and isinstance(
        cfg["solver"]["max_iterations"], int)


def test_recommendations_only_touch_the_allow_list():
    check_recommendation({"weights": {"sb": 2.5}, "robust": {"t": 0.02},
                          "track": {"min_iou": 0.3}})
    for name in ("solver.method", "solver.max_iterations", "solver.workers",
                 "paper_gd.iterations", "merge.enabled", "detect.model", "association.mode"):
        assert not is_recommendable(name)
        with pytest.raises(ConfigError, match="cannot be recommended"):
            check_recommendation(_nested(name, default_config()[name.split(".")[0]][
                name.split(".")[1]]))
    with pytest.raises(ConfigError, match=r"weights\.t"):
        check_recommendation({"weights": {"t": -1}})


def test_the_allow_list_names_only_declared_keys():
    for pattern in RECOMMENDABLE:
        section, key = pattern.split(".")
        assert any(n.startswith(section + ".") for n in SCHEMA) if key == "*" \
            else pattern in SCHEMA, pattern


def test_a_hostile_onnx_recommendation_is_a_model_error():
    from vid2cad_fg.detect.contract import ModelError, _meta_solver_config

    meta = {"vid2cad.solver_config": '{"solver": {"workers": -3}}'}
    with pytest.raises(ModelError, match="cannot be recommended"):
        _meta_solver_config(meta, "m.onnx")
    meta = {"vid2cad.solver_config": '{"weights": {"t": -2}}'}
    with pytest.raises(ModelError, match=r"weights\.t"):
        _meta_solver_config(meta, "m.onnx")
