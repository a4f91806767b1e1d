"""Configuration: packaged defaults < a user file < ``key=value`` overrides.

The defaults live in ``configs/default.yaml`` (installed as ``vid2cad_fg.configs``), each key
commented where it is defined. Every value, wherever it comes from, is checked against its
declared range or choice set in :mod:`vid2cad_fg.core.config_schema` (:func:`merge` for overrides,
:func:`check_tree` for the packaged file); a detector's recommendation goes through
:func:`check_recommendation`, which also holds it to the allow-list.
"""

from __future__ import annotations

import copy
import functools
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from .config_schema import SCHEMA, SpecError, is_recommendable
from .errors import ConfigError


def default_config() -> dict[str, Any]:
    """The packaged defaults as a fresh nested dict (parsed once, copied per call)."""
    return copy.deepcopy(_parsed_defaults())


def defaults(section: str) -> dict[str, Any]:
    """One section of the packaged defaults (a fresh copy): the single source of the default
    values of the dataclasses that hold a section (e.g. ``TrackParams``)."""
    return copy.deepcopy(_parsed_defaults()[section])


@functools.lru_cache(maxsize=1)
def _parsed_defaults() -> dict[str, Any]:
    cfg = yaml.safe_load(default_config_path().read_text())
    check_tree(cfg)
    return cfg


def leaves(cfg: dict, where: str = "") -> dict[str, Any]:
    """Dotted key -> value of every leaf of a nested config (a mapping with a declared spec,
    like ``single_frame.average_scale``, is a leaf)."""
    out: dict[str, Any] = {}
    for key, value in cfg.items():
        name = f"{where}{key}"
        if isinstance(value, dict) and name not in SCHEMA:
            out.update(leaves(value, name + "."))
        else:
            out[name] = value
    return out


def check_tree(cfg: dict) -> None:
    """Raise ConfigError unless every leaf of ``cfg`` has a declared spec and meets it."""
    for name, value in leaves(cfg).items():
        check_value(name, value)


def check_value(name: str, value: Any) -> Any:
    """``value`` normalised by the spec of the dotted key ``name``, or ConfigError."""
    spec = SCHEMA.get(name)
    if spec is None:
        raise ConfigError(f"config key '{name}' has no declared range (config_schema.SCHEMA)")
    try:
        return spec.check(value)
    except SpecError as exc:
        if exc.key is not None:
            name, value = f"{name}.{exc.key}", value[exc.key]
        raise ConfigError(f"config key '{name}' must be {exc}, got {_short(value)}") from None


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def check_recommendation(overrides: dict) -> None:
    """Raise ConfigError unless a detector's recommended ``overrides`` touch only allow-listed
    keys (:data:`~vid2cad_fg.core.config_schema.RECOMMENDABLE`) with values in range."""
    if not isinstance(overrides, dict):
        raise ConfigError("a recommended configuration must be a mapping")
    for name in leaves(overrides):
        if not is_recommendable(name):
            raise ConfigError(f"config key '{name}' cannot be recommended by a detector (only "
                              "weights, robust thresholds and gates can)")
    check_overrides(overrides)


def default_config_path() -> Path:
    """Path of ``configs/default.yaml``: the source tree's, else the installed copy."""
    source = Path(__file__).resolve().parents[2] / "configs" / "default.yaml"
    if source.is_file():
        return source
    return Path(str(resources.files("vid2cad_fg.configs").joinpath("default.yaml")))


def check_overrides(overrides: dict) -> None:
    """Raise ConfigError unless ``overrides`` only names keys of configs/default.yaml with
    values of the right kind (as :func:`merge` over the defaults checks them)."""
    merge(default_config(), overrides)


def merge(base: dict, override: dict, where: str = "") -> dict:
    """Recursively merge ``override`` into a copy of ``base``; unknown keys raise ConfigError."""
    out = copy.deepcopy(base)
    if not isinstance(override or {}, dict):
        raise ConfigError(f"config {where.rstrip('.') or 'overrides'} must be a mapping")
    for key, value in (override or {}).items():
        name = f"{where}{key}"
        if not isinstance(key, str) or key not in out:
            raise ConfigError(f"unknown config key '{name}'")
        if isinstance(out[key], dict) and name not in SCHEMA:
            if not isinstance(value, dict):
                raise ConfigError(f"config key '{name}' must be a mapping")
            out[key] = merge(out[key], value, name + ".")
        else:
            out[key] = check_value(name, _coerce(name, out[key], value))
    return out


def _coerce(name: str, default: Any, value: Any) -> Any:
    if isinstance(default, bool):
        if isinstance(value, bool):
            return value
        raise ConfigError(f"config key '{name}' must be true or false, got {value!r}")
    if isinstance(default, (int, float)) and not isinstance(default, bool):
        value = _number(value)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"config key '{name}' must be a number, got {value!r}")
        return type(default)(value) if isinstance(default, float) else value
    if isinstance(default, str) and not isinstance(value, str):
        raise ConfigError(f"config key '{name}' must be a string, got {value!r}")
    return value


def _number(value: Any) -> Any:
    """YAML 1.1 reads ``1e-5`` (no dot) as a string; read it as the number it is."""
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def parse_override(item: str) -> dict:
    """``"solver.max_iterations=50"`` -> ``{"solver": {"max_iterations": 50}}`` (YAML value)."""
    if "=" not in item:
        raise ConfigError(f"--set expects key=value, got '{item}'")
    key, raw = item.split("=", 1)
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError:
        value = raw
    out: dict = {}
    node = out
    parts = key.strip().split(".")
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = value
    return out


def packaged_configs() -> list[str]:
    """Names of the packaged configuration files (``default``, ``paper``, ...)."""
    return sorted(p.stem for p in default_config_path().parent.glob("*.yaml"))


def config_path(path: str | Path) -> Path:
    """``path`` itself when it is a file, else the packaged ``configs/<path>.yaml``.

    Raises:
        ConfigError: neither exists.
    """
    path = Path(path)
    if path.is_file():
        return path
    packaged = default_config_path().parent / f"{path.name.removesuffix('.yaml')}.yaml"
    if path.parent == Path(".") and packaged.is_file():
        return packaged
    raise ConfigError(f"{path}: cannot read config: no such file, and no packaged config of "
                      f"that name ({', '.join(packaged_configs())})")


def load_config(path: str | Path | None = None, overrides: list[str] | None = None,
                base: dict | None = None) -> dict:
    """Resolve the configuration: defaults, then ``base`` (e.g. the overrides a detector
    recommends), then the YAML file at ``path`` (or a packaged config's name, e.g.
    ``paper``: :func:`config_path`), then ``overrides`` (``KEY=VALUE``)."""
    cfg = default_config()
    if base:
        cfg = merge(cfg, base)
    if path is not None:
        path = config_path(path)
        try:
            user = yaml.safe_load(Path(path).read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ConfigError(f"{path}: cannot read config: {exc}".splitlines()[0]) from None
        if not isinstance(user, dict):
            raise ConfigError(f"{path}: expected a mapping at the top level")
        cfg = merge(cfg, user)
    for item in overrides or []:
        cfg = merge(cfg, parse_override(item))
    return cfg
