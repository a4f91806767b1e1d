"""Procedural rooms: a rectangular z-up room with furniture at realistic metric sizes.

Objects stand upright on the floor (CAD +y -> world +z), their footprints (the oriented
rectangles of their boxes on the floor) pairwise disjoint, found by rejection sampling. Beds,
bookshelves, cabinets, bathtubs ... mostly stand with their back to a wall, chairs gather
around tables, displays stand on tables, cabinets and nightstands. The room grows until
every object fits.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...core.errors import Vid2CadError
from .cads import FRONT, SIZE_JITTER, class_size
from .models import ModelLibrary, SynthModel
from .variants import VARIANTS, RoomVariant  # noqa: F401  (VARIANTS: re-exported)

STANDARD = RoomVariant()
"""The standard room (no assumption broken)."""

Y_UP_TO_Z_UP = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])   # CAD +y -> world +z

ROOM_KINDS: dict[str, tuple[float, dict[str, float]]] = {
    "office": (0.25, {"chair": 4, "table": 3, "display": 2, "cabinet": 1.5, "bookshelf": 1.5,
                      "trashbin": 1.5, "plant": 0.6, "sofa": 0.4, "lamp": 0.3}),
    "living_room": (0.25, {"sofa": 3, "table": 2.5, "chair": 2, "display": 1.2, "plant": 1.2,
                           "lamp": 1, "bookshelf": 1, "cabinet": 1.2, "trashbin": 0.5}),
    "bedroom": (0.2, {"bed": 3, "nightstand": 2.5, "cabinet": 2, "chair": 1.5, "lamp": 1,
                      "plant": 0.6, "trashbin": 0.8, "display": 0.8, "table": 0.8,
                      "bookshelf": 0.8, "sofa": 0.3}),
    "dining_room": (0.15, {"table": 2, "chair": 5, "cabinet": 1.5, "trashbin": 1, "plant": 0.8,
                           "display": 0.4, "lamp": 0.4}),
    "bathroom": (0.15, {"bathtub": 3, "cabinet": 2.5, "trashbin": 2, "plant": 0.6, "chair": 0.4,
                        "nightstand": 0.3}),
}
"""room kind -> (probability, class weights)."""
ANCHOR = {"bedroom": "bed", "bathroom": "bathtub", "living_room": "sofa", "dining_room": "table"}
"""The class a room of that kind always gets first."""
CAPS = {"bathtub": 1, "bed": 2, "sofa": 3}
OTHER_WEIGHT = 0.5
"""Class weight of a class (from a CAD index) that no room kind lists."""
WALL_PROB = {"bathtub": 0.95, "bookshelf": 0.95, "cabinet": 0.85, "bed": 0.95, "sofa": 0.7,
             "nightstand": 0.9, "display": 0.9, "table": 0.25, "chair": 0.05, "trashbin": 0.5,
             "lamp": 0.5, "plant": 0.5, "dishwasher": 0.95, "microwave": 0.9}
ALIGNED = {"table", "sofa", "bed", "cabinet", "bathtub", "bookshelf", "nightstand", "display"}
"""Classes that stand free but parallel to the walls (others take any yaw)."""
SUPPORTS = {"table", "cabinet", "nightstand"}
ON_TOP = {"display", "microwave"}
STACKABLE = {"display", "trashbin"}
"""Classes that a :class:`RoomVariant` with ``on_top`` puts on furniture at any yaw."""
CHAIR_AT_TABLE = 0.6
CLEARANCE = 0.03      # metres between footprints
TRIES = 80            # placements per object before the room grows
RESTARTS = 12         # room growths before the last, lenient attempt
GROWTH = 1.12         # room side factor per restart




@dataclass(frozen=True)
class Room:
    """A rectangular room: floor ``origin[2]``, walls at ``origin[:2]`` and
    ``origin[:2] + size[:2]``, ceiling at ``origin[2] + size[2]``.

    Attributes:
        origin: (3,) the low corner; size: (3,) width (x), depth (y), height (z), metres.
        kind: the room kind (``office``, ``bedroom``, ..., ``scan2cad``).
    """

    origin: np.ndarray
    size: np.ndarray
    kind: str = "room"

    @property
    def floor(self) -> float:
        """World z of the floor."""
        return float(self.origin[2])

    @property
    def centre(self) -> np.ndarray:
        """(2,) xy centre of the floor."""
        return self.origin[:2] + self.size[:2] / 2

    def contains(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(N,) bool: which (N, 2) points lie at least ``margin`` inside the walls."""
        xy = np.atleast_2d(xy)
        lo, hi = self.origin[:2] + margin, self.origin[:2] + self.size[:2] - margin
        return np.all((xy >= lo) & (xy <= hi), axis=1)

    def to_json(self) -> dict:
        """JSON form (metres)."""
        return {"kind": self.kind, "origin": self.origin.tolist(), "size": self.size.tolist()}


