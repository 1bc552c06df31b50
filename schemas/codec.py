"""One msgpack codec for every message on the wire.

A message is a frozen dataclass registered with :func:`message`. On the wire it
is a msgpack map ``{"v": SCHEMA_VERSION, "t": type name, "d": {field: value}}``.
numpy arrays travel as raw bytes with dtype and shape (msgpack ext type 1), never
as lists. Decoding checks the schema version, the type, every field's type,
array dtypes and shapes, the ranges declared in field metadata, that every
integer fits int64, and a field's own ``check`` (pure checks in
``schemas/checks.py``, e.g. covariances symmetric PSD); a failure raises
:class:`SchemaError` naming the field. Payloads above
:data:`MAX_PAYLOAD_BYTES` are refused before they are parsed.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Callable
from typing import Any, TypeVar, Union, get_args, get_origin, get_type_hints

import msgpack
import numpy as np

from agora.schemas import checks

SCHEMA_VERSION = 1
MAX_PAYLOAD_BYTES = 8 * 1024 * 1024
_NDARRAY_EXT = 1

T = TypeVar("T")
_REGISTRY: dict[str, type] = {}
_HINTS: dict[type, dict[str, Any]] = {}


class SchemaError(ValueError):
    """A payload that does not match its schema; ``field`` names where it failed."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message


