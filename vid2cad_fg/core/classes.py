"""The class and CAD vocabulary shared by the formats, the exporters and the evaluators.

Scan2CAD's nine benchmark classes and their ShapeNet synsets, the ``(catid, id_cad)`` key of a
CAD, ROCA's taxonomy, the score order in which predictions are read, the typical size of each
class and the length of the shipped shape codes. It lives in ``core`` (the ground floor) so that
io, eval, the baselines and the simulator all take it from below, none from another.
"""

from __future__ import annotations

from .types import ObjectPose, Scene

BENCHMARK_CLASSES = (
    "bathtub", "bookshelf", "cabinet", "chair", "display", "sofa", "table", "trashbin", "other",
)
SYNSET_TO_CLASS = {
    "02747177": "trashbin",
    "02808440": "bathtub",
    "02871439": "bookshelf",
    "02933112": "cabinet",
    "03001627": "chair",
    "03211117": "display",
    "04256520": "sofa",
    "04379243": "table",
}
CLASS_TO_SYNSET = {c: s for s, c in SYNSET_TO_CLASS.items()}
_ALIASES = {
    "bin": "trashbin", "trash bin": "trashbin", "trash can": "trashbin", "trashcan": "trashbin",
    "garbage bin": "trashbin", "waste bin": "trashbin", "wastebasket": "trashbin",
    "ashcan": "trashbin", "bath": "bathtub", "bath tub": "bathtub", "tub": "bathtub",
    "bookcase": "bookshelf", "book shelf": "bookshelf", "shelf": "bookshelf",
    "monitor": "display", "tv": "display", "television": "display", "screen": "display",
    "couch": "sofa", "desk": "table",
}
ROCA_TAXONOMY = {                      # roca/data/constants.py:34-44, names as ours
    "02747177": "trashbin", "02808440": "bathtub", "02818832": "bed", "02871439": "bookshelf",
    "02933112": "cabinet", "03001627": "chair", "03211117": "display", "04256520": "sofa",
    "04379243": "table",
}
_NAME_TO_ROCA_SYNSET = {c: s for s, c in ROCA_TAXONOMY.items()}

CODE_DIM = 8
"""Length of the shape codes of the procedural library and of the default detector
(``cad_models[].code``, ``detections[].shape_code``; other networks may use any length)."""

CLASS_SIZES: dict[str, tuple[tuple[float, float, float], float]] = {
    "bathtub": ((1.60, 0.64, 0.88), 0.13),
    "bookshelf": ((0.84, 1.65, 0.34), 0.28),
    "cabinet": ((1.08, 1.16, 0.53), 0.28),
    "chair": ((0.52, 0.86, 0.52), 0.21),
    "display": ((0.68, 0.52, 0.28), 0.35),
    "sofa": ((2.03, 0.85, 1.15), 0.20),
    "table": ((1.20, 0.68, 0.81), 0.24),
    "trashbin": ((0.33, 0.50, 0.31), 0.15),
    "bed": ((1.42, 0.93, 2.10), 0.18),
    "lamp": ((0.76, 1.57, 0.41), 0.27),
    "plant": ((0.47, 1.10, 0.47), 0.25),
    "nightstand": ((0.49, 0.58, 0.42), 0.12),
}
"""class -> (mean metric extents (x, y, z) in the CAD frame, relative std of an extent).

The mean is that of the procedural library's variants (``vid2cad_fg.kit.synth.cads``) at
their nominal size; the relative std combines the spread between variants with the
per-object size jitter of ``kit.synth.cads.SIZE_JITTER``. Used for the class-average
baselines (the paper's b2) and by the simulator for sizing models without a class variant.
"""


def benchmark_class(name: str | int) -> str:
    """Benchmark class of a synset id, a ``"synset/id"`` CAD id or a class name.

    Synsets with a dropped leading zero (``2747177``, as ROCA writes them) are accepted.
    Anything unknown is ``"other"``.
    """
    text = str(name).strip().lower()
    head = text.split("/", 1)[0]
    if head.isdigit():
        return SYNSET_TO_CLASS.get(head.zfill(8), "other")
    text = " ".join(text.replace("_", " ").replace("-", " ").split())
    if text in BENCHMARK_CLASSES:
        return text
    return _ALIASES.get(text, "other")


def cad_key(obj: ObjectPose) -> tuple[str, str] | None:
    """``(catid, id_cad)`` of an object's ``cad_id``; None without one.

    A ShapeNet id ``"03001627/abc"`` gives ``("03001627", "abc")`` (synset zero-padded to 8, as
    Scan2CAD writes it). Any other id (``"synth/sofa"``) is keyed under the synset of the
    object's class, or the class name where it has none, so that synsets stay classes.
    """
    if not obj.cad_id:
        return None
    head, _, tail = obj.cad_id.partition("/")
    if head.isdigit() and tail:
        return head.zfill(8), tail
    cls = benchmark_class(obj.cls)
    return CLASS_TO_SYNSET.get(cls, obj.cls.strip().lower()), obj.cad_id


def roca_synset(obj: ObjectPose) -> str | None:
    """The ROCA class (a synset of :data:`ROCA_TAXONOMY`) of an object, or None outside it."""
    key = cad_key(obj)
    if key is not None and key[0] in ROCA_TAXONOMY:
        return key[0]
    name = obj.cls.strip().lower()
    return _NAME_TO_ROCA_SYNSET.get(name if name == "bed" else benchmark_class(name))


def score_order(scene: Scene) -> list[int]:
    """Object indices in descending score (None = 0), ties in file order."""
    return sorted(range(len(scene.objects)), key=lambda j: -(scene.objects[j].score or 0.0))


__all__ = ["BENCHMARK_CLASSES", "CLASS_SIZES", "CLASS_TO_SYNSET", "CODE_DIM", "ROCA_TAXONOMY",
           "SYNSET_TO_CLASS", "benchmark_class", "cad_key", "roca_synset", "score_order"]
