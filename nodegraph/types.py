"""Port types, with a codec (safe serialization: npz + JSON, never pickle) and a digest per type.

Every value that flows along a link has a port type. A type knows how to

* ``check`` a value (the node returned what it declared, and the store can encode it exactly:
  a value that passes comes back from the disk cache as it was returned),
* ``encode`` it into ``(arrays, meta)``: numpy arrays (no object dtype) and a JSON document,
* ``decode`` it back, and
* ``digest`` it: a SHA-256 over the type name, every array's name, dtype, shape and bytes, and
  the canonical JSON of the rest. ``1`` and ``"1"``, ``float32`` and ``float64``, ``(2, 3)`` and
  ``(3, 2)`` all digest differently.

Kinds of types:

* scalar JSON types: ``float``, ``int``, ``bool``, ``str``, ``json``;
* ``array``: one numpy array;
* record types: a ``dict`` of named fields, each a numpy array, a JSON scalar, or a small JSON
  list/dict (which may hold tuples and numpy arrays: stored as ``{"__tuple__": [...]}`` and
  ``{"__array__": name}`` with the array an npz member, non-finite floats as ``{"__float__": "nan"}``).
  Domain records (``Boundary``, ``TriMesh``, ``StressField``, ...) are declared with
  :func:`register_record` by the node library, with a doc of their fields;
* ``File``: a record ``{"name": str, "data": uint8 array, "media_type": str}`` that the engine
  writes to the output folder as a file.
"""
from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["PortType", "get_type", "register_record", "is_compatible", "digest_value", "canonical_json", "TYPES"]