@dataclass(frozen=True)
class Footprint:
    """Oriented rectangle on the floor: (2,) centre, (2,) half sizes along (cos, sin) of
    ``yaw`` and its normal."""

    centre: np.ndarray
    half: np.ndarray
    yaw: float

    @property
    def axes(self) -> np.ndarray:
        """(2, 2) rows: the two unit axes."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        return np.array([[c, s], [-s, c]])

    def corners(self) -> np.ndarray:
        """(4, 2) corners."""
        signs = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]], dtype=float)
        return self.centre + (signs * self.half) @ self.axes

    def contains(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(N,) bool: which (N, 2) points lie inside the rectangle grown by ``margin``."""
        local = (np.atleast_2d(xy) - self.centre) @ self.axes.T
        return np.all(np.abs(local) <= self.half + margin, axis=1)


def overlaps(a: Footprint, b: Footprint, clearance: float = 0.0) -> bool:
    """Separating-axis test of two footprints grown by ``clearance`` / 2 each."""
    ca, cb = a.corners(), b.corners()
    for axis in np.vstack([a.axes, b.axes]):
        pa, pb = ca @ axis, cb @ axis
        if pa.max() + clearance <= pb.min() or pb.max() + clearance <= pa.min():
            return False
    return True


@dataclass
class SynthObject:
    """Ground truth of one object: a CAD vertex ``v`` goes to ``x = t + R diag(s) v``.

    Attributes:
        verts: (M, 3) the solver's vertex set; box_centre: (3,) its box centre (CAD frame).
        support: index of the object this one stands on, or None (the floor).
        wall: whether it stands with its back to a wall.
    """

    cad_id: str
    cls: str
    symmetry: str
    R: np.ndarray
    t: np.ndarray
    s: np.ndarray
    verts: np.ndarray
    box_centre: np.ndarray
    model: SynthModel | None = field(default=None, repr=False)
    support: int | None = None
    wall: bool = False

    def world_vertices(self) -> np.ndarray:
        """(M, 3) vertex set in the world."""
        return self.t + self.verts @ (self.R * self.s).T

    def centre_world(self) -> np.ndarray:
        """(3,) world position of the box centre ``t + R diag(s) c``."""
        return self.t + self.R @ (self.s * self.box_centre)

    def half_extent(self) -> np.ndarray:
        """(3,) metric half sizes of the box (CAD axes)."""
        return self.s * self.model.extent / 2 if self.model is not None else self.s * 0.5

    def footprint(self) -> Footprint:
        """The box's rectangle on the floor."""
        h = self.half_extent()
        u = self.R[:, 0]
        return Footprint(self.centre_world()[:2], np.array([h[0], h[2]]),
                         float(np.arctan2(u[1], u[0])))

    def top(self) -> float:
        """World z of the top of the box."""
        return float(self.centre_world()[2] + self.half_extent()[1])

    def bottom(self) -> float:
        """World z of the bottom of the box."""
        return float(self.centre_world()[2] - self.half_extent()[1])

    def front(self) -> np.ndarray:
        """(2,) unit direction its front faces, on the floor."""
        f = (self.R @ FRONT)[:2]
        return f / np.linalg.norm(f)


def upright(yaw: float) -> np.ndarray:
    """(3, 3) rotation of an upright object turned by ``yaw`` about world +z."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]) @ Y_UP_TO_Z_UP


def front_yaw(direction: np.ndarray) -> float:
    """Yaw that makes an upright object's front face the (2,) floor ``direction``."""
    return float(np.arctan2(-direction[0], direction[1]))