def message(cls: type[T]) -> type[T]:
    """Register a frozen dataclass as a wire message (names must be unique)."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls.__name__} must be a dataclass")
    name = cls.__name__
    if name in _REGISTRY and _REGISTRY[name] is not cls:
        raise ValueError(f"message type {name!r} is registered twice")
    _REGISTRY[name] = cls
    return cls


def spec(doc: str, *, lo: float | None = None, hi: float | None = None,
         dtype: str | None = None, shape: tuple[int | None, ...] | None = None,
         check: Any = None, default: Any = dataclasses.MISSING, default_factory: Any = dataclasses.MISSING) -> Any:
    """A documented field with optional range, dtype and shape constraints.

    check: a pure function of the decoded value returning ``None`` or what is wrong
    (``schemas/checks.py``); the codec refuses the message naming this field.
    """
    meta = {"doc": doc, "lo": lo, "hi": hi, "dtype": dtype, "shape": shape, "check": check}
    kwargs: dict[str, Any] = {"metadata": meta}
    if default is not dataclasses.MISSING:
        kwargs["default"] = default
    if default_factory is not dataclasses.MISSING:
        kwargs["default_factory"] = default_factory
    return dataclasses.field(**kwargs)


def _hints(cls: type) -> dict[str, Any]:
    if cls not in _HINTS:
        _HINTS[cls] = get_type_hints(cls)
    return _HINTS[cls]


# ---------------------------------------------------------------- encoding


def _to_wire(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _to_wire(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, np.ndarray):
        arr = np.ascontiguousarray(value)
        header = msgpack.packb([arr.dtype.str, list(arr.shape)])
        return msgpack.ExtType(_NDARRAY_EXT, header + arr.tobytes())
    if isinstance(value, (list, tuple)):
        return [_to_wire(v) for v in value]
    if isinstance(value, dict):
        return {k: _to_wire(v) for k, v in value.items()}
    if isinstance(value, np.generic):
        return value.item()
    return value


def encode(msg: Any) -> bytes:
    """Serialise a registered message to bytes."""
    name = type(msg).__name__
    if _REGISTRY.get(name) is not type(msg):
        raise TypeError(f"{name} is not a registered message")
    data = msgpack.packb({"v": SCHEMA_VERSION, "t": name, "d": _to_wire(msg)}, use_bin_type=True)
    if len(data) > MAX_PAYLOAD_BYTES:
        raise SchemaError(name, f"encoded size {len(data)} exceeds {MAX_PAYLOAD_BYTES} bytes")
    return data


# ---------------------------------------------------------------- decoding


def _ext_hook(code: int, data: bytes) -> Any:
    if code != _NDARRAY_EXT:
        return msgpack.ExtType(code, data)
    unpacker = msgpack.Unpacker(raw=False)
    unpacker.feed(data)
    dtype_str, shape = unpacker.unpack()
    offset = unpacker.tell()
    dtype = np.dtype(dtype_str)
    if dtype.hasobject:
        raise SchemaError("ndarray", "object arrays are not allowed")
    count = math.prod(shape)
    body = data[offset:]
    if len(body) != count * dtype.itemsize:
        raise SchemaError("ndarray", f"{len(body)} bytes do not fill shape {shape} of {dtype}")
    return np.frombuffer(body, dtype=dtype).reshape(shape).copy()


def _check_range(path: str, value: float, meta: dict[str, Any]) -> None:
    lo, hi = meta.get("lo"), meta.get("hi")
    if isinstance(value, float) and math.isnan(value):
        raise SchemaError(path, "is NaN")
    if lo is not None and value < lo:
        raise SchemaError(path, f"{value} is below the minimum {lo}")
    if hi is not None and value > hi:
        raise SchemaError(path, f"{value} is above the maximum {hi}")


def _check_array(path: str, value: Any, meta: dict[str, Any]) -> np.ndarray:
    if not isinstance(value, np.ndarray):
        raise SchemaError(path, f"expected an array, got {type(value).__name__}")
    dtype, shape = meta.get("dtype"), meta.get("shape")
    if dtype is not None and value.dtype != np.dtype(dtype):
        raise SchemaError(path, f"expected dtype {dtype}, got {value.dtype}")
    if shape is not None:
        if value.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, value.shape, strict=True)):
            raise SchemaError(path, f"expected shape {shape}, got {value.shape}")
    if value.dtype.kind == "f" and not np.all(np.isfinite(value)):
        raise SchemaError(path, "contains NaN or infinity")
    return value


def _convert(path: str, value: Any, hint: Any, meta: dict[str, Any]) -> Any:
    """``value`` checked against the type ``hint`` (and the field's ``meta``), as the message's field takes it."""
    if hint is Any:
        return value
    origin = get_origin(hint)
    if origin in (Union, types.UnionType):
        return _convert_union(path, value, get_args(hint), meta)
    if origin is typing.Literal:
        if value not in get_args(hint):
            raise SchemaError(path, f"{value!r} is not one of {get_args(hint)}")
        return value
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return _build(path, value, hint)
    if hint is np.ndarray:
        return _check_array(path, value, meta)
    if origin in (list, tuple):
        return _convert_sequence(path, value, origin, get_args(hint), meta)
    if origin is dict:
        return _convert_map(path, value, get_args(hint), meta)
    scalar = _SCALARS.get(hint) if isinstance(hint, type) else None
    if scalar is None:
        raise SchemaError(path, f"unsupported field type {hint!r}")
    return scalar(path, value, meta)


def _convert_union(path: str, value: Any, options: tuple[Any, ...], meta: dict[str, Any]) -> Any:
    """The first option ``value`` converts to; ``None`` only where the union allows it."""
    if value is None:
        if type(None) in options:
            return None
        raise SchemaError(path, "must not be null")
    errors = []
    for option in options:
        if option is type(None):
            continue
        try:
            return _convert(path, value, option, meta)
        except SchemaError as exc:
            errors.append(exc.message)
    raise SchemaError(path, "; ".join(errors))


def _convert_sequence(path: str, value: Any, origin: type, args: tuple[Any, ...], meta: dict[str, Any]) -> Any:
    """A list, a homogeneous ``tuple[X, ...]`` or a fixed ``tuple[X, Y]`` (msgpack sends each as an array)."""
    if not isinstance(value, (list, tuple)):
        raise SchemaError(path, f"expected a list, got {type(value).__name__}")
    if origin is tuple and args and args[-1] is not Ellipsis:
        if len(value) != len(args):
            raise SchemaError(path, f"expected {len(args)} items, got {len(value)}")
        return tuple(_convert(f"{path}[{i}]", v, a, meta) for i, (v, a) in enumerate(zip(value, args, strict=True)))
    item = args[0] if args else Any
    items = [_convert(f"{path}[{i}]", v, item, meta) for i, v in enumerate(value)]
    return tuple(items) if origin is tuple else items


def _convert_map(path: str, value: Any, args: tuple[Any, ...], meta: dict[str, Any]) -> dict[Any, Any]:
    if not isinstance(value, dict):
        raise SchemaError(path, f"expected a map, got {type(value).__name__}")
    key_hint, value_hint = args or (Any, Any)
    return {_convert(f"{path}.key", k, key_hint, {}): _convert(f"{path}[{k!r}]", v, value_hint, meta)
            for k, v in value.items()}


def _convert_bool(path: str, value: Any, meta: dict[str, Any]) -> bool:
    if not isinstance(value, bool):
        raise SchemaError(path, f"expected a bool, got {type(value).__name__}")
    return value


def _convert_int(path: str, value: Any, meta: dict[str, Any]) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise SchemaError(path, f"expected an int, got {type(value).__name__}")
    if (problem := checks.int64(value)) is not None:
        raise SchemaError(path, problem)
    _check_range(path, value, meta)
    return value


def _convert_float(path: str, value: Any, meta: dict[str, Any]) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SchemaError(path, f"expected a number, got {type(value).__name__}")
    number = float(value)
    if math.isinf(number):
        raise SchemaError(path, "is infinite")
    _check_range(path, number, meta)
    return number


def _convert_str(path: str, value: Any, meta: dict[str, Any]) -> str:
    if not isinstance(value, str):
        raise SchemaError(path, f"expected a string, got {type(value).__name__}")
    return value


def _convert_bytes(path: str, value: Any, meta: dict[str, Any]) -> bytes:
    if not isinstance(value, bytes):
        raise SchemaError(path, f"expected bytes, got {type(value).__name__}")
    return value


_SCALARS: dict[type, Callable[[str, Any, dict[str, Any]], Any]] = {
    bool: _convert_bool, int: _convert_int, float: _convert_float, str: _convert_str, bytes: _convert_bytes}


def _build(path: str, data: Any, cls: type[T]) -> T:
    if not dataclasses.is_dataclass(cls):  # registered messages and field types are dataclasses (``message``)
        raise TypeError(f"{cls.__name__} is not a dataclass")
    if not isinstance(data, dict):
        raise SchemaError(path, f"expected a map for {cls.__name__}, got {type(data).__name__}")
    hints = _hints(cls)
    kwargs = {}
    for f in dataclasses.fields(cls):
        sub = f"{path}.{f.name}" if path else f.name
        if f.name not in data:
            if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING:
                continue
            raise SchemaError(sub, "is missing")
        kwargs[f.name] = value = _convert(sub, data[f.name], hints[f.name], dict(f.metadata))
        if (check := f.metadata.get("check")) is not None and (problem := check(value)) is not None:
            raise SchemaError(sub, problem)
    unknown = set(data) - {f.name for f in dataclasses.fields(cls)}
    if unknown:
        # Keys may be of any msgpack type, so sort their text; name the first as the field.
        names = sorted(map(str, unknown))
        raise SchemaError(f"{path}.{names[0]}" if path else names[0], f"unknown fields {names}")
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise SchemaError(path or cls.__name__, str(exc)) from exc


def decode(data: bytes, expected: type[T] | None = None) -> T:
    """Parse and validate bytes into a message (of ``expected`` type if given)."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise SchemaError("payload", f"expected bytes, got {type(data).__name__}")
    if len(data) > MAX_PAYLOAD_BYTES:
        raise SchemaError("payload", f"size {len(data)} exceeds {MAX_PAYLOAD_BYTES} bytes")
    try:
        envelope = msgpack.unpackb(bytes(data), raw=False, ext_hook=_ext_hook, strict_map_key=False)
    except SchemaError:
        raise
    except Exception as exc:  # msgpack raises several unrelated types for garbage
        raise SchemaError("payload", f"not msgpack: {exc}") from exc
    if not isinstance(envelope, dict) or not {"v", "t", "d"} <= set(envelope):
        raise SchemaError("payload", "not an agora message envelope")
    if envelope["v"] != SCHEMA_VERSION:
        raise SchemaError("v", f"schema version {envelope['v']!r}, this build speaks {SCHEMA_VERSION}")
    name = envelope["t"]
    cls = _REGISTRY.get(name) if isinstance(name, str) else None
    if cls is None:
        raise SchemaError("t", f"unknown message type {name!r}")
    if expected is not None and cls is not expected:
        raise SchemaError("t", f"expected {expected.__name__}, got {name}")
    return _build("", envelope["d"], cls)


def registered() -> dict[str, type]:
    """Every registered message type by name."""
    return dict(_REGISTRY)