def canonical_json(obj: Any) -> str:
    """Deterministic JSON: sorted keys, no whitespace, floats by repr; NaN/inf refused."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False, default=_json_default)


def _json_default(o: Any):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"value of type {type(o).__name__} is not JSON serializable")


def _to_jsonable(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, (list, tuple)):
        return [_to_jsonable(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _to_jsonable(x) for k, x in v.items()}
    if isinstance(v, float) and not math.isfinite(v):
        return {"__float__": repr(v)}
    return v


#: single-key dicts the store uses to encode values JSON cannot hold (a user dict of this shape is refused)
_MARKERS = ("__float__", "__tuple__", "__array__")


def _store_json(v: Any, where: str, arrays: dict[str, np.ndarray], depth: int = 0) -> Any:
    """``v`` as the store keeps it: JSON data, with non-finite floats, tuples and numpy arrays nested in lists
    or dicts as ``{"__float__": "nan"}``, ``{"__tuple__": [...]}`` and ``{"__array__": name}`` (the array in
    ``arrays``); numpy scalars become Python numbers. Exactly what :func:`_load_json` turns back into the
    same value. Raises TypeError naming ``where`` for anything else."""
    if depth > 100:
        raise TypeError(f"{where}: nested more than 100 levels deep")
    if v is None or isinstance(v, (bool, str)):
        if isinstance(v, str):
            try:
                v.encode("utf-8")
            except UnicodeEncodeError:
                raise TypeError(f"{where}: a string that is not valid Unicode (lone surrogate)") from None
        return v
    if isinstance(v, np.generic) and not isinstance(v, np.ndarray):
        if v.dtype.kind not in "biuf":
            raise TypeError(f"{where}: numpy scalars of dtype {v.dtype} cannot be stored")
        return _store_json(v.item(), where, arrays, depth)
    if isinstance(v, int):
        return int(v)
    if isinstance(v, float):
        return float(v) if math.isfinite(v) else {"__float__": repr(float(v))}
    if isinstance(v, np.ndarray):
        _check_array(where, v)
        name = f"__nested_{len(arrays)}"
        arrays[name] = np.ascontiguousarray(v)
        return {"__array__": name}
    if isinstance(v, tuple):
        return {"__tuple__": [_store_json(x, f"{where}[{i}]", arrays, depth + 1) for i, x in enumerate(v)]}
    if isinstance(v, list):
        return [_store_json(x, f"{where}[{i}]", arrays, depth + 1) for i, x in enumerate(v)]
    if isinstance(v, dict):
        return _store_dict(v, where, arrays, depth)
    raise TypeError(f"{where}: values of type {type(v).__name__} cannot be stored (JSON data, numpy arrays, "
                    "tuples and numbers only)")


def _store_dict(v: dict, where: str, arrays: dict[str, np.ndarray], depth: int) -> dict:
    """A dict for :func:`_store_json`: string keys only, values stored in key order, and none of the store's
    single-key marker shapes."""
    for k in v:
        if not isinstance(k, str):
            raise TypeError(f"{where}: dict keys must be strings, got {type(k).__name__} {str(k)[:40]!r}")
    out = {}
    for k, x in sorted(v.items()):  # sorted: nested arrays are numbered alike for equal values
        out[k] = _store_json(x, f"{where}[{k[:40]!r}]", arrays, depth + 1)
    if len(out) == 1 and next(iter(out)) in _MARKERS:
        raise TypeError(f"{where}: a dict whose only key is {next(iter(out))!r} is reserved by the store")
    return out


def _load_json(v: Any, arrays: dict[str, np.ndarray]) -> Any:
    if isinstance(v, dict):
        if len(v) == 1:
            (k, x), = v.items()
            if k == "__float__":
                return float(x)
            if k == "__tuple__":
                return tuple(_load_json(e, arrays) for e in x)
            if k == "__array__":
                return arrays[x]
        return {k: _load_json(x, arrays) for k, x in v.items()}
    if isinstance(v, list):
        return [_load_json(x, arrays) for x in v]
    return v


def _check_array(name: str, a: np.ndarray) -> None:
    if a.dtype.kind not in "biufcUSM" and a.dtype != np.bool_:
        raise TypeError(f"field {name!r}: arrays of dtype {a.dtype} cannot be stored safely (no pickle)")


@dataclass(frozen=True)
class PortType:
    name: str
    kind: str  # "json", "array", "record"
    doc: str = ""
    fields: dict = field(default_factory=dict)  # record field name -> doc
    python_types: tuple = ()

    # -- checking ---------------------------------------------------------------------------
    def check(self, value: Any) -> None:
        """TypeError unless ``value`` is of this type *and* the store can encode it exactly (what ``check``
        accepts, :meth:`encode` and :meth:`decode` round-trip, so a cache hit gives the value a run gave)."""
        if self.kind == "json":
            if self.python_types and not isinstance(value, self.python_types):
                raise TypeError(f"expected {self.name}, got {type(value).__name__}")
            if isinstance(value, bool) and self.name in ("int", "float"):
                raise TypeError(f"expected {self.name}, got bool")
        elif self.kind == "array":
            if not isinstance(value, np.ndarray):
                raise TypeError(f"expected a numpy array, got {type(value).__name__}")
            _check_array("<array>", value)
        else:
            if not isinstance(value, dict):
                raise TypeError(f"expected a {self.name} record (dict), got {type(value).__name__}")
            for k in value:
                if not isinstance(k, str):
                    raise TypeError(f"{self.name}: field names must be strings, got {str(k)[:40]!r}")
                if k.startswith("__nested_"):
                    raise TypeError(f"{self.name}: field name {k!r} is reserved by the store")
            missing = [k for k, doc in self.fields.items() if k not in value and not _optional(doc)]
            if missing:
                raise TypeError(f"{self.name} record lacks its required field(s) {', '.join(map(repr, missing))}")
        arrays, meta = self.encode(value)
        canonical_json(meta)

    # -- codec ------------------------------------------------------------------------------
    def encode(self, value: Any) -> tuple[dict[str, np.ndarray], Any]:
        if self.kind == "json":
            arrays: dict[str, np.ndarray] = {}
            return arrays, {"value": _store_json(value, self.name, arrays)}
        if self.kind == "array":
            _check_array("<array>", value)
            return {"value": np.ascontiguousarray(value)}, {"array": True}
        arrays = {}
        meta: dict[str, Any] = {}
        for k, v in sorted(value.items()):
            if isinstance(v, np.ndarray):
                _check_array(k, v)
                arrays[k] = np.ascontiguousarray(v)
            else:
                meta[k] = _store_json(v, f"field {k!r}", arrays)
        return arrays, {"fields": meta, "arrays": sorted(a for a in arrays if a in value)}

    def decode(self, arrays: dict[str, np.ndarray], meta: Any) -> Any:
        if self.kind == "json":
            return _load_json(meta["value"], arrays)
        if self.kind == "array":
            return arrays["value"]
        out = {k: _load_json(v, arrays) for k, v in meta["fields"].items()}
        for k in meta["arrays"]:
            out[k] = arrays[k]
        return out

    def digest(self, value: Any) -> str:
        arrays, meta = self.encode(value)
        return digest_encoded(self.name, arrays, meta)


def digest_encoded(type_name: str, arrays: dict[str, np.ndarray], meta: Any) -> str:
    h = hashlib.sha256()
    h.update(b"nodegraph-value-v1\0")
    h.update(type_name.encode() + b"\0")
    h.update(canonical_json(meta).encode() + b"\0")
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(f"{k}|{a.dtype.str}|{a.shape}\0".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def nonfinite(value: Any, where: str = "", skip=lambda where: False, depth: int = 0) -> list[tuple[str, int, int]]:
    """Where ``value`` holds NaN or infinite floats: a list of (place, count, size) for float scalars,
    floating/complex numpy arrays and floats nested in lists, tuples and dicts (a record's fields are
    places ``.field``). ``skip(place)`` exempts a place (and everything inside it)."""
    if skip(where) or depth > 100:
        return []
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "fc" and value.size:
            bad = int(value.size - np.count_nonzero(np.isfinite(value)))
            return [(where, bad, int(value.size))] if bad else []
        return []
    if isinstance(value, (float, np.floating)):
        return [] if math.isfinite(value) else [(where, 1, 1)]
    if isinstance(value, dict):
        out = []
        for k, v in value.items():
            out += nonfinite(v, f"{where}.{k}", skip, depth + 1)
        return out
    if isinstance(value, (list, tuple)):
        out = []
        for i, v in enumerate(value):
            out += nonfinite(v, f"{where}[{i}]", skip, depth + 1)
        return out
    return []


TYPES: dict[str, PortType] = {}


def _register(t: PortType) -> PortType:
    TYPES[t.name] = t
    return t


_register(PortType("float", "json", "a floating-point number", python_types=(float, int)))
_register(PortType("int", "json", "an integer", python_types=(int,)))
_register(PortType("bool", "json", "true or false", python_types=(bool,)))
_register(PortType("str", "json", "a string", python_types=(str,)))
_register(PortType("json", "json", "any JSON value (dict, list, number, string)"))
_register(PortType("array", "array", "a numpy array"))
_register(
    PortType(
        "File",
        "record",
        "a file the engine writes into the output folder",
        fields={"name": "file name (no directories)", "data": "uint8 array of the file's bytes",
                "media_type": "MIME type"},
    )
)
ANY = "any"


def _optional(field_doc: str) -> bool:
    return str(field_doc).lstrip().lower().startswith("optional")


def register_record(name: str, doc: str, fields: dict[str, str]) -> PortType:
    """Declare a record port type (a dict of arrays and small JSON values) with its field docs. Every
    declared field is required (a node's output lacking one fails the node), except those whose doc starts
    with "optional"; fields beyond the declared ones are allowed."""
    existing = TYPES.get(name)
    if existing is not None and existing.kind != "record":
        raise ValueError(f"type {name!r} already registered as {existing.kind}")
    return _register(PortType(name, "record", doc, fields=dict(fields)))


def get_type(name: str) -> PortType:
    try:
        return TYPES[name]
    except KeyError:
        raise KeyError(f"unknown port type {name!r}; known: {sorted(TYPES)}") from None


def is_compatible(out_type: str, in_type: str) -> bool:
    """May an output of ``out_type`` feed an input of ``in_type``?"""
    if in_type == ANY or out_type == in_type:
        return True
    return out_type == "int" and in_type == "float"


def digest_value(type_name: str, value: Any) -> str:
    return get_type(type_name).digest(value)


Coder = Callable[[Any], Any]
