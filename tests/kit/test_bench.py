"""``vid2cad-fg bench`` end to end on one tiny clean video."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from vid2cad_fg.core.geometry import quat_to_matrix
from vid2cad_fg.kit.bench import ROWS, format_report, run_bench, write_outputs


@pytest.fixture(scope="module")
def report():
    rows = tuple(r for r in ROWS if r.id in ("F", "a4", "b1", "b5", "paper-gd"))
    return run_bench(["clean"], n_videos=1, seed=3, n_frames=12, n_objects=3, rows=rows,
                     workers=1)


def test_rows_and_metrics(report):
    rows = report["profiles"]["clean"]
    assert list(rows) == ["F", "a4", "b1", "b5", "paper-gd"]
    for r in rows.values():
        assert 0.0 <= r["class_average"] <= 1.0 and r["n_gt"] == 3
        assert set(r["odam"]) == {"0.25", "0.5", "0.7"}
        assert set(r["curves"]) == {"translation", "rotation", "scale"}
    # noise-free input is solved essentially exactly by the factor graph
    assert rows["a4"]["global_average"] == pytest.approx(1.0)
    assert rows["a4"]["odam"]["0.7"]["recall"] == pytest.approx(1.0)
    # the b1 oracle (ground-truth depth and scale) places every clean detection exactly
    assert rows["b1"]["global_average"] == pytest.approx(1.0)
    assert rows["b1"]["curves"]["translation"]["class_average"][1] == pytest.approx(1.0)
    # the same videos under the official scripts' rules (right CADs retrieved on clean input)
    assert rows["a4"]["protocols"]["scan2cad"]["global_average"] == pytest.approx(1.0)
    assert rows["a4"]["protocols"]["vid2cad"] == {
        "category": 100.0, "benchmark": 100.0, "instance (all)": 100.0,
        "instance (benchmark)": 100.0}


def test_b1_oracle_is_exact_in_depth_and_scale_under_noise(tmp_path):
    from vid2cad_fg.core.config import default_config, merge
    from vid2cad_fg.io import parse_detections, parse_scene
    from vid2cad_fg.kit.bench import GIVEN, cad_boxes, oracle_solve
    from vid2cad_fg.kit.synth import synth_video

    det, scene = synth_video(tmp_path, seed=5, n_objects=3, n_frames=10, profile="high")
    ds = parse_detections(det, base_dir=tmp_path)
    gt = parse_scene(scene)
    objects = oracle_solve(ds, merge(default_config(), GIVEN), gt).objects
    assert objects
    box_of, by_id = cad_boxes(ds), {o.id: o for o in gt.objects}
    for obj in objects:
        truth = by_id[obj["track_ids"][0]]
        assert np.allclose(obj["s"], truth.s)                      # ground-truth scale
        frame = next(f for f in ds.frames if f.index == obj["frames"][0])
        lo, hi = box_of(truth)
        centre = np.asarray(truth.t) + quat_to_matrix(truth.q) @ (np.asarray(truth.s) *
                                                                  (lo + hi) / 2)
        T = frame.camera.world_to_camera
        assert (T[:3, :3] @ obj["box_centre"] + T[:3, 3])[2] == \
            pytest.approx((T[:3, :3] @ centre + T[:3, 3])[2])     # ground-truth depth


def test_report_and_files(report, tmp_path):
    text = format_report(report)
    assert "### profile `clean`" in text and "| F |" in text and "class avg." in text
    assert "| id | vid2cad-fg class / global | scan2cad class / global |" in text
    assert "| a4 | 100.0 / 100.0 | 100.0 / 100.0 | 100.0 / 100.0 / 100.0 |" in text
    b1, b5, gd = (100 * report["profiles"]["clean"][r]["class_average"]
                  for r in ("b1", "b5", "paper-gd"))
    assert (f"- b1 / b5 / paper-gd against the paper's real videos (how realistic the profile "
            f"is): {b1:.1f} / {b5:.1f} / {gd:.1f} (paper 33.7 / 11.6 / 30.7)") in text
    f, b5 = (report["profiles"]["clean"][r] for r in ("F", "b5"))
    assert len(f["video_counts"]) == 1 and np.sum(f["video_counts"][0][1]) == 3
    ratio = f["class_average"] / b5["class_average"]      # one video: a zero-width interval
    assert (f"F / b5 class average (target >= 3x; the paper 2.6x): {ratio:.2f}x (90 % interval "
            f"over videos {ratio:.2f}x to {ratio:.2f}x)") in text
    paths = write_outputs(report, tmp_path, plots=True)
    names = sorted(p.name for p in paths)
    assert names == ["bench.json", "bench.md", "curves_clean.png"]
    assert json.loads((tmp_path / "bench.json").read_text())["profiles"]["clean"]["F"]


def test_cli_rejects_bad_options(tmp_path):
    for args, message in ((["--profiles", "loud"], "--profiles"),
                          (["--rows", "Z"], "--rows"), (["--videos", "0"], "--videos"),
                          (["--variant", "tilted"], "--variant"),
                          (["--set", "floor.nope=1"], "unknown config key 'floor.nope'")):
        out = subprocess.run([sys.executable, "-m", "vid2cad_fg", "bench", *args,
                              "--out", str(tmp_path)], capture_output=True, text=True,
                             check=False)
        assert out.returncode == 2 and message in out.stderr
        assert len(out.stderr.strip().splitlines()) == 1


def test_cli_bad_layout_is_one_line_and_does_not_hang(tmp_path):
    """A worker's InputError crosses the process pool (it pickles) and ends the run."""
    bad = tmp_path / "layout.json"
    bad.write_text('{"id_scan": "x"}')
    for extra, message in ((["--layouts", str(tmp_path / "none.json")],
                            "--layouts: " + str(tmp_path / "none.json") + ": no such file"),
                           (["--layouts", str(bad)], "layout.json: trs: expected")):
        out = subprocess.run([sys.executable, "-m", "vid2cad_fg", "bench", "--videos", "1",
                              "--profiles", "low", "--rows", "F", *extra, "--out",
                              str(tmp_path / "out")], capture_output=True, text=True,
                             check=False)
        assert out.returncode == 2 and message in out.stderr, out.stderr
        assert len(out.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_real_layouts_are_the_rooms_in_turn(tmp_path):
    """With --layouts, video k is the k mod n-th Scan2CAD room, with its real CAD models."""
    from tests.kit.synth.conftest import need_data
    from vid2cad_fg.io.scan2cad import load_scan2cad_entry

    index = need_data("cads", "cads.json")
    layouts = tuple(need_data("scan2cad", s, "full_annotations_entry.json")
                    for s in ("scene0470_00", "scene0339_00"))
    rows = tuple(r for r in ROWS if r.id in ("F", "a4"))
    report = run_bench(["low"], n_videos=3, seed=5, n_frames=20, n_objects=2, rows=rows,
                       workers=1, cad_index=index, layouts=layouts)
    counted = [len(load_scan2cad_entry(p).objects) for p in layouts]
    a4 = report["profiles"]["low"]["a4"]
    assert a4["n_gt"] == 2 * counted[0] + counted[1]          # rooms 0, 1, 0; not 2 objects
    assert a4["global_average"] > 0.8
    s = report["settings"]
    assert s["layouts"] == [str(p) for p in layouts] and s["objects"] is None
    text = format_report(report)
    assert "Rooms: the Scan2CAD layouts `scene0470_00`, `scene0339_00`, in turn" in text
    assert "CAD models: `cads.json`" in text


def test_cli_variant_and_overrides_reach_every_row(tmp_path):
    """--variant unaligned and --set go into the report; the priors-off rows run beside F."""
    out = subprocess.run([sys.executable, "-m", "vid2cad_fg", "bench", "--videos", "1",
                          "--profiles", "clean", "--frames", "12", "--objects", "4",
                          "--rows", "F,F-nopriors", "--variant", "unaligned", "--set",
                          "manhattan.max_cost_increase=0.1", "--no-plots", "--out",
                          str(tmp_path)], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    report = json.loads((tmp_path / "bench.json").read_text())
    assert report["settings"]["variant"] == "unaligned"
    assert report["settings"]["overrides"] == {"manhattan": {"max_cost_increase": 0.1}}
    md = (tmp_path / "bench.md").read_text()
    assert "Room variant: `unaligned`" in md and "F - F-nopriors" in md


def test_given_rows_do_not_warn_per_video_of_untracked_false_positives(tmp_path):
    """The simulated false positives have no track_id; the given-association rows skip them
    in every video, which the bench says only with -v (the warning is per video)."""
    said = []
    for verbose in ([], ["-v"]):
        out = subprocess.run([sys.executable, "-m", "vid2cad_fg", "bench", "--videos", "2",
                              "--profiles", "mask2cad", "--frames", "12", "--objects", "4",
                              "--rows", "a4", "--no-plots", *verbose, "--out",
                              str(tmp_path / f"out{len(verbose)}")],
                             capture_output=True, text=True, check=False)
        assert out.returncode == 0, out.stderr
        said.append("detections without track_id skipped" in out.stderr)
    assert said == [False, True]
