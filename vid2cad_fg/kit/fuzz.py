"""Structured mutations of a valid detections.json, and the one property every input must meet.

The property (issue 20): reading and solving any file ends in a clean
:class:`~vid2cad_fg.core.errors.Vid2CadError` (InputError, ConfigError, ...) or in a result whose
alignments.json is strict JSON with finite poses -- never another exception, never NaN or
infinity, never a hang. :func:`check_case` runs one file and classifies the outcome;
:func:`mutate` applies one mutation (set, delete, duplicate, nest) at a JSON path of the
document. ``tests/kit/test_fuzz.py`` draws the mutations with hypothesis, ``tools/fuzz.py``
draws many more with a seeded numpy generator.
"""

from __future__ import annotations

import copy
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.config_schema import SCHEMA
from ..core.errors import Vid2CadError

Path_ = tuple  # a JSON path: keys and indices from the document root

HOSTILE_NUMBERS = (0, -1, 1, 2, 0.5, -0.5, 1e-308, -1e-308, 1e-9, 1e9, 1e20, 1e308, -1e308,
                   10**400, -(10**30), 2**63, 2**63 - 1, float("nan"), float("inf"),
                   float("-inf"), 3.0, 1296, 968, 5e-324)
"""Numbers at and beyond every physical range (huge, tiny, negative, non-finite)."""
HOSTILE_OTHERS = ("", "x", "chair", "../../etc/passwd.obj", "/etc/hostname.obj", None, True,
                  False, [], {}, [0, 0, 0], [1, 1], [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
                  {"weights": {"t": 0}}, {"solver": {"workers": -3}}, "\u00e9\u0000")
"""Values of every other JSON kind, including paths out of the folder and configs."""
OPS = ("set", "set", "set", "delete", "duplicate", "nest", "config", "deep")
DEEP = "__vid2cad_fg_fuzz_deep__"
"""A ``set`` of this string becomes 3,000 levels of nesting in :func:`dump` (too deep for a
Python structure: json.dumps and copy.deepcopy would recurse)."""


@dataclass(frozen=True)
class Outcome:
    """How one case ended: ``error`` (a clean Vid2CadError), ``ok`` (finite result), or a
    failure of the property: ``traceback`` or ``non-finite``; ``detail`` says more."""

    kind: str
    detail: str = ""

    @property
    def failed(self) -> bool:
        """Whether the property is broken."""
        return self.kind not in ("error", "ok")


def json_paths(doc: object, prefix: Path_ = ()) -> list[Path_]:
    """Every path to a value inside ``doc`` (the root excluded), depth first."""
    out: list[Path_] = []
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) \
        if isinstance(doc, list) else ()
    for key, value in items:
        out.append((*prefix, key))
        out.extend(json_paths(value, (*prefix, key)))
    return out


def nested(depth: int) -> list:
    """A list nested ``depth`` levels deep."""
    value: list = []
    for _ in range(depth - 1):
        value = [value]
    return value


def mutate(doc: dict, path: Path_, op: str, value: object) -> dict:
    """A copy of ``doc`` with one mutation at ``path``.

    ``set``: the value there becomes ``value``; ``delete``: removed; ``duplicate``: a list
    item or key repeated (a list gets ``value`` copies of the item, ``value`` an int); ``nest``:
    the value wrapped ``value`` levels deep; ``config``: ``solver_config`` gets the dotted key
    ``path[0]`` set to ``value``; ``deep``: like ``set`` (of :data:`DEEP`).
    """
    out = copy.deepcopy(doc)
    if op == "config":
        section, key = str(path[0]).split(".", 1)
        out.setdefault("solver_config", {}).setdefault(section, {})[key] = value
        return out
    parent = out
    for key in path[:-1]:
        parent = parent[key]
    last = path[-1]
    if op in ("set", "deep"):
        parent[last] = value
    elif op == "delete":
        del parent[last]
    elif op == "duplicate" and isinstance(parent, list):
        parent[last:last] = [copy.deepcopy(parent[last]) for _ in range(int(value))]
    elif op == "nest":
        inner = nested(int(value))
        node = inner
        while node:
            node = node[0]
        node.append(parent[last])
        parent[last] = inner
    return out


def random_case(doc: dict, rng: np.random.Generator, n_mutations: int = 2) -> tuple[dict, str]:
    """``doc`` with 1 to ``n_mutations`` random mutations; and their description."""
    notes = []
    for _ in range(int(rng.integers(1, n_mutations + 1))):
        op = OPS[int(rng.integers(len(OPS)))]
        paths = json_paths(doc)
        if op == "config":
            path: Path_ = (sorted(SCHEMA)[int(rng.integers(len(SCHEMA)))],)
        else:
            path = paths[int(rng.integers(len(paths)))]
        value = _random_value(rng, op)
        doc = mutate(doc, path, op, value)
        notes.append(f"{op} {_path_text(path)} {_short(value)}")
    return doc, "; ".join(notes)


def _random_value(rng: np.random.Generator, op: str) -> object:
    if op == "duplicate":
        return int(rng.choice([1, 2, 50]))
    if op == "nest":
        return int(rng.choice([2, 10, 100]))
    if op == "deep":
        return DEEP
    pool = HOSTILE_NUMBERS + HOSTILE_OTHERS
    return pool[int(rng.integers(len(pool)))]


def _path_text(path: Path_) -> str:
    return "".join(f"[{k}]" if isinstance(k, int) else f".{k}" for k in path) or "$"


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def dump(doc: dict) -> str:
    """JSON text of a mutated document (NaN / Infinity literals allowed, as a writer
    that does not check might produce them)."""
    deep = "[" * 3000 + "]" * 3000
    return json.dumps(doc, allow_nan=True).replace(json.dumps(DEEP), deep)


def check_case(text: str, folder: Path, name: str = "detections.json",
               overrides: dict | None = None) -> Outcome:
    """Write ``text`` to ``folder/name``, load and solve it as ``vid2cad-fg solve`` does,
    serialise the result strictly; classify what happened."""
    from ..io import load_detections
    from ..io.json_io import dumps
    from ..pipeline import solve

    path = folder / name
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    try:
        detections = load_detections(path)
        result = solve(detections, {"solver": {"workers": 1}, **(overrides or {})})
        doc = json.loads(dumps(result.to_json()))
    except Vid2CadError as exc:
        return Outcome("error", str(exc)[:200])
    except Exception as exc:  # noqa: BLE001 -- any other exception breaks the property
        return Outcome("traceback", f"{type(exc).__name__}: {str(exc)[:200]}")
    bad = [o["id"] for o in doc["objects"] if not _finite_object(o)]
    if bad:
        return Outcome("non-finite", f"objects {bad}")
    return Outcome("ok", f"{len(doc['objects'])} objects")


def _finite_object(obj: dict) -> bool:
    values = [*obj["t"], *obj["q"], *obj["s"]]
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)