def sample_scale(rng: np.random.Generator, model: SynthModel) -> np.ndarray:
    """(3,) per-axis scale ``s`` for a realistic metric size of ``model``.

    Procedural models jitter their nominal size; real models (no nominal size) keep their
    aspect and get the class's mean diagonal. rot4 / inf models keep ``s_x = s_z`` so the
    symmetry stays exact.
    """
    mean, rel = class_size(model.cls)
    jitter = SIZE_JITTER.get(model.cls, rel)
    if model.nominal is not None:
        metric = model.nominal * np.exp(rng.normal(0, jitter) + rng.normal(0, 0.04, 3))
        s = metric / model.extent
    else:
        diag = np.linalg.norm(mean) * np.exp(rng.normal(0, rel))
        s = diag / np.linalg.norm(model.extent) * np.exp(rng.normal(0, 0.04, 3))
    if model.symmetry in ("rot4", "inf"):
        s[[0, 2]] = s[[0, 2]].mean()
    return s


def make_object(model: SynthModel, s: np.ndarray, yaw: float, centre_xy: np.ndarray,
                z_bottom: float) -> SynthObject:
    """An upright object whose box centre is above ``centre_xy`` and bottom at ``z_bottom``."""
    R = upright(yaw)
    c, box = model.cad.box_center, model.cad
    cw = np.array([centre_xy[0], centre_xy[1], z_bottom + s[1] * (c[1] - box.box_min[1])])
    t = cw - R @ (s * c)
    return SynthObject(model.id, model.cls, model.symmetry, R, t, s, box.vertices,
                       box.box_center, model)


def choose_models(rng: np.random.Generator, library: ModelLibrary, n: int,
                  cad_ids: list[str] | None, kind: str) -> list[str]:
    """Model ids of ``n`` objects: ``cad_ids`` in turn, else classes drawn by room kind."""
    if cad_ids:
        return [cad_ids[i % len(cad_ids)] for i in range(n)]
    weights = ROOM_KINDS[kind][1]
    listed = {c for _, w in ROOM_KINDS.values() for c in w}
    classes = library.classes
    counts: dict[str, int] = {}
    out = []
    for i in range(n):
        if i == 0 and ANCHOR.get(kind) in classes and n > 1:
            cls = ANCHOR[kind]
        else:
            w = np.array([0.0 if counts.get(c, 0) >= CAPS.get(c, n) else
                          weights.get(c, 0.0 if c in listed else OTHER_WEIGHT)
                          for c in classes])
            cls = classes[int(rng.choice(len(classes), p=w / w.sum()))] if w.sum() else \
                classes[int(rng.integers(len(classes)))]
        counts[cls] = counts.get(cls, 0) + 1
        ids = library.by_class(cls)
        out.append(ids[int(rng.integers(len(ids)))])
    return out


def room_for(rng: np.random.Generator, objects_area: float, kind: str) -> Room:
    """A room with floor area about 2.8 x the objects' footprints + 5 m^2 (3-8 m sides when
    that fits)."""
    area = max(9.0, 2.8 * objects_area + 5.0)
    aspect = rng.uniform(1.0, 1.5)
    w = np.sqrt(area * aspect)
    d = area / w
    w, d = max(w, 3.0), max(d, 3.0)
    if max(w, d) > 8.0 and w * d <= 64.0:
        w, d = min(w, 8.0), area / min(w, 8.0)
    if rng.random() < 0.5:
        w, d = d, w
    return Room(np.zeros(3), np.array([w, d, rng.uniform(2.5, 3.0)]), kind)


