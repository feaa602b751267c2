"""Versioned msgpack messages with schema validation.

Every message on the wire is a msgpack map ``{"schema": NAME, "version": [MAJOR, MINOR],
"body": {...}}``. A numpy array inside a body is the map ``{"dtype": "<f4", "shape": [..],
"data": <raw little-endian C-order bytes>}``. A receiver accepts any minor version of the
major it knows (unknown fields are ignored) and rejects every other major.

Schemas are small trees of field specs (``Str``, ``Float``, ``Array``, ``Struct`` ...). The same
tree validates what a service sends and what it receives, so a replacement service written
from ``docs/protocol.md`` is held to exactly the rules that the project's own services are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping, Sequence

import msgpack
import numpy as np

Body = dict[str, Any]   # a message body, or any record built like one: field name -> value

MAX_MESSAGE_BYTES = 64 * 1024 * 1024


class WireError(ValueError):
    """A message that cannot be used: names the key, the schema and what was wrong."""

    def __init__(self, key: str, schema: str, reason: str):
        self.key, self.schema, self.reason = key, schema, reason
        super().__init__(f"rejected message on '{key}' (schema {schema}): {reason}")


class _Invalid(Exception):
    """Raised inside validation; carries the path to the offending field."""

    def __init__(self, path: str, reason: str):
        super().__init__(f"{path or 'body'}: {reason}")


# ---------------------------------------------------------------- field specs


def _expect(value: Any, types: type | tuple[type, ...], what: str, path: str) -> None:
    """Raise unless ``value`` is one of ``types`` (a bool is never taken for a number)."""
    taken_for_a_number = isinstance(value, bool) and types is not bool
    if taken_for_a_number or not isinstance(value, types):
        raise _Invalid(path, f"expected {what}, got {type(value).__name__}")


class Spec:
    def to_wire(self, value: Any, path: str) -> Any:
        self.check(value, path)
        return value

    def from_wire(self, value: Any, path: str) -> Any:
        self.check(value, path)
        return value

    def check(self, value: Any, path: str) -> None:  # pragma: no cover - overridden
        raise NotImplementedError


@dataclass(frozen=True)
class Str(Spec):
    max_len: int = 4096
    choices: tuple[str, ...] = ()

    def check(self, value: Any, path: str) -> None:
        _expect(value, str, "a string", path)
        if len(value) > self.max_len:
            raise _Invalid(path, f"string longer than {self.max_len}")
        if self.choices and value not in self.choices:
            raise _Invalid(path, f"{value!r} is not one of {list(self.choices)}")


class _TypeOnly(Spec):
    """A value checked by its Python type alone."""
    types: type | tuple[type, ...]
    what: str

    def check(self, value: Any, path: str) -> None:
        _expect(value, self.types, self.what, path)


@dataclass(frozen=True)
class Bool(_TypeOnly):
    types, what = bool, "a bool"


@dataclass(frozen=True)
class Int(Spec):
    lo: int | None = None
    hi: int | None = None

    def check(self, value: Any, path: str) -> None:
        _expect(value, int, "an integer", path)
        if (self.lo is not None and value < self.lo) or (self.hi is not None and value > self.hi):
            raise _Invalid(path, f"{value} outside [{self.lo}, {self.hi}]")


@dataclass(frozen=True)
class Float(Spec):
    lo: float | None = None
    hi: float | None = None

    def check(self, value: Any, path: str) -> None:
        _expect(value, (int, float), "a number", path)
        if not math.isfinite(value):
            raise _Invalid(path, f"{value} is not finite")
        if (self.lo is not None and value < self.lo) or (self.hi is not None and value > self.hi):
            raise _Invalid(path, f"{value} outside [{self.lo}, {self.hi}]")

    def from_wire(self, value: Any, path: str) -> Any:
        self.check(value, path)
        return float(value)


@dataclass(frozen=True)
class Array(Spec):
    """An ndarray of one dtype; ``shape`` entries of None match any length.

    ``finite`` rejects NaN and infinities (poses, intrinsics); images leave it off because
    invalid depth pixels are part of the contract.
    """

    dtype: str
    shape: tuple[int | None, ...]
    finite: bool = False
    max_elements: int = 16_000_000

    def _check_array(self, arr: np.ndarray, path: str) -> None:
        if arr.dtype != np.dtype(self.dtype):
            raise _Invalid(path, f"dtype {arr.dtype} where {np.dtype(self.dtype)} is required")
        if arr.ndim != len(self.shape) or any(
            want is not None and got != want for got, want in zip(arr.shape, self.shape)
        ):
            raise _Invalid(path, f"shape {list(arr.shape)} where {_shape_text(self.shape)} is required")
        if arr.size > self.max_elements:
            raise _Invalid(path, f"{arr.size} elements, more than the limit {self.max_elements}")
        if self.finite and arr.dtype.kind == "f" and not np.isfinite(arr).all():
            raise _Invalid(path, "contains NaN or infinite values")

    def check(self, value: Any, path: str) -> None:
        _expect(value, np.ndarray, "a numpy array", path)
        self._check_array(value, path)

    def to_wire(self, value: Any, path: str) -> Any:
        value = np.asarray(value)
        if value.dtype != np.dtype(self.dtype) and np.can_cast(value.dtype, self.dtype, "same_kind"):
            value = value.astype(self.dtype)
        self.check(value, path)
        little = value.astype(value.dtype.newbyteorder("<"), copy=False)
        return {
            "dtype": little.dtype.str,
            "shape": list(little.shape),
            # a view of the array's bytes: msgpack copies them once, where tobytes() would copy twice
            "data": memoryview(np.ascontiguousarray(little).reshape(-1).view(np.uint8)),
        }

    def from_wire(self, value: Any, path: str) -> np.ndarray:
        if not isinstance(value, Mapping) or not {"dtype", "shape", "data"} <= set(value):
            raise _Invalid(path, "expected an array map with dtype, shape and data")
        dtype_text, shape, data = value["dtype"], value["shape"], value["data"]
        if not isinstance(dtype_text, str) or not isinstance(data, (bytes, bytearray, memoryview)):
            raise _Invalid(path, "array dtype must be a string and data raw bytes")
        if not isinstance(shape, list) or not all(isinstance(n, int) and n >= 0 for n in shape):
            raise _Invalid(path, "array shape must be a list of non-negative integers")
        try:
            dtype = np.dtype(dtype_text)
        except TypeError as exc:
            raise _Invalid(path, f"unknown dtype {dtype_text!r}") from exc
        if dtype.byteorder == ">":
            raise _Invalid(path, f"dtype {dtype_text!r} is big-endian; the wire is little-endian")
        count = math.prod(shape)
        if count > self.max_elements:
            raise _Invalid(path, f"{count} elements, more than the limit {self.max_elements}")
        if count * dtype.itemsize != len(data):
            raise _Invalid(path, f"{len(data)} data bytes for shape {shape} of {dtype_text}")
        arr = np.frombuffer(data, dtype=dtype).reshape(shape)
        self._check_array(arr, path)
        return arr


@dataclass(frozen=True)
class ListOf(Spec):
    item: Spec
    max_len: int = 100_000
    min_len: int = 0

    def _items(self, value: Any, path: str) -> Sequence[Any]:
        _expect(value, (list, tuple), "a list", path)
        if not self.min_len <= len(value) <= self.max_len:
            raise _Invalid(path, f"{len(value)} items, allowed {self.min_len}..{self.max_len}")
        return value

    def check(self, value: Any, path: str) -> None:
        for i, v in enumerate(self._items(value, path)):
            self.item.check(v, f"{path}[{i}]")

    def to_wire(self, value: Any, path: str) -> Any:
        return [self.item.to_wire(v, f"{path}[{i}]") for i, v in enumerate(self._items(value, path))]

    def from_wire(self, value: Any, path: str) -> Any:
        return [self.item.from_wire(v, f"{path}[{i}]") for i, v in enumerate(self._items(value, path))]


@dataclass(frozen=True)
class Map(_TypeOnly):
    """A free-form map (validated elsewhere, e.g. a scene document)."""
    types, what = Mapping, "a map"


@dataclass(frozen=True)
class Struct(Spec):
    fields: Mapping[str, Spec]
    optional: frozenset[str] = field(default_factory=frozenset)
    open: bool = False   # keep fields it does not declare as they are (a record others add to)

    def _walk(self, value: Any, path: str, convert: str) -> dict[str, Any]:
        _expect(value, Mapping, "a map", path)
        out: dict[str, Any] = {}
        for name, spec in self.fields.items():
            sub = f"{path}.{name}" if path else name
            if name not in value or value[name] is None:
                if name in self.optional:
                    if name in value or not self.open:   # an open struct leaves an absent field absent
                        out[name] = None
                    continue
                raise _Invalid(sub, "missing")
            out[name] = getattr(spec, convert)(value[name], sub)
        if self.open:
            out |= {name: v for name, v in value.items() if name not in self.fields}
        return out

    def check(self, value: Any, path: str) -> None:
        self._walk(value, path, "check")

    def to_wire(self, value: Any, path: str) -> Any:
        """Fields that are None are left out (the reader sees None again), but an open struct's
        go as they are: a record is read back with the same fields."""
        return {k: v for k, v in self._walk(value, path, "to_wire").items() if v is not None or self.open}

    def from_wire(self, value: Any, path: str) -> Any:
        return self._walk(value, path, "from_wire")


def struct(optional: Iterable[str] = (), open: bool = False, **fields: Spec) -> Struct:
    return Struct(fields, frozenset(optional), open)


def _shape_text(shape: tuple[int | None, ...]) -> str:
    return "[" + ", ".join("*" if n is None else str(n) for n in shape) + "]"


# ---------------------------------------------------------------- schemas


@dataclass(frozen=True)
class Schema:
    name: str
    version: tuple[int, int]
    body: Struct
    # Cross-field rule (shapes that must agree, ...): returns what is wrong, or None.
    rule: Callable[[dict[str, Any]], str | None] | None = None

    def encode(self, body: Mapping[str, Any]) -> bytes:
        """Validate and serialise; a bad body is a bug in the sender and raises ValueError."""
        try:
            wire_body = self.body.to_wire(body, "")
        except _Invalid as exc:
            raise ValueError(f"cannot encode {self.name}: {exc}") from None
        problem = self.rule(self.body.from_wire(wire_body, "")) if self.rule else None
        if problem:
            raise ValueError(f"cannot encode {self.name}: {problem}")
        return msgpack.packb(
            {"schema": self.name, "version": list(self.version), "body": wire_body},
            use_bin_type=True,
        )

    def decode(self, payload: bytes, key: str = "?") -> dict[str, Any]:
        """Parse and validate; raises WireError naming the key, the schema and the reason."""
        envelope = peek(payload, key)
        if envelope["schema"] != self.name:
            raise WireError(key, self.name, f"got schema {envelope['schema']!r}")
        major, minor = envelope["version"]
        if major != self.version[0]:
            raise WireError(
                key, self.name,
                f"version {major}.{minor} is not supported (this side speaks {self.version[0]}.x)",
            )
        try:
            body = self.body.from_wire(envelope["body"], "")
        except _Invalid as exc:
            raise WireError(key, self.name, str(exc)) from None
        problem = self.rule(body) if self.rule else None
        if problem:
            raise WireError(key, self.name, problem)
        return body


def peek(payload: bytes, key: str = "?") -> dict[str, Any]:
    """Unpack the envelope without validating the body (schema name, version, raw body)."""
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        raise WireError(key, "?", f"payload is {type(payload).__name__}, not bytes")
    if len(payload) > MAX_MESSAGE_BYTES:
        raise WireError(key, "?", f"{len(payload)} bytes, more than {MAX_MESSAGE_BYTES}")
    try:
        envelope = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types
        raise WireError(key, "?", f"not msgpack ({type(exc).__name__}: {exc})") from None
    if not isinstance(envelope, dict) or not {"schema", "version", "body"} <= set(envelope):
        raise WireError(key, "?", "not an envelope {schema, version, body}")
    name, version = envelope["schema"], envelope["version"]
    if not isinstance(name, str):
        raise WireError(key, "?", "schema name is not a string")
    if (
        not isinstance(version, list)
        or len(version) != 2
        or not all(isinstance(v, int) and not isinstance(v, bool) for v in version)
    ):
        raise WireError(key, name, f"version {version!r} is not [major, minor]")
    return envelope
