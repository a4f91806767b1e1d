"""Configuration: defaults < file < overrides, strict keys, typed values."""

from __future__ import annotations

import pytest

from vid2cad_fg.core.config import default_config, load_config, merge, parse_override
from vid2cad_fg.core.errors import ConfigError


def test_paper_config_restores_the_paper_weights():
    from vid2cad_fg.core.config import default_config_path

    cfg = load_config(default_config_path().parent / "paper.yaml")
    w = cfg["weights"]
    assert (w["t"], w["kappa"], w["R"], w["sb"]) == (20.0, 3.0, 0.1, 3.0)
    assert cfg["floor"]["enabled"] is False             # no term the paper does not have
    assert cfg["solver"]["centre_term"] == "ray"        # its metric translation term
    assert default_config()["weights"]["R"] != 0.1      # the defaults are the measured ones
    assert default_config()["floor"]["enabled"] is True
    assert default_config()["solver"]["centre_term"] == "angular"


def test_the_bench_paper_rows_use_exactly_configs_paper_yaml():
    import yaml

    from vid2cad_fg.core.config import default_config_path
    from vid2cad_fg.kit.bench import PAPER

    text = (default_config_path().parent / "paper.yaml").read_text()
    assert yaml.safe_load(text) == PAPER


def test_precedence_file_then_overrides(tmp_path):
    (tmp_path / "c.yaml").write_text("solver:\n  max_iterations: 7\n  min_depth: 0.2\n")
    cfg = load_config(tmp_path / "c.yaml", ["solver.max_iterations=9"])
    assert cfg["solver"]["max_iterations"] == 9 and cfg["solver"]["min_depth"] == 0.2


def test_exponent_without_dot_is_a_number():
    cfg = load_config(overrides=["solver.relative_error_tol=1e-4"])
    assert cfg["solver"]["relative_error_tol"] == pytest.approx(1e-4)


@pytest.mark.parametrize("item, message", [
    ("solver.nope=1", "unknown config key 'solver.nope'"),
    ("solver.max_iterations=ten", "must be a number"),
    ("solver.use_box_term=3", "must be true or false"),
    ("solver=3", "must be a mapping"),
    ("no_equals_sign", "key=value"),
])
def test_bad_overrides(item, message):
    with pytest.raises(ConfigError, match=message):
        load_config(overrides=[item])


def test_free_form_mapping_takes_new_keys():
    cfg = merge(default_config(), parse_override("single_frame.average_scale={chair: [1, 2, 3]}"))
    assert cfg["single_frame"]["average_scale"] == {"chair": [1, 2, 3]}


def test_unreadable_file(tmp_path):
    with pytest.raises(ConfigError, match="cannot read config"):
        load_config(tmp_path / "missing.yaml")
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="mapping at the top level"):
        load_config(tmp_path / "list.yaml")


def test_code_defaults_are_the_packaged_yamls():
    """One source of defaults: every keyword default and dataclass default that stands for a
    configuration key is the packaged YAML's value, and from_config of the resolved defaults
    gives the default-built object."""
    import inspect

    from vid2cad_fg.associate.tracker import TrackParams
    from vid2cad_fg.cad.mesh import load_cad, model_for
    from vid2cad_fg.detect.runner import Detector
    from vid2cad_fg.io.video_reader import open_video, select_frames
    from vid2cad_fg.merge.cluster import ClusterThresholds
    from vid2cad_fg.merge.verify import VerifyGates

    cfg = default_config()

    def kw(fn) -> dict:
        return {k: p.default for k, p in inspect.signature(fn).parameters.items()
                if p.default is not inspect.Parameter.empty}

    detect = kw(Detector.__init__)
    assert {k: detect[k] for k in ("intra_op_threads", "batch_size", "score_threshold",
                                   "nms_iou", "max_detections")} == \
        {k: cfg["detect"][k] for k in ("intra_op_threads", "batch_size", "score_threshold",
                                       "nms_iou", "max_detections")}
    assert list(detect["providers"]) == cfg["detect"]["providers"]
    video = kw(open_video)
    assert {k: video[k] for k in ("frames", "every", "time_tol", "strict_poses", "match",
                                  "time_offset")} == \
        {k: cfg["input"][k] for k in ("frames", "every", "time_tol", "strict_poses", "match",
                                      "time_offset")}
    assert kw(select_frames) == {"frames": cfg["input"]["frames"], "every": cfg["input"]["every"]}
    assert kw(load_cad)["vertex_count"] == kw(model_for)["vertex_count"] == \
        cfg["cad"]["vertex_count"]
    assert TrackParams() == TrackParams.from_config(cfg) == TrackParams.from_config({})
    assert ClusterThresholds() == ClusterThresholds.from_config(cfg)
    assert VerifyGates() == VerifyGates.from_config(cfg)
    assert TrackParams.from_config({"track": {"max_gap": 3}}).max_gap == 3
