"""Service settings as frozen dataclasses of numbers (a few strings, and tuples of numbers), overridable
by name from a YAML map."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")


def overrides_from_mapping(cls: type, values: Any, what: str) -> dict[str, Any]:
    """The fields named in ``values``, each converted to its field's type; unknown names and bad
    values are errors."""
    if not isinstance(values, dict):
        raise ValueError(f"expected a map of setting names to values, got {type(values).__name__}")
    current = cls()
    known = sorted(f.name for f in fields(cls))
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ValueError(f"unknown {what} settings {unknown}; known: {known}")
    converted = {}
    for name, value in values.items():
        kind = type(getattr(current, name))
        if kind is str:
            if not isinstance(value, str):
                raise ValueError(f"{what} setting {name} must be str, got {value!r}")
            converted[name] = value
            continue
        if kind is tuple:
            converted[name] = _numbers(value, f"{what} setting {name}")
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)) or (kind is int and value != int(value)):
            raise ValueError(f"{what} setting {name} must be {kind.__name__}, got {value!r}")
        converted[name] = kind(value)
    return converted


def _numbers(value: Any, what: str) -> tuple[float, ...]:
    """A YAML list of numbers as a tuple of floats."""
    if not isinstance(value, (list, tuple)) or any(isinstance(v, bool) or not isinstance(v, (int, float))
                                                   for v in value):
        raise ValueError(f"{what} must be a list of numbers, got {value!r}")
    return tuple(float(v) for v in value)


def settings_from_mapping(cls: type[T], values: Any, what: str) -> T:
    """``cls`` with the fields named in ``values`` overridden; unknown names and bad values are errors."""
    return cls(**overrides_from_mapping(cls, values, what))


def overrides_from_yaml(cls: type, path: str | Path, what: str) -> dict[str, Any]:
    """The overrides of a YAML file; every failure is a ValueError naming the file."""
    try:
        values = yaml.safe_load(Path(path).read_text()) or {}
        overrides = overrides_from_mapping(cls, values, what)
        cls(**overrides)   # the dataclass's own checks, on these values
        return overrides
    except (OSError, ValueError, TypeError, yaml.YAMLError) as exc:
        raise ValueError(f"cannot use {path}: {exc}") from None


def settings_from_yaml(cls: type[T], path: str | Path, what: str) -> T:
    """Settings from a YAML file of overrides; every failure is a ValueError naming the file."""
    return cls(**overrides_from_yaml(cls, path, what))