def place_objects(rng: np.random.Generator, library: ModelLibrary, n: int,
                  cad_ids: list[str] | None = None,
                  variant: RoomVariant = STANDARD) -> tuple[Room, list[SynthObject]]:
    """A procedural room with ``n`` objects placed without interpenetration (``variant``:
    how far it breaks the scene priors' assumptions).

    Returns the room and the objects in placement-independent order (the order of the
    drawn models; supports may come after what they carry).
    """
    names = list(ROOM_KINDS)
    kind = names[int(rng.choice(len(names), p=[ROOM_KINDS[k][0] for k in names]))]
    ids = choose_models(rng, library, n, cad_ids, kind)
    models = [library.get(k) for k in ids]
    scales = [sample_scale(rng, m) for m in models]
    area = sum(float(np.prod((s * m.extent)[[0, 2]])) for m, s in zip(models, scales))
    room = room_for(rng, area, kind)
    for attempt in range(RESTARTS + 1):
        # the last attempt lets an object drawn onto furniture stand on the floor when no
        # support has room for it at its yaw (the earlier ones keep every seed's room as it was)
        objects = _place_all(rng, room, models, scales, variant, attempt == RESTARTS)
        if objects is not None:
            return room, objects
        room = Room(room.origin, room.size * [GROWTH, GROWTH, 1.0], kind)
    raise Vid2CadError(f"could not place {n} objects without overlap")


def _order(models: list[SynthModel], scales: list[np.ndarray],
           variant: RoomVariant = STANDARD) -> list[int]:
    """Placement order: big floor objects first, chairs after tables, on-top objects last."""
    on_top = ON_TOP | (STACKABLE if variant.on_top > 0 else set())

    def key(i: int) -> tuple:
        m = models[i]
        rank = 2 if m.cls in on_top else 1 if m.cls == "chair" else 0
        return rank, -float(np.prod((scales[i] * m.extent)[[0, 2]]))
    return sorted(range(len(models)), key=key)


def _place_all(rng, room, models, scales, variant,
               fallback: bool = False) -> list[SynthObject] | None:
    placed: dict[int, SynthObject] = {}
    for i in _order(models, scales, variant):
        obj = _place_one(rng, room, models[i], scales[i], placed, variant, fallback)
        if obj is None:
            return None
        placed[i] = obj
    return [placed[i] for i in range(len(models))]


def _place_one(rng, room, model, s, placed: dict[int, SynthObject],
               variant: RoomVariant = STANDARD, fallback: bool = False) -> SynthObject | None:
    """One object placed in up to TRIES draws (``fallback``: an object drawn onto furniture
    at any yaw takes the ordinary placement for the second half of them); None if none fits."""
    stack, free = _breaks(rng, model, s, placed, variant)
    for k in range(TRIES):
        if fallback and k == TRIES // 2:
            stack = False
        if stack:
            obj = _on_support(rng, model, s, placed, any_yaw=True)
            if obj is not None and _fits(obj, room, placed):
                return obj
            continue
        if free:
            obj = _free_standing(rng, room, model, s, float(rng.uniform(-np.pi, np.pi)))
            if obj is not None and _fits(obj, room, placed):
                return obj
            continue
        if model.cls in ON_TOP and rng.random() < 0.85:
            obj = _on_support(rng, model, s, placed)
            if obj is not None and _fits(obj, room, placed):
                return obj
            continue
        obj = _candidate(rng, room, model, s, placed)
        if obj is not None and _fits(obj, room, placed):
            return obj
    return None


def _breaks(rng, model, s, placed, variant: RoomVariant) -> tuple[bool, bool]:
    """Whether this object goes on top of furniture at any yaw, and whether it stands free at
    any yaw (no draw for a variant share of 0)."""
    stack = (model.cls in STACKABLE and variant.on_top > 0 and _supports(model, s, placed)
             and rng.random() < variant.on_top)
    free = (not stack and model.cls in ALIGNED - ON_TOP and variant.free_yaw > 0
            and rng.random() < variant.free_yaw)
    return stack, free


def _candidate(rng, room, model, s, placed) -> SynthObject | None:
    tables = [o for o in placed.values() if o.cls == "table" and o.support is None]
    if model.cls == "chair" and tables and rng.random() < CHAIR_AT_TABLE:
        return _at_table(rng, model, s, tables[int(rng.integers(len(tables)))], room)
    if rng.random() < WALL_PROB.get(model.cls, 0.4):
        return _at_wall(rng, room, model, s)
    if model.cls in ALIGNED:
        yaw = rng.integers(4) * np.pi / 2 + rng.normal(0, np.deg2rad(4))
    else:
        yaw = rng.uniform(-np.pi, np.pi)
    return _free_standing(rng, room, model, s, yaw)


