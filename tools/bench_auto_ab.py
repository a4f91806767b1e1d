"""Before / after: automatic and given association on one simulated video, two source trees.

Each (tree, association) solve runs in its own child process with that tree first on
``PYTHONPATH`` (the CAD cache warmed by one untimed solve), and reports its wall time and its
CPU time (the process and its pool workers, which are joined before the solve returns), so
that a change of work can be told from a change of load on a shared machine. The objects
and dropped groups of the two trees' alignments.json documents are compared.

    python tools/bench_auto_ab.py --before /tmp/base_src 200x500x3 40x160x3

(``OBJECTSxFRAMESxSEED``, a video of ``tools/bench_solve.py``'s ``make_video``; ``--before``
a checkout of the earlier commit, e.g. ``git archive COMMIT | tar -x -C /tmp/base_src``.)
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r'''
import json, resource, sys, time
from pathlib import Path
sys.path.insert(0, sys.argv[7])
from bench_solve import make_video
from vid2cad_fg.core.config import default_config, merge
from vid2cad_fg.pipeline import solve
n_obj, n_frames, seed, mode, out, folder = sys.argv[1:7]
_, ds = make_video(Path(folder), int(n_obj), int(n_frames), int(seed))
cfg = merge(default_config(), {"association": {"mode": mode}})
solve(ds, merge(cfg, {"association": {"mode": "given"}}))         # warm the CAD cache
usage = lambda who: resource.getrusage(who).ru_utime + resource.getrusage(who).ru_stime
c0, k0 = usage(resource.RUSAGE_SELF), usage(resource.RUSAGE_CHILDREN)
t0 = time.perf_counter()
result = solve(ds, cfg)
wall = time.perf_counter() - t0
cpu = usage(resource.RUSAGE_SELF) - c0 + usage(resource.RUSAGE_CHILDREN) - k0
doc = json.loads(json.dumps(result.to_json()))
Path(out).write_text(json.dumps({"objects": doc["objects"], "dropped": doc["dropped"]}))
print(json.dumps({"wall_s": wall, "cpu_s": cpu, "objects": len(result.objects)}))
'''


def run(tree: Path, tag: str, spec: str, mode: str, tmp: Path) -> dict:
    """One timed solve of video ``spec`` with ``tree``'s package; its report and objects."""
    n_obj, n_frames, seed = spec.split("x")
    out = tmp / f"{tag}_{spec}_{mode}.json"
    cmd = [sys.executable, "-c", CHILD, n_obj, n_frames, seed, mode, str(out),
           str(tmp / f"video_{spec}"), str(tree / "tools")]
    proc = subprocess.run(cmd, env={**os.environ, "PYTHONPATH": str(tree)}, cwd=tree,
                          capture_output=True, text=True, check=True)
    return {**json.loads(proc.stdout.strip().splitlines()[-1]), "doc": out.read_text()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("videos", nargs="+", help="OBJECTSxFRAMESxSEED, e.g. 200x500x3")
    parser.add_argument("--before", type=Path, required=True, help="the earlier source tree")
    parser.add_argument("--after", type=Path, default=ROOT, help="default: this tree")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as name:
        for spec in args.videos:
            for mode in ("auto", "given"):
                got = {tag: run(tree.resolve(), tag, spec, mode, Path(name))
                       for tag, tree in (("before", args.before), ("after", args.after))}
                row = {"video": spec, "association": mode,
                       "same_objects": got["before"].pop("doc") == got["after"].pop("doc"),
                       **{f"{t}_{k}": v for t, r in got.items() for k, v in r.items()}}
                rows.append(row)
                print(json.dumps(row), flush=True)
    print("| video | association | before wall / CPU | after wall / CPU | objects | same |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['video']} | {r['association']} | {r['before_wall_s']:.2f} / "
              f"{r['before_cpu_s']:.2f} s | {r['after_wall_s']:.2f} / {r['after_cpu_s']:.2f} s "
              f"| {r['before_objects']} / {r['after_objects']} | {r['same_objects']} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
