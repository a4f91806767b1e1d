"""Reading JSON input and writing JSON output atomically.

Output is strict JSON (no NaN / Infinity literals); floats are written with ``repr`` precision,
so every float64 reads back bit-identical. numpy arrays and scalars are converted on the way out.
"""

from __future__ import annotations

import json
import logging
import math
import numbers
import os
import re
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import NoReturn

import numpy as np

from ..core.errors import InputError, OutputError
from ..core.geometry import is_rotation, normalize_symmetry

QUAT_NORM_TOL = 2e-2
"""A quaternion is accepted when its norm is within this of 1 (then renormalised).

Not 1e-3: the examples of docs/formats.md itself write quaternions rounded to two decimals
(``[0.98, 0, 0.17, 0]`` has norm 0.9946, ``[0.99, 0.01, 0.03, -0.01]`` 0.9906), and the
contract requires every such file to be accepted. Two-decimal rounding moves the norm by at
most 0.01; 0.02 still rejects vectors that are no rotation (zero, ``[1, 1, 0, 0]``, ...).
"""
ROTATION_TOL = 1e-4
"""A matrix is a rotation when ``R R^T = I`` and ``det R = 1`` within this."""
MAX_DEPTH = 64
"""Deepest nesting of arrays and objects :func:`read_json` accepts (ours need 6; the JSON
decoder recurses, so 2,000 levels, even under an ignored key, would end in RecursionError)."""
MAX_INT_DIGITS = 18
"""Integers written with more digits are read as floats (so 10**400 reads as inf and fails the
range checks with its JSON path, instead of failing ``float()`` or Python's 4,300-digit limit)."""
INT64_MAX = 2**63 - 1

__all__ = ["read_json", "to_jsonable", "to_jsonable_tree", "write_json_atomic"]


def read_json(path: str | Path) -> object:
    """Parse the JSON document at ``path``.

    Raises:
        InputError: the file cannot be read or is not JSON (path ``$``).
    """
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, "$", "a JSON document", f"unreadable file ({exc})") from exc
    return loads(text, path)


def loads(text: str, file: str | Path = "<input>") -> object:
    """Parse JSON ``text``: nesting at most :data:`MAX_DEPTH` deep, long integers as floats.

    Raises:
        InputError: not JSON, or nested too deep (path ``$``).
    """
    depth = nesting_depth(text)
    if depth > MAX_DEPTH:
        raise InputError(file, "$", f"a JSON document nested at most {MAX_DEPTH} levels deep",
                         f"{depth} levels")
    try:
        return json.loads(text, parse_int=_parse_int)
    except json.JSONDecodeError as exc:
        raise InputError(file, "$", "a JSON document", f"{exc.msg} at line {exc.lineno} "
                         f"column {exc.colno}") from exc
    except RecursionError:       # unreachable below MAX_DEPTH; kept as the last guard
        raise InputError(file, "$", "a JSON document nested less deeply") from None


_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"', re.DOTALL)


def nesting_depth(text: str) -> int:
    """Deepest nesting of ``[`` / ``{`` in JSON ``text`` outside strings (0 for a scalar;
    malformed text gives some number, and the parser then reports the error)."""
    code = _STRING.sub("", text).encode("utf-8", "replace")
    chars = np.frombuffer(code, dtype=np.uint8)
    step = (np.isin(chars, (ord("["), ord("{"))).astype(np.int64)
            - np.isin(chars, (ord("]"), ord("}"))))
    return int(np.cumsum(step).max(initial=0))


def _parse_int(digits: str) -> int | float:
    """A JSON integer: an int up to :data:`MAX_INT_DIGITS` digits, else a float (maybe inf)."""
    if len(digits.lstrip("-")) <= MAX_INT_DIGITS:
        return int(digits)
    return float(digits)


def to_jsonable(obj: object) -> object:
    """``json.dumps`` ``default`` hook: numpy arrays -> lists, numpy scalars -> Python scalars.

    Raises:
        TypeError: anything else that JSON cannot hold.
    """
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"object of type {type(obj).__name__} is not JSON serialisable")