def _free_standing(rng, room, model, s, yaw: float) -> SynthObject | None:
    """On the floor anywhere inside the walls, turned by ``yaw``."""
    half = s * model.extent / 2
    r = np.hypot(half[0], half[2])
    lo, hi = room.origin[:2] + r, room.origin[:2] + room.size[:2] - r
    if np.any(lo >= hi):
        return None
    return make_object(model, s, yaw, rng.uniform(lo, hi), room.floor)


def _at_wall(rng, room, model, s) -> SynthObject | None:
    """Back to a random wall, front into the room."""
    k = int(rng.integers(4))
    lo, hi = room.origin[:2], room.origin[:2] + room.size[:2]
    base = np.array([lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]])[k]
    along = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])[k]
    normal = np.array([-along[1], along[0]])          # into the room
    length = float(room.size[k % 2])
    half = s * model.extent / 2
    if length <= 2 * half[0]:
        return None
    pos = (base + along * rng.uniform(half[0], length - half[0])
           + normal * (half[2] + rng.uniform(0.01, 0.06)))
    obj = make_object(model, s, front_yaw(normal) + rng.normal(0, np.deg2rad(1.0)), pos,
                      room.floor)
    obj.wall = True
    return obj


def _at_table(rng, model, s, table: SynthObject, room) -> SynthObject:
    """Beside one side of a table, facing it."""
    fp = table.footprint()
    side = int(rng.integers(4))
    axis = fp.axes[side % 2] * (1 if side < 2 else -1)
    other = fp.axes[1 - side % 2]
    half = s * model.extent / 2
    reach = fp.half[side % 2] + half[2] + rng.uniform(0.02, 0.12)
    slide = rng.uniform(-0.8, 0.8) * max(fp.half[1 - side % 2] - half[0], 0.0)
    pos = fp.centre + axis * reach + other * slide
    yaw = front_yaw(-axis) + rng.normal(0, np.deg2rad(12))
    return make_object(model, s, yaw, pos, room.floor)


def _supports(model, s, placed) -> list[tuple[int, SynthObject]]:
    """The placed tables / cabinets / nightstands with room on top for the object."""
    half = (s * model.extent / 2)[[0, 2]]
    return [(i, o) for i, o in placed.items() if o.cls in SUPPORTS and o.support is None
            and o.top() < 1.3 and np.all(o.footprint().half > half.max() + 0.02)]


def _on_support(rng, model, s, placed, any_yaw: bool = False) -> SynthObject | None:
    """On top of a table / cabinet / nightstand that has room for it (``any_yaw``: turned
    freely, else parallel to its support's sides)."""
    half = (s * model.extent / 2)[[0, 2]]
    options = _supports(model, s, placed)
    if not options:
        return None
    index, sup = options[int(rng.integers(len(options)))]
    fp = sup.footprint()
    turn = 0 if sup.wall else int(rng.integers(4))
    free = fp.half - (half[::-1] if turn % 2 else half) - 0.01
    local = rng.uniform(-free, free)
    if sup.wall:
        local[1] = -abs(local[1])          # towards the wall, the screen facing the room
    yaw = fp.yaw + turn * np.pi / 2 + rng.normal(0, np.deg2rad(6))
    if any_yaw:                            # _fits rejects a corner over the edge
        yaw = rng.uniform(-np.pi, np.pi)
    obj = make_object(model, s, yaw, fp.centre + local @ fp.axes, sup.top())
    obj.support = index
    return obj


def _fits(obj: SynthObject, room: Room, placed: dict[int, SynthObject]) -> bool:
    """Inside the walls and clear of every footprint at the same level."""
    fp = obj.footprint()
    if not np.all(room.contains(fp.corners(), 0.0)):
        return False
    for other in placed.values():
        if obj.support is not None:
            if other.support == obj.support and overlaps(fp, other.footprint(), CLEARANCE):
                return False
            continue
        if other.support is None and overlaps(fp, other.footprint(), CLEARANCE):
            return False
    if obj.support is not None:
        return _inside(fp, placed[obj.support].footprint())
    return True


def _inside(inner: Footprint, outer: Footprint) -> bool:
    return bool(np.all(outer.contains(inner.corners(), 1e-6)))
