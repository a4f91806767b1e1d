"""docs/formats.md is self-contained and its examples are valid files."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

from vid2cad_fg.io import parse_detections, parse_scene

ROOT = Path(__file__).resolve().parents[1]
FORMATS = ROOT / "docs" / "formats.md"


def json_blocks() -> list[dict]:
    """The ```json code blocks of docs/formats.md, parsed, in order."""
    blocks = re.findall(r"```json\n(.*?)```", FORMATS.read_text(), flags=re.DOTALL)
    return [json.loads(b) for b in blocks]


def test_examples_parse() -> None:
    """The detections, alignments and scene examples are accepted by the readers."""
    det, al, scene = json_blocks()
    for model in det["cad_models"]:
        model.pop("path")                 # the example's mesh is not shipped
    ds = parse_detections(det, "formats.md")
    assert len(ds.frames[0].detections) == 1 and ds.solver_config == {"weights": {"sb": 3.0}}
    assert parse_scene(al, "formats.md").objects[0].cls == "chair"
    assert parse_scene(scene, "formats.md").kind == "vid2cad-scene"


def test_no_reference_outside_the_repository() -> None:
    """README, docs, package and --help texts point to docs/formats.md, never ../shared."""
    files = [ROOT / "README.md", *ROOT.glob("docs/*.md"), *ROOT.glob("vid2cad_fg/**/*.py"),
             *ROOT.glob("vid2cad_fg/schemas/*.json")]
    bad = [str(f.relative_to(ROOT)) for f in files if re.search(r"\bFORMATS\b", f.read_text())
           or "../shared" in f.read_text() and f.suffix == ".md"]
    assert bad == []
    for command in ("solve", "detect", "run"):
        out = subprocess.run([sys.executable, "-m", "vid2cad_fg", command, "--help"],
                             capture_output=True, text=True, check=True).stdout
        assert "FORMATS.md" not in out and "shared" not in out
    assert "docs/formats.md" in (ROOT / "README.md").read_text()


def test_readme_links_exist() -> None:
    """Every relative link of README.md and docs/ resolves inside the repository."""
    for doc in (ROOT / "README.md", *ROOT.glob("docs/*.md")):
        for target in re.findall(r"\]\(([^)#:]+)(?:#[^)]*)?\)", doc.read_text()):
            assert (doc.parent / target).exists(), f"{doc.name}: {target}"