def to_jsonable_tree(value: object) -> object:
    """``value`` with every numpy array / scalar inside dicts, lists and tuples converted."""
    if isinstance(value, dict):
        return {k: to_jsonable_tree(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable_tree(v) for v in value]
    if isinstance(value, (np.ndarray, np.generic)):
        return to_jsonable(value)
    return value


def dumps(obj: object, indent: int | None = 1) -> str:
    """Serialise ``obj`` to strict JSON text (numpy converted, NaN/inf rejected)."""
    return json.dumps(obj, indent=indent, default=to_jsonable, allow_nan=False,
                      ensure_ascii=False) + "\n"


def write_json_atomic(path: str | Path, obj: object, indent: int | None = 1) -> Path:
    """Write ``obj`` as JSON to ``path`` atomically; returns the path.

    The text goes to a temporary file in the same directory, which is fsynced and then
    ``os.replace``-d onto ``path``: readers see the old file or the whole new one, never a
    partial one. On any failure the temporary file is removed and ``path`` is untouched.

    Missing parent folders are created.

    Raises:
        TypeError / ValueError: ``obj`` is not JSON-serialisable (or holds NaN / inf).
        OutputError: the folder cannot be created or written.
    """
    return write_text_atomic(path, dumps(obj, indent))


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; see :func:`write_json_atomic`.

    Temporary files that an earlier, killed writer of ``path`` left behind (their process is
    gone) are removed first.
    """
    path = Path(path)
    tmp = _stage(path, text)
    _commit(tmp, path)
    return path


def write_json_group_atomic(items: list[tuple[str | Path, object]]) -> list[Path]:
    """Write several JSON files that belong together (synth's detections.json and scene.json)
    so that a kill never leaves the *last* one beside the others of another write.

    All texts are staged as fsynced temporary files first; then the last file (the group's
    marker) is removed, the others are renamed into place and the marker last. Killed at any
    moment, the folder holds the old group, or the new one, or the new ones without the
    marker: never a marker of one write beside files of another.

    Raises:
        TypeError / ValueError: an object is not JSON-serialisable.
        OutputError: a folder cannot be created or written.
    """
    paths = [Path(p) for p, _ in items]
    staged: list[Path] = []
    try:
        for path, (_, obj) in zip(paths, items):
            staged.append(_stage(path, dumps(obj)))
        _unlink(paths[-1])
        for tmp, path in zip(staged, paths):
            _commit(tmp, path)
    except BaseException:
        for tmp in staged:
            _unlink(tmp)
        raise
    return paths


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (an encoded image...); see
    :func:`write_json_atomic`."""
    path = Path(path)
    _commit(_stage(path, data), path)
    return path


@contextmanager
def atomic_output(path: str | Path, suffix: str = "") -> Iterator[Path]:
    """Atomic output through a writer that takes a file name (OpenCV's VideoWriter, rerun).

    Yields a fresh :func:`staging_path` of ``path`` for the block to write; when the block
    succeeds it is renamed onto ``path``, when it raises it is removed (``path`` untouched).
    ``suffix`` ends the temporary name, for writers that pick a format by extension
    (``".mp4"``). Missing folders are created; orphans of killed writers removed first.

    Raises:
        OutputError: the folder cannot be created, the block wrote no file, or the rename fails.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write: {exc.strerror or exc}") from None
    remove_orphans(path)
    tmp = staging_path(path, suffix)
    try:
        yield tmp
    except BaseException:
        _unlink(tmp)
        raise
    if not tmp.is_file():
        raise OutputError(f"{path}: cannot write: the writer produced no file")
    _commit(tmp, path)


def staging_path(path: str | Path, suffix: str = "") -> Path:
    """A new temporary name beside ``path``: ``.<name>.<pid>.<12 hex>.tmp<suffix>``, the name
    :func:`remove_orphans` (and batch's stale-file cleanup) recognise once its process is gone."""
    path = Path(path)
    return path.parent / f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:12]}.tmp{suffix}"


def commit_staged(tmp: str | Path, path: str | Path) -> None:
    """Rename a written :func:`staging_path` onto ``path`` (durably; ``tmp`` removed on failure).

    Raises:
        OutputError: the rename fails.
    """
    _commit(Path(tmp), Path(path))


_TMP_NAME = re.compile(r"\.(?P<name>.+)\.(?P<pid>\d+)\.[0-9a-f]{12}\.tmp(?:\.[A-Za-z0-9]+)?")


def _stage(path: Path, text: str | bytes) -> Path:
    """Write ``text`` (UTF-8) or bytes to a new fsynced temporary file beside ``path``;
    returns its path."""
    tmp = staging_path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        remove_orphans(path)
        # O_EXCL: never clobber; mode 0666 & ~umask, like a plain open(path, "w").
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write: {exc.strerror or exc}") from None
    try:
        with (os.fdopen(fd, "wb") if isinstance(text, bytes)
              else os.fdopen(fd, "w", encoding="utf-8")) as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException as exc:
        _unlink(tmp)
        if isinstance(exc, OSError):
            raise OutputError(f"{path}: cannot write: {exc.strerror or exc}") from None
        raise
    return tmp


def _commit(tmp: Path, path: Path) -> None:
    """Rename the staged ``tmp`` onto ``path`` (removing ``tmp`` on failure)."""
    try:
        os.replace(tmp, path)
    except OSError as exc:
        _unlink(tmp)
        raise OutputError(f"{path}: cannot write: {exc.strerror or exc}") from None
    _fsync_dir(path.parent)


def _unlink(path: Path) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass


def remove_orphans(path: str | Path) -> list[Path]:
    """Remove the temporary files of ``path`` (``.<name>.<pid>.<id>.tmp``, maybe with a
    suffix such as ``.mp4``) whose writing process no longer exists; returns them. Files of
    live processes are left alone."""
    path = Path(path)
    removed = []
    for tmp in path.parent.glob(f".{glob_escape(path.name)}.*.tmp*"):
        m = _TMP_NAME.fullmatch(tmp.name)
        if m and m["name"] == path.name and not _alive(int(m["pid"])):
            try:
                tmp.unlink()
                removed.append(tmp)
            except OSError:
                pass
    return removed


def glob_escape(name: str) -> str:
    """``name`` with glob metacharacters escaped."""
    return re.sub(r"([*?\[])", r"[\1]", name)


def _alive(pid: int) -> bool:
    """Whether a process ``pid`` exists (one we may not signal counts as alive)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def _fsync_dir(directory: Path) -> None:
    """Best-effort fsync of a directory so the rename itself is durable."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


# --------------------------------------------------------------------------------------------
# Validation helpers shared by the parsers (detections.py, scene.py, scan2cad.py).


class _Missing:
    """Sentinel for an absent key; its repr reads well inside an InputError message."""

    def __repr__(self) -> str:
        return "nothing (key missing)"


MISSING = _Missing()


def key_path(base: str, key: str | int) -> str:
    """JSON path of ``key`` below ``base``: ``frames[3]`` + ``box`` -> ``frames[3].box``."""
    if isinstance(key, int):
        return f"{base}[{key}]"
    return f"{base}.{key}" if base else key


def is_number(x: object) -> bool:
    """True for a real number that is not a bool (JSON ``true`` is not a number)."""
    return isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_))


