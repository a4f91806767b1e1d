#!/usr/bin/env python
"""Long fuzzing campaign of ``vid2cad-fg solve`` (issue 20); writes ``benchmarks/fuzz.md``.

Each case is a valid simulated detections.json with 1-3 structured mutations
(:mod:`vid2cad_fg.kit.fuzz`: hostile numbers, other JSON kinds, deletions, duplicated items,
deep nesting, recommended configurations, CAD paths out of the folder). It is loaded and
solved in a worker process with a time limit; every ``--cli-every``-th case also runs through
the command line (``python -m vid2cad_fg solve``), where the exit status must be 0 with a
strict, finite alignments.json or 2 with one line on stderr and no output file.
Failing cases are saved to ``--failures`` for reproduction.

    python tools/fuzz.py --cases 10000            # the target campaign
    python tools/fuzz.py --cases 200 --out /tmp/fuzz.md   # a quick look
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np

from vid2cad_fg.kit.fuzz import Outcome, check_case, dump, random_case
from vid2cad_fg.kit.synth.simulate import synth_video

_FOLDER: Path | None = None


def _init(folder: str) -> None:
    global _FOLDER
    _FOLDER = Path(folder)
    os.environ.setdefault("VID2CAD_FG_CACHE", str(Path(folder) / "cad-cache"))


def _worker(text: str) -> tuple[str, str, float]:
    start = time.perf_counter()
    out = check_case(text, _FOLDER, f"case-{os.getpid()}.json")
    return out.kind, out.detail, time.perf_counter() - start


def cli_case(text: str, folder: Path, timeout: float) -> Outcome:
    """One case through ``python -m vid2cad_fg solve`` (exit status, stderr, output file)."""
    (folder / "cli.json").write_text(text, encoding="utf-8", errors="surrogatepass")
    out_file = folder / "cli-out.json"
    out_file.unlink(missing_ok=True)
    try:
        proc = subprocess.run([sys.executable, "-m", "vid2cad_fg", "solve", "cli.json", "-o",
                               out_file.name, "--quiet", "--set", "solver.workers=1"],
                              check=False, cwd=folder, capture_output=True, text=True,
                              timeout=timeout, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    except subprocess.TimeoutExpired:
        return Outcome("hang", f"cli over {timeout:g} s")
    lines = [ln for ln in proc.stderr.splitlines() if "ignoring unknown key" not in ln]
    if proc.returncode == 2:
        ok = len(lines) == 1 and lines[0].startswith("vid2cad-fg: error:") \
            and not out_file.exists()
        return Outcome("error" if ok else "traceback", "cli: " + " | ".join(lines)[:200])
    if proc.returncode != 0:
        return Outcome("traceback", f"cli exit {proc.returncode}: {proc.stderr[-200:]}")
    try:
        doc = json.loads(out_file.read_text(), parse_constant=_reject)
    except ValueError as exc:
        return Outcome("non-finite", f"cli output: {exc}")
    bad = [o["id"] for o in doc["objects"]
           if not all(math.isfinite(v) for v in o["t"] + o["q"] + o["s"])]
    return Outcome("non-finite", f"cli objects {bad}") if bad else Outcome("ok", "cli")


def _reject(name: str) -> None:
    raise ValueError(f"non-JSON constant {name}")


def campaign(args: argparse.Namespace, folder: Path) -> dict:
    """Run the cases; returns counts, failures and the slowest case."""
    base, _ = synth_video(folder, seed=args.video_seed, n_objects=3, n_frames=6,
                          profile="noisy")
    rng = np.random.default_rng(args.seed)
    counts, cli_counts, failures, slowest = Counter(), Counter(), [], (0.0, "")
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    pool = ctx.Pool(1, _init, (str(folder),), maxtasksperchild=200)
    for i in range(args.cases):
        case, note = random_case(base, rng, args.mutations)
        text = dump(case)
        try:
            kind, detail, seconds = pool.apply_async(_worker, (text,)).get(args.timeout)
        except mp.TimeoutError:
            pool.terminate()
            pool = ctx.Pool(1, _init, (str(folder),), maxtasksperchild=200)
            kind, detail, seconds = "hang", f"over {args.timeout:g} s", args.timeout
        counts[kind] += 1
        slowest = max(slowest, (seconds, note))
        outcomes = [Outcome(kind, detail)]
        if args.cli_every and i % args.cli_every == 0:
            outcomes.append(cli_case(text, folder, args.timeout))
            cli_counts[outcomes[-1].kind] += 1
        for out in outcomes:
            if out.failed:
                failures.append((i, out.kind, note, out.detail))
                if args.failures:
                    args.failures.mkdir(parents=True, exist_ok=True)
                    (args.failures / f"case-{i}.json").write_text(text)
        if args.progress and (i + 1) % 500 == 0:
            print(f"{i + 1} cases: {dict(counts)}", file=sys.stderr)
    pool.terminate()
    return {"counts": counts, "cli": cli_counts, "failures": failures, "slowest": slowest}


def report(args: argparse.Namespace, res: dict, seconds: float) -> str:
    """The markdown report."""
    c, cli = res["counts"], res["cli"]
    lines = [
        "# Fuzzing `solve` (issue 20)", "",
        f"Command: `python tools/fuzz.py {shlex.join(args.argv)}`  ",
        (f"Machine: {platform.platform()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, {time.strftime('%Y-%m-%d')}, {seconds:.0f} s wall"
        f"{' (' + args.note + ')' if args.note else ''}"), "",
        ("Each case: a valid 3-object, 6-frame `noisy` simulated video with 1-"
        f"{args.mutations} structured mutations (vid2cad_fg/kit/fuzz.py), loaded and solved "
        f"in a worker process with a {args.timeout:g} s limit. Property: a clean error or a "
        "strict alignments.json with finite poses."), "",
        "| outcome | in-process | through the CLI |", "|---|---:|---:|",
    ]
    for kind in ("error", "ok", "traceback", "non-finite", "hang"):
        lines.append(f"| {kind} | {c.get(kind, 0)} | {cli.get(kind, 0)} |")
    lines += ["", (f"Cases: {args.cases} (CLI: every {args.cli_every}th, {sum(cli.values())}). "
              f"Failures: {len(res['failures'])}. Slowest case: {res['slowest'][0]:.2f} s "
              f"({res['slowest'][1]})."), ""]
    for i, kind, note, detail in res["failures"][:50]:
        lines.append(f"- case {i}: {kind}: {note} -> {detail}")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", type=int, default=10_000)
    p.add_argument("--seed", type=int, default=0, help="seed of the mutations")
    p.add_argument("--video-seed", type=int, default=1, help="seed of the base video")
    p.add_argument("--mutations", type=int, default=3, help="at most this many per case")
    p.add_argument("--timeout", type=float, default=60.0, help="seconds before a hang")
    p.add_argument("--cli-every", type=int, default=50, help="0: no CLI cases")
    p.add_argument("--failures", type=Path, help="folder for failing cases")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "fuzz.md")
    p.add_argument("--note", default="", help="a note on the machine (e.g. 'under load')")
    p.add_argument("--progress", action="store_true")
    args = p.parse_args(argv)
    args.argv = sys.argv[1:] if argv is None else argv
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        res = campaign(args, Path(tmp))
    text = report(args, res, time.perf_counter() - start)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(text)
    return 1 if res["failures"] else 0


if __name__ == "__main__":
    sys.exit(main())
