"""Ground truth as users have it: scene.json, Scan2CAD entries, lists of entries, folders.

- a ``vid2cad-scene`` / ``vid2cad-alignments`` document (:func:`~.scene.load_scene`);
- one Scan2CAD annotation entry (an object with ``aligned_models``), or a JSON list of them
  (``full_annotations.json``; the real per-scene files are one-entry lists);
- ``scannet_cad_appearances.json``: ``{scan: {"catid_idcad": count}}``.

:func:`collect_pairs` pairs ground truth with predictions for ``vid2cad-fg eval`` and returns
warnings (scene-name mismatch, predictions without ground truth) for the caller to print.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from ..core.errors import InputError
from ..core.types import Scene
from .export import gt_centres
from .json_io import key_path, read_json
from .scan2cad import scan2cad_entry_to_scene
from .scene import load_scene, parse_scene


def _is_entry(doc: object) -> bool:
    return isinstance(doc, dict) and "aligned_models" in doc


def _entry(doc: dict, path: Path, json_path: str = "") -> Scene:
    scene = scan2cad_entry_to_scene(doc, str(path), json_path)
    scene.source = path
    return scene


def load_gt(path: str | Path, scene: str | None = None) -> Scene:
    """One ground-truth scene from a scene.json, a Scan2CAD entry or a list of entries.

    A list with more than one entry needs ``scene`` (its ``id_scan``); a one-entry list gives
    its entry whatever ``scene`` says (the caller compares the names).

    Raises:
        InputError: unreadable file, no entry for ``scene``, or any broken rule.
    """
    path = Path(path)
    doc = read_json(path)
    if _is_entry(doc):
        return _entry(doc, path)
    if isinstance(doc, list):
        entries = load_entries(path, doc)
        if len(entries) == 1:
            return next(iter(entries.values()))
        if scene is None:
            raise InputError(path, "$", f"a scene name (--scene, or the prediction's 'scene') "
                             f"to pick one of {len(entries)} entries")
        if scene not in entries:
            raise InputError(path, "$", f"an entry with id_scan {scene!r}")
        return entries[scene]
    return _source(parse_scene(doc, file=str(path)), path)


def _source(scene: Scene, path: Path) -> Scene:
    scene.source = path.resolve()
    return scene


def load_entries(path: str | Path, doc: object | None = None) -> dict[str, Scene]:
    """``{id_scan: Scene}`` of a JSON list of Scan2CAD entries, in file order.

    Raises:
        InputError: not a list of entries, an entry without ``id_scan``, or a duplicate one.
    """
    path = Path(path)
    doc = read_json(path) if doc is None else doc
    if not isinstance(doc, list):
        raise InputError(path, "$", "a list of Scan2CAD annotation entries", doc)
    out: dict[str, Scene] = {}
    for i, entry in enumerate(doc):
        if not _is_entry(entry):
            raise InputError(path, f"[{i}]", "a Scan2CAD entry (an object with aligned_models)",
                             entry)
        name = entry.get("id_scan")
        if not isinstance(name, str) or not name or name in out:
            raise InputError(path, f"[{i}].id_scan", "a scan name not used by another entry",
                             name)
        out[name] = _entry(entry, path, f"[{i}]")
    return out


def load_cad_appearances(path: str | Path) -> dict[str, dict[str, int]]:
    """``scannet_cad_appearances.json``: ``{scan: {"catid_idcad": count >= 0}}``.

    Raises:
        InputError: anything else, naming the first bad key.
    """
    path = Path(path)
    doc = read_json(path)
    if not isinstance(doc, dict):
        raise InputError(path, "$", "an object {scan: {\"catid_idcad\": count}}", doc)
    for scan, counts in doc.items():
        if not isinstance(counts, dict):
            raise InputError(path, key_path("", scan), "an object {\"catid_idcad\": count}",
                             counts)
        for key, n in counts.items():
            where = key_path(key_path("", scan), key)
            if "_" not in key:
                raise InputError(path, where, "a key 'catid_idcad' (synset, '_', model id)")
            if isinstance(n, bool) or not isinstance(n, int) or n < 0:
                raise InputError(path, where, "a count: an integer >= 0", n)
    return doc


@dataclass
class Pairs:
    """(name, ground truth, prediction or None) per scene, and warnings to show the user."""

    pairs: list[tuple[str, Scene, Scene | None]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def pair_files(gt: Path, pred: Path, scene: str | None = None) -> Pairs:
    """One prediction file against one ground-truth file (any of :func:`load_gt`'s kinds)."""
    p = load_scene(pred)
    name = scene or p.scene
    g = load_gt(gt, name)
    out = Pairs()
    if g.scene and p.scene and g.scene != p.scene:
        out.warnings.append(f"{gt} is scene {g.scene!r} but {pred} is scene {p.scene!r}")
    out.pairs.append((name or g.scene or Path(pred).stem, g, p))
    return out


def pair_dirs(gt_dir: Path, pred_dir: Path) -> Pairs:
    """Every ``gt_dir/<scene>.json`` (scene.json or entry) with ``pred_dir/<scene>.json``.

    A GT file without a prediction is paired with None; prediction files without a GT file
    are warned about. A GT entry's prediction is also found under its ``id_scan``.
    """
    out = Pairs()
    preds = {p.stem: p for p in _json_files(pred_dir)}
    used = set()
    for path in _json_files(gt_dir):
        g = load_gt(path)
        stem = path.stem if path.stem in preds else g.scene if g.scene in preds else None
        used.add(stem)
        out.pairs.append((path.stem, g, load_scene(preds[stem]) if stem else None))
        if stem and g.scene and stem != g.scene and stem == path.stem:
            out.warnings.append(f"{path} is scene {g.scene!r}, paired with {preds[stem]} by "
                                f"file name")
    out.warnings += _orphans([p for s, p in preds.items() if s not in used], gt_dir)
    if not out.pairs:
        raise InputError(gt_dir, "$", "a folder with at least one <scene>.json ground-truth "
                         "file")
    return out


def _json_files(folder: Path) -> list[Path]:
    """The ``*.json`` files of ``folder``, sorted; InputError when it is not a folder."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(folder, "$", "an existing folder of <scene>.json files")
    return sorted(folder.glob("*.json"))


def pair_list(gt_list: Path, pred_dir: Path, scenes: Path | None = None) -> Pairs:
    """Predictions ``pred_dir/<scene>.json`` against the entries of a list of Scan2CAD entries.

    Scenes with a prediction are paired (a list such as ``full_annotations.json`` holds every
    scan), and so are the scenes named in ``scenes`` (a text file, one id per line, e.g.
    ROCA's ``scannetv2_val.txt``), with None where they have no prediction. A prediction whose
    scene has no entry is warned about; so are listed scenes without one.
    """
    entries = load_entries(gt_list)
    out = Pairs()
    orphans = []
    for path in _json_files(pred_dir):
        p = load_scene(path)
        name = path.stem if path.stem in entries else p.scene
        if name not in entries:
            orphans.append(path)
            continue
        out.pairs.append((name, entries[name], p))
    out.warnings += _orphans(orphans, gt_list)
    if scenes is not None:
        _add_listed(out, entries, read_scene_list(scenes), gt_list)
    if not out.pairs:
        raise InputError(pred_dir, "$", f"at least one <scene>.json prediction of a scene "
                         f"that {gt_list} has an entry for (or --scenes naming one)")
    return out


def read_scene_list(path: Path) -> list[str]:
    """Scene ids of a text file, one per line (blank lines and ``#`` comments skipped)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, "$", "a readable text file of scene ids", str(exc)) from None
    names = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
    if not names:
        raise InputError(path, "$", "at least one scene id, one per line")
    return names


def _add_listed(out: Pairs, entries: dict, names: list[str], gt_list: Path) -> None:
    have = {n for n, _, _ in out.pairs}
    missing = [n for n in names if n not in entries]
    out.pairs += [(n, entries[n], None) for n in names if n in entries and n not in have]
    if missing:
        out.warnings.append(f"{len(missing)} listed scene(s) have no entry in {gt_list}: "
                            f"{', '.join(missing[:5])}{' ...' if len(missing) > 5 else ''}")


def load_export_inputs(paths: list[Path], gt: Path | None = None, scene: str | None = None
                       ) -> tuple[dict[str, Scene], dict, list[str]]:
    """(``{scene: alignments}``, CAD centres from ``gt``, warnings) for ``vid2cad-fg export``.

    A scene is named by ``scene``, else its ``scene`` key, else its file stem. ``gt`` (a
    scene.json, a Scan2CAD entry or a list of entries) gives ``{(catid, id_cad): centre}`` from
    its objects' ``extra["center"]`` (:func:`~.export.gt_centres`); a list gives every entry's.

    Raises:
        InputError: a bad file, or two inputs naming the same scene.
    """
    scenes: dict[str, Scene] = {}
    for path in paths:
        s = load_scene(path)
        name = scene or s.scene or Path(path).stem
        if name in scenes:
            raise InputError(path, "scene", "a scene name not used by another input", name)
        scenes[name] = s
    if gt is None:
        return scenes, {}, []
    truth = _gt_scenes(Path(gt))
    names = {g.scene for g in truth}
    warnings = [] if None in names else [f"{gt} has no entry for scene {n!r}" for n in scenes
                                         if n not in names]
    return scenes, gt_centres(truth), warnings


def _gt_scenes(gt: Path) -> list[Scene]:
    """Every ground-truth scene of ``gt``: each entry of a list, else the one of :func:`load_gt`."""
    doc = read_json(gt)
    if isinstance(doc, list):
        return list(load_entries(gt, doc).values())
    scene = load_gt(gt)
    for i, obj in enumerate(scene.objects):      # a scene.json's extra keys are unchecked
        if "center" in obj.extra and not _is_point(obj.extra["center"]):
            raise InputError(gt, f"objects[{i}].center", "3 finite numbers (the CAD's "
                             "bounding-box centre in its own frame)", obj.extra["center"])
    return [scene]


def _is_point(value: object) -> bool:
    return (isinstance(value, list) and len(value) == 3
            and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                    and math.isfinite(v) for v in value))


def _orphans(paths: list[Path], where: Path) -> list[str]:
    if not paths:
        return []
    names = ", ".join(p.name for p in paths[:5]) + (" ..." if len(paths) > 5 else "")
    text = f"{len(paths)} prediction file(s) without ground truth in {where} are ignored: "
    return [text + names]


__all__ = ["Pairs", "load_cad_appearances", "load_entries", "load_export_inputs", "load_gt",
           "pair_dirs", "pair_files", "pair_list", "read_scene_list"]
