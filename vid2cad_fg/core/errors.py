"""One error hierarchy for the whole library.

The CLI turns every :class:`Vid2CadError` into one line on stderr and exit status 2;
anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

from pathlib import Path


class Vid2CadError(Exception):
    """Base class of every error the library raises on purpose."""


class InputError(Vid2CadError):
    """A user-supplied file or value breaks the contract of docs/formats.md.

    The message names the file, the JSON path of the bad value and what was expected,
    e.g. ``detections.json: frames[12].detections[3].box: expected x0 < x1, got [5, 0, 4, 9]``.
    """

    def __init__(self, file: str | Path | None, path: str, expected: str, got: object = None):
        self.file = str(file) if file is not None else "<input>"
        self.path = path or "$"
        self.expected = expected
        self.got = got
        msg = f"{self.file}: {self.path}: expected {expected}"
        if got is not None:
            msg += f", got {_short(got)}"
        super().__init__(msg)

    def __reduce__(self):
        """Pickle by the constructor's arguments, so that the error crosses a process pool
        (an exception whose ``args`` do not rebuild it hangs ``multiprocessing.Pool``)."""
        return (type(self), (self.file, self.path, self.expected, self.got))


class ConfigError(Vid2CadError):
    """An unknown key or a bad value in a configuration file or ``--set`` override."""


class CadError(Vid2CadError):
    """A CAD model file that cannot be read or has no usable geometry."""


class OutputError(Vid2CadError):
    """An output file that cannot be written (missing permission, full disk, ...)."""


class SolverError(Vid2CadError):
    """A numerical failure inside a factor (non-finite residual or Jacobian)."""


def _short(value: object, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
