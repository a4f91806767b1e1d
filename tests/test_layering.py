"""The package's layout follows the pipeline: each stage imports only the stages before it.

:data:`STAGES` declares the order, lowest first. Every ``import`` of every module of
``vid2cad_fg`` (lazy ones inside functions included) is read with :mod:`ast`; a module may
import its own stage and the stages before it, never a later one, and the module graph has no
cycle. The metrics (``eval``) are a leaf that takes only the ground floor and io, and the
runtime never loads the experiment kit or torch (checked in a fresh interpreter).
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "vid2cad_fg"

STAGES: tuple[tuple[str, ...], ...] = (
    ("core",),                      # vocabulary, types, geometry, errors, configuration
    ("io", "schemas"),              # the interchange files and posed-video readers
    ("cad",),                       # CAD meshes and the CAD vote
    ("detect",),                    # the ONNX detector: a video -> a DetectionSet
    ("associate",),                 # which detections are one object (tracker, track ids)
    ("graph",),                     # factors, problem, initialisation, solve, scene priors
    ("merge",),                     # cluster, verify, reassign: after the first solve
    ("baselines",),                 # the paper's single-frame and gradient-descent references
    ("eval",),                      # metrics (a leaf: core and io only)
    ("diagnose",),                  # drop reasons and input warnings (the pipeline logs them)
    ("pipeline", ""),               # solve(); "" is vid2cad_fg/__init__.py, which wraps it
    ("online",),                    # the online mapper (frame by frame; the pipeline's passes)
    ("viz",),                       # overlays, GLB, rerun
    ("batch",),                     # many videos
    ("kit",),                       # the experiment kit: simulator, bench, fuzz (not runtime)
    ("cli", "__main__"),            # the vid2cad-fg command
)
LEAF = {"eval": {"core", "io", "eval"}}
RUNTIME_FORBIDDEN = ("vid2cad_fg.kit", "torch", "tools")


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def imports(name: str) -> set[str]:
    """The vid2cad_fg modules that module ``name`` imports anywhere in its body
    (``from pkg import sub`` counts as importing ``pkg.sub`` when that is a module)."""
    path = MODULES[name]
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] == "vid2cad_fg"}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                head = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*head, *([node.module] if node.module else [])])
            if base.split(".")[0] != "vid2cad_fg":
                continue
            subs = {f"{base}.{a.name}" for a in node.names} & MODULES.keys()
            out |= subs or {base}
            if len(subs) < len(node.names):
                out.add(base)
    return out


def stage(name: str) -> int:
    """Index in :data:`STAGES` of a module (by its first component below vid2cad_fg)."""
    top = name.split(".")[1] if "." in name else ""
    for i, members in enumerate(STAGES):
        if top in members:
            return i
    raise AssertionError(f"{name}: no stage declared for '{top}' (tests/test_layering.py)")


def test_every_module_has_a_stage():
    assert {name: stage(name) for name in MODULES}


def test_every_package_is_installed():
    """pyproject.toml lists every package folder (a wheel would leave out any other)."""
    tomllib = pytest.importorskip("tomllib", reason="tomllib is Python 3.11+")
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"][
        "packages"])
    folders = {module_name(p) for p in PACKAGE.rglob("__init__.py")}
    assert listed - {"vid2cad_fg.configs", "vid2cad_fg.models"} == folders


def test_no_import_from_a_later_stage():
    bad = [f"{name} (stage {STAGES[stage(name)][0]}) imports {dep} "
           f"(stage {STAGES[stage(dep)][0]})"
           for name in MODULES for dep in sorted(imports(name)) if stage(dep) > stage(name)]
    assert bad == []


def test_eval_is_a_leaf_over_core_and_io():
    bad = {name: sorted(d for d in imports(name) if d.split(".")[1] not in LEAF["eval"])
           for name in MODULES if name.startswith("vid2cad_fg.eval")}
    assert {k: v for k, v in bad.items() if v} == {}


def test_no_import_cycle():
    graph = {name: sorted(d for d in imports(name) if d in MODULES) for name in MODULES}
    state: dict[str, int] = {}

    def visit(node: str, trail: list[str]) -> list[str] | None:
        state[node] = 1
        for dep in graph[node]:
            if state.get(dep) == 1:
                return [*trail, node, dep]
            if dep not in state and (cycle := visit(dep, [*trail, node])):
                return cycle
        state[node] = 2
        return None

    for name in graph:
        assert name in state or visit(name, []) is None, visit(name, [])


@pytest.mark.parametrize("source", [
    "def f():\n    from ..kit.synth.cads import CLASS_SIZES\n",
    "import vid2cad_fg.pipeline\n",
    "from vid2cad_fg import cli\n",
])
def test_the_checker_sees_late_imports(source, tmp_path, monkeypatch):
    """A module of io (the probe) that imports a later stage, lazily or not, is caught."""
    (tmp_path / "probe.py").write_text(source)
    monkeypatch.setitem(MODULES, "vid2cad_fg.io.probe", tmp_path / "probe.py")
    found = imports("vid2cad_fg.io.probe")
    assert any(stage(d) > stage("vid2cad_fg.io") for d in found), found


PROBE = """
import json, sys
import vid2cad_fg.pipeline, vid2cad_fg.eval
after_import = sorted(sys.modules)
if len(sys.argv) > 1:
    import vid2cad_fg
    for method in ("fg", "single-frame", "single-frame-avg", "paper-gd"):
        vid2cad_fg.solve(sys.argv[1], {"solver": {"method": method, "workers": 1},
                                       "paper_gd": {"iterations": 5}})
print(json.dumps({"import": after_import, "solve": sorted(sys.modules)}))
"""


def loaded(*args: str) -> dict[str, list[str]]:
    out = subprocess.run([sys.executable, "-c", PROBE, *args], capture_output=True, text=True,
                         check=True, cwd=ROOT)
    return json.loads(out.stdout.strip().splitlines()[-1])


def forbidden(modules: list[str]) -> list[str]:
    return [m for m in modules if any(m == f or m.startswith(f + ".") for f in RUNTIME_FORBIDDEN)]


def test_the_runtime_loads_no_kit_and_no_torch():
    """``import vid2cad_fg.pipeline, vid2cad_fg.eval`` and solving the example with every
    method load no simulator, bench or torch module."""
    mods = loaded(str(ROOT / "examples" / "synth_room" / "detections.json"))
    assert "vid2cad_fg.pipeline" in mods["import"] and "vid2cad_fg.eval.scan2cad" in mods["import"]
    assert "vid2cad_fg.baselines.paper_gd" in mods["solve"]          # the probe did solve
    assert forbidden(mods["import"]) == [] and forbidden(mods["solve"]) == []


def test_the_probe_sees_the_kit():
    code = "import json, sys; import vid2cad_fg.kit.bench; print(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT)
    assert "vid2cad_fg.kit.bench" in forbidden(json.loads(out.stdout))