def is_finite_number(x: object) -> bool:
    """True for a finite real number that is not a bool (an int too large for a float is
    not finite)."""
    if not is_number(x):
        return False
    try:
        return math.isfinite(float(x))
    except (OverflowError, ValueError):
        return False


def _as_list(value: object) -> list | None:
    """A JSON array (list / tuple / numpy array) as a list, else None."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    return list(value) if isinstance(value, (list, tuple)) else None


def _plain_matrix(value: object, rows: int, cols: int) -> np.ndarray | None:
    """:meth:`Checker.matrix` of the usual case, a list of ``rows`` lists of ``cols`` finite
    JSON floats, at once; None for anything else (the general check decides)."""
    if not (type(value) is list and len(value) == rows
            and all(type(r) is list and len(r) == cols for r in value)
            and all(type(x) is float for r in value for x in r)):
        return None
    out = np.array(value, dtype=float)
    return out if np.isfinite(out).all() else None


class Checker:
    """Typed access to a parsed JSON document that raises :class:`InputError` on bad values.

    Every method takes the value and its JSON path and returns the value converted
    (numpy float64 arrays for vectors and matrices).
    """

    def __init__(self, file: str | Path | None, logger: logging.Logger | None = None):
        self.file = str(file) if file is not None else "<input>"
        self.logger = logger or logging.getLogger(__name__)
        self._warned: set[str] = set()

    def fail(self, path: str, expected: str, got: object = None) -> NoReturn:
        """Raise the InputError for ``path``."""
        raise InputError(self.file, path, expected, got)

    def obj(self, value: object, path: str, what: str = "an object") -> dict:
        """A JSON object."""
        if not isinstance(value, dict):
            self.fail(path, what, value)
        return value

    def array(self, value: object, path: str, what: str = "a list", min_len: int = 0) -> list:
        """A JSON array of at least ``min_len`` items."""
        items = _as_list(value)
        if items is None or len(items) < min_len:
            self.fail(path, what, value)
        return items

    def string(self, value: object, path: str, what: str = "a non-empty string") -> str:
        """A non-empty string."""
        if not isinstance(value, str) or not value:
            self.fail(path, what, value)
        return value

    def integer(self, value: object, path: str, minimum: int | None = None,
                what: str = "an integer", maximum: int = INT64_MAX) -> int:
        """An integer in ``[minimum, maximum]`` (default: what an int64 holds; ``3.0``
        counts, as in JSON Schema; ``true`` does not)."""
        ok = is_finite_number(value) and float(value).is_integer()
        lo = -INT64_MAX - 1 if minimum is None else minimum
        if not ok or not lo <= int(value) <= maximum:
            self.fail(path, what, value)
        return int(value)

    def number(self, value: object, path: str, lo: float | None = None, hi: float | None = None,
               what: str = "a finite number") -> float:
        """A finite number in ``[lo, hi]``."""
        ok = is_finite_number(value)
        if not ok or (lo is not None and value < lo) or (hi is not None and value > hi):
            self.fail(path, what, value)
        return float(value)

    def vector(self, value: object, path: str, n: int | None = None, positive: bool = False,
               what: str | None = None, bound: float = 1e6, max_len: int = 4096) -> np.ndarray:
        """(n,) finite (optionally positive) numbers of magnitude at most ``bound``;
        ``n=None``: any length from 1 to ``max_len``."""
        items = _as_list(value)
        ok = items is not None and (len(items) == n if n else 0 < len(items) <= max_len)
        if ok and all(type(x) is float for x in items):      # the usual case, checked at once
            out = np.asarray(items, dtype=float)
            if np.all(np.isfinite(out) & (np.abs(out) <= bound) & (out > 0 if positive
                                                                  else True)):
                return out
        ok = ok and all(is_finite_number(x) and (not positive or x > 0) and abs(x) <= bound
                        for x in items)
        if not ok:
            kind = "positive finite numbers" if positive else "finite numbers"
            default = f"a list of {n} {kind}" if n else f"a non-empty list of {kind}"
            self.fail(path, what or default, value)
        return np.asarray(items, dtype=float)

    def matrix(self, value: object, path: str, rows: int, cols: int,
               what: str | None = None) -> np.ndarray:
        """(rows, cols) finite numbers given as a list of row lists."""
        out = _plain_matrix(value, rows, cols)
        if out is not None:
            return out
        items = _as_list(value)
        ok = items is not None and len(items) == rows
        ok = ok and all((r := _as_list(row)) is not None and len(r) == cols
                        and all(is_finite_number(x) for x in r) for row in items)
        if not ok:
            self.fail(path, what or f"a {rows}x{cols} matrix of finite numbers", value)
        return np.asarray([_as_list(row) for row in items], dtype=float)

    def rotation(self, value: object, path: str) -> np.ndarray:
        """(4,) unit quaternion ``[w, x, y, z]`` (renormalised) or (3, 3) rotation matrix.

        The shape says which; a quaternion must have norm within 1e-3 of 1, a matrix must be
        a proper rotation within 1e-4 (:func:`geometry.is_rotation`).
        """
        expected = "a unit quaternion [w, x, y, z] or a 3x3 rotation matrix"
        items = _as_list(value)
        if items is not None and len(items) == 4 and all(is_finite_number(x) for x in items):
            q = np.asarray(items, dtype=float)
            norm = float(np.linalg.norm(q))
            if abs(norm - 1.0) > QUAT_NORM_TOL:
                self.fail(path, f"{expected} (quaternion norm 1 within {QUAT_NORM_TOL:g}, "
                          f"norm is {norm:.6g})", value)
            return q / norm
        if items is not None and len(items) == 3 and all(_as_list(r) is not None for r in items):
            R = self.matrix(value, path, 3, 3, expected)
            if not is_rotation(R, ROTATION_TOL):
                self.fail(path, f"{expected} (R R^T = I and det R = +1 within "
                          f"{ROTATION_TOL:g})", value)
            return R
        self.fail(path, expected, value)

    def symmetry(self, value: object, path: str) -> str:
        """A symmetry label (ours or Scan2CAD's, null -> ``none``), normalised."""
        label = normalize_symmetry(value) if value is None or isinstance(value, str) else None
        if label is None:
            self.fail(path, "a symmetry label (none, rot2, rot4, inf or a Scan2CAD __SYM_ "
                      "spelling)", value)
        return label

    def warn_unknown(self, d: dict, known: frozenset[str] | set[str], path: str) -> None:
        """Log one warning per unknown key name (per Checker) and otherwise ignore it."""
        for key in d:
            if key not in known and key not in self._warned:
                self._warned.add(key)
                self.logger.warning("%s: ignoring unknown key %r (first seen at %s)",
                                    self.file, key, key_path(path, str(key)))
