"""A frame's detections validated at once, for the common case (the online mapper's per-frame
cost): every detection a plain object of known keys whose numbers are JSON floats.

:func:`plain_detections` checks the rules of :mod:`.detections` (docs/formats.md) on
arrays of the whole frame and returns the same :class:`~vid2cad_fg.core.types.Detection`
objects, bit for bit (their arrays are rows of the frame's arrays), or None for anything
else -- an unusual value (integers where floats are usual, a rotation matrix, a mask), or
any broken rule. The caller then runs the
detection-by-detection parser, which raises the InputError it always raised: this module
never decides an error.
"""

from __future__ import annotations

from itertools import chain

import numpy as np

from ..core.types import Camera, Detection
from . import json_io

NAMES = ("class", "score", "box", "center", "rotation", "scale", "shape_code", "cad_id",
         "track_id")
"""The detection keys read (``mask`` is only checked, by the parser)."""
INT64 = (-(2 ** 63), 2 ** 63 - 1)
"""The track ids the parser accepts (:meth:`Checker.integer`'s default range)."""
FIRST = np.array([10, 6, 7, 6, 5, 11, 7, 11, 5])
SECOND = np.array([15, 3, 2, 3, 15, 1, 2, 1, 10])
SIGNS = np.array([1.0, -1.0, 1.0, 1.0, 1.0, -1.0, -1.0, 1.0, 1.0])
"""quat_to_matrix's nine entries, row-major, from the products ``q_i q_j`` (index ``4 i + j``,
``q = (w, x, y, z)``): ``2 (FIRST + SIGNS * SECOND)``, the diagonal ``1 -`` that."""


def plain_detections(items: list, camera: Camera, boxes: str, keys: frozenset[str],
                     limits: dict) -> list[Detection] | None:
    """The detections of ``items`` (the frame's ``detections`` list), or None where the
    general parser must look. ``keys``: the known detection keys; ``limits``: the parser's
    constants (``BOX_REACH``, ``MIN_BOX_PX``, ``MODAL_SLACK_PX``, ``SCALE_RANGE``)."""
    cols = _columns(items, keys)
    if cols is None:
        return None
    box = _floats(cols["box"], 4)
    if box is None or not _boxes_ok(box, camera, boxes, limits):
        return None
    centre = (box[:, :2] + box[:, 2:]) / 2.0
    given = [j for j, c in enumerate(cols["center"]) if c is not None]
    if given:
        c = _floats([cols["center"][j] for j in given], 2)
        if c is None or not _near_image(c, camera, limits["BOX_REACH"]).all():
            return None
        centre[given] = c
    extra = _optionals(cols, limits)
    if extra is None:
        return None
    # Detection's fields in order; box and centre rows are (4,), (2,) views
    return list(map(Detection, cols["class"], cols["score"], box, centre, *extra))


def _columns(items: list, keys: frozenset[str]) -> dict[str, list] | None:
    """Each key's values over the detections (None where absent); None unless every item is
    an object of known keys with a non-empty class string, a float score in [0, 1], no
    mask, and optional values of the usual JSON types."""
    if not all(type(d) is dict and keys.issuperset(d) and d.get("mask") is None
               for d in items):
        return None
    cols = dict(zip(NAMES, map(list, zip(*[tuple(map(d.get, NAMES)) for d in items]))))
    if not cols:
        return None
    ok = all(type(c) is str and c for c in cols["class"])
    ok = ok and all(type(s) is float and 0.0 <= s <= 1.0 for s in cols["score"])
    ok = ok and all(v is None or type(v) is list for k in ("center", "rotation", "scale",
                                                         "shape_code") for v in cols[k])
    ok = ok and all(v is None or (type(v) is str and v) for v in cols["cad_id"])
    ok = ok and all(v is None or (type(v) is str and v)
                    or (type(v) is int and INT64[0] <= v <= INT64[1]) for v in cols["track_id"])
    return cols if ok and all(type(b) is list for b in cols["box"]) else None


def _floats(rows: list[list], n: int, bound: float = 1e6) -> np.ndarray | None:
    """(N, n) of N lists of ``n`` JSON floats, each finite and at most ``bound`` in size (what
    :meth:`Checker.vector` accepts), else None."""
    flat = list(chain.from_iterable(rows))
    if len(flat) != n * len(rows) or set(map(len, rows)) != {n} or set(map(type, flat)) != {
            float}:
        return None
    a = np.array(flat, dtype=float).reshape(len(rows), n)
    return a if (np.isfinite(a) & (np.abs(a) <= bound)).all() else None


