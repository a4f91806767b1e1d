#!/usr/bin/env python
"""Camera refinement inside the online mapper (``cameras.refine``) on drifted videos.

Each seed: a simulated ``medium`` video (40 frames) whose given poses drift as in
tools/bench_refine.py (:class:`vid2cad_fg.kit.synth.drift.DriftModel`), fed frame by frame to
a plain and a refining :class:`~vid2cad_fg.online.OnlineMapper`. Reported per video: the
per-frame latency (median, p95), the mean camera error of the given poses, of ``result()``
at the end and of ``finish()``, and the Scan2CAD global accuracy of both ``finish()``.

    python tools/bench_online_refine.py --seeds 100 104 111
"""

from __future__ import annotations

import argparse
import platform
import shlex
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vid2cad_fg.eval.scan2cad import evaluate
from vid2cad_fg.io import parse_scene
from vid2cad_fg.io.json_io import write_text_atomic
from vid2cad_fg.kit.synth.drift import DriftModel, drift_poses, pose_errors
from vid2cad_fg.kit.synth.simulate import generate
from vid2cad_fg.online import OnlineMapper

PLAIN = {"solver": {"workers": 1}}
REFINE = {"solver": {"workers": 1}, "cameras": {"refine": True}}


def _poses(doc: dict) -> np.ndarray:
    return np.stack([np.asarray(c["camera_to_world"]) for c in doc["cameras"]])


def _fed(folder: Path, doc: dict, cfg: dict) -> tuple[OnlineMapper, np.ndarray]:
    mapper = OnlineMapper({k: v for k, v in doc.items() if k != "frames"}, cfg, base_dir=folder)
    lat = np.array([mapper.add_frame(f).seconds for f in doc["frames"]])
    return mapper, lat


def run_video(seed: int) -> dict:
    """One drifted video: latency, camera errors and accuracy of both mappers."""
    with tempfile.TemporaryDirectory() as tmp:
        v = generate(Path(tmp), seed=seed, n_frames=40, profile="medium")
        doc = drift_poses(v.detections, seed, DriftModel())
        given = np.stack([np.asarray(f["camera_to_world"]) for f in doc["frames"]])
        out = {"seed": seed, "given": pose_errors(given, v.poses)}
        for name, cfg in (("plain", PLAIN), ("refined", REFINE)):
            mapper, lat = _fed(Path(tmp), doc, cfg)
            end, final = mapper.result(), mapper.finish()
            row = {"lat": (np.median(lat) * 1e3, np.percentile(lat, 95) * 1e3),
                   "acc": evaluate(parse_scene(v.scene), parse_scene(final)).global_average()}
            if name == "refined":
                row["result"] = pose_errors(_poses(end), v.poses)
                row["finish"] = pose_errors(_poses(final), v.poses)
            out[name] = row
    return out


def _err(e: tuple) -> str:
    return f"{e[0].mean() * 100:.1f} cm / {e[1].mean():.2f} deg"


def markdown(rows: list[dict], command: str) -> str:
    """The benchmark's table, with the command and the machine."""
    lines = ["# Online camera refinement on drifted videos", "",
             f"Command: `{command}`  ",
             (f"Machine: {platform.platform()}, Python {platform.python_version()}, "
             "2 cores (shared)"), "",
             ("| seed | latency plain / refined, median / p95 ms | camera error: given | "
             "result() | finish() | finish() global % plain / refined |"),
             "|---|---|---|---|---|---|"]
    for r in rows:
        p, q = r["plain"], r["refined"]
        lines.append(f"| {r['seed']} | {p['lat'][0]:.1f} / {p['lat'][1]:.1f}, "
                     f"{q['lat'][0]:.1f} / {q['lat'][1]:.1f} | {_err(r['given'])} | "
                     f"{_err(q['result'])} | {_err(q['finish'])} | "
                     f"{100 * p['acc']:.0f} / {100 * q['acc']:.0f} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[100, 104, 111])
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "online" / "refine.md")
    args = ap.parse_args()
    rows = [run_video(s) for s in args.seeds]
    command = "python tools/bench_online_refine.py " + shlex.join(sys.argv[1:])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(args.out, markdown(rows, command.strip()))
    print(args.out.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