def _boxes_ok(box: np.ndarray, camera: Camera, boxes: str, limits: dict) -> bool:
    """Every (N, 4) box ordered, at least ``MIN_BOX_PX`` wide and high, near the image and,
    for modal boxes, inside it."""
    # a width of at least MIN_BOX_PX (> 0) also orders the corners: a float difference has
    # the sign of the difference
    if not (box[:, 2:] - box[:, :2] >= limits["MIN_BOX_PX"]).all():
        return False
    size = np.array([camera.width, camera.height] * 2, dtype=float)
    reach = limits["BOX_REACH"]
    if not ((box >= -reach * size) & (box <= (1 + reach) * size)).all():    # _near_image
        return False
    if boxes == "modal":
        s = limits["MODAL_SLACK_PX"]
        lo, hi = -s, np.array([camera.width + s, camera.height + s])
        return bool((box[:, :2] >= lo).all() and (box[:, 2:] <= hi).all())
    return True


def _near_image(points: np.ndarray, camera: Camera, reach: float) -> np.ndarray:
    """(N,) whether each (N, 2) pixel point lies within ``reach`` image sides of the image."""
    size = np.array([camera.width, camera.height], dtype=float)
    return ((points >= -reach * size) & (points <= (1 + reach) * size)).all(axis=1)


def _optionals(cols: dict[str, list], limits: dict) -> list[list] | None:
    """The columns of the optional fields (rotation, scale, shape_code, cad_id, track_id),
    each a list over the detections (None where absent), or None where one is not plainly
    valid."""
    out = []
    for key, fn in (("rotation", _rotations), ("scale", _scales), ("shape_code", _codes)):
        column = list(cols[key])
        given = [j for j, v in enumerate(column) if v is not None]
        if given:
            values = fn([column[j] for j in given], limits)
            if values is None:
                return None
            for j, v in zip(given, values):
                column[j] = v
        out.append(column)
    return out + [cols["cad_id"], cols["track_id"]]


def _rotations(rows: list[list], limits: dict) -> list[np.ndarray] | None:
    """(3, 3) matrices of unit quaternions (norm within the parser's tolerance), as
    :meth:`Checker.rotation` then :func:`~vid2cad_fg.core.geometry.quat_to_matrix` make
    them; None for any other rotation (a matrix goes to the parser)."""
    q = _floats(rows, 4, np.inf)
    if q is None:
        return None
    norm = _norm4(q)
    if (np.abs(norm - 1.0) > json_io.QUAT_NORM_TOL).any():
        return None
    q = q / norm[:, None]                          # Checker.rotation
    q = q / _norm4(q)[:, None]                     # quat_to_matrix normalises again
    p = (q[:, :, None] * q[:, None, :]).reshape(-1, 16)     # every product q_i q_j
    # quat_to_matrix's entries, row-major: 1 - 2 (yy + zz), 2 (xy - wz), 2 (xz + wy), ...
    # (w, x, y, z = q0..q3; a - b is a + (-b) exactly)
    R = 2 * (p.take(FIRST, axis=1) + p.take(SECOND, axis=1) * SIGNS)
    R[:, ::4] = 1 - R[:, ::4]                                # the diagonal
    return list(R.reshape(-1, 3, 3))


def _norm4(q: np.ndarray) -> np.ndarray:
    """(N,) norms of (N, 4) rows, summed as numpy's 1-D ``norm`` sums them (in order: a
    running sum's last term)."""
    return np.sqrt(np.add.accumulate(q * q, axis=1)[:, -1])


def _scales(rows: list[list], limits: dict) -> list[np.ndarray] | None:
    """(3,) positive scales within ``SCALE_RANGE``."""
    s = _floats(rows, 3)
    lo, hi = limits["SCALE_RANGE"]
    if s is None or not (lo > 0 and ((s >= lo) & (s <= hi)).all()):     # so s > 0
        return None
    return list(s)


def _codes(rows: list[list], limits: dict) -> list[np.ndarray] | None:
    """(D,) shape codes of 1 to 4096 finite floats each."""
    if not all(0 < len(r) <= 4096 for r in rows):
        return None
    if len({len(r) for r in rows}) == 1:                      # one length: one array
        a = _floats(rows, len(rows[0]))
        return None if a is None else list(a)
    if set(map(type, chain.from_iterable(rows))) != {float}:
        return None
    out = [np.asarray(r, dtype=float) for r in rows]
    flat = np.concatenate(out)
    return out if (np.isfinite(flat) & (np.abs(flat) <= 1e6)).all() else None
