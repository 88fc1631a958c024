"""One declaration per parameter: a node's options as a frozen dataclass.

A numeric function with many settings takes them as one frozen dataclass, declared next to it::

    @dataclass(frozen=True)
    class CrossFieldOptions:
        smoothing: float = option(0.05, unit="1", min=1e-6, doc="weight of the data term")
        align_boundary: bool = option(False, doc="pull boundary faces to the boundary direction")

    def cross_field(V, F, dir1, opts: CrossFieldOptions = CrossFieldOptions()): ...

and the node names the class instead of repeating every parameter::

    class CrossField(Node):
        options = CrossFieldOptions          # params are generated from the fields
        def run(self, ctx, field, opts):     # opts: a CrossFieldOptions built from the resolved params
            return {"cross": cross_field(field["V"], field["F"], field["dir1"], opts)}, {}

Each name, default, unit, bound and doc string is written once: in the field. The engine validates and
defaults the values from the generated :class:`~nodegraph.node.Param` specs exactly as for hand-written
``params`` (so graphs, the CLI, the generated reference and Hops see no difference), builds the dataclass
and passes it to ``run`` as ``opts``. The parameter type comes from the annotation (``float``, ``int``,
``bool``, ``str``); give ``type=`` for the JSON types (``array``, ``json``, ``number_or_array``, ``path``)
or to override.
"""
from __future__ import annotations

import copy
import dataclasses
import types
import typing
from typing import Any

from .node import REQUIRED, Param

__all__ = ["option", "declare_params", "make_options", "fields_of"]

_META = "nodegraph_param"

_ANNOTATION_TYPES = {float: "float", int: "int", bool: "bool", str: "str"}


def option(default: Any = REQUIRED, *, unit: str = "", doc: str = "", min: float | None = None,
           max: float | None = None, choices: tuple | None = None, type: str | None = None) -> Any:
    """A field of an options dataclass: its default and its parameter declaration (see
    :class:`nodegraph.node.Param` for the meaning of each argument). Without a default the parameter is
    required (declare such fields first, as Python's dataclasses ask). A mutable default (list, dict) is
    copied for every instance."""
    meta = {_META: {"unit": unit, "doc": doc, "min": min, "max": max,
                    "choices": tuple(choices) if choices is not None else None, "type": type}}
    if default is REQUIRED:  # no default: the dataclass itself refuses an instance without it
        return dataclasses.field(metadata=meta)
    if isinstance(default, (list, dict)):
        return dataclasses.field(default_factory=lambda d=default: copy.deepcopy(d), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def fields_of(options_cls: type) -> list[dataclasses.Field]:
    """The option fields of ``options_cls`` (every field must be made with :func:`option`)."""
    if not (dataclasses.is_dataclass(options_cls) and isinstance(options_cls, type)):
        raise TypeError(f"{options_cls!r} is not a dataclass type")
    out = []
    for f in dataclasses.fields(options_cls):
        if _META not in f.metadata:
            raise TypeError(f"{options_cls.__name__}.{f.name} is not declared with nodegraph.options.option()")
        out.append(f)
    return out


def _param_type(options_cls: type, f: dataclasses.Field, hints: dict) -> str:
    explicit = f.metadata[_META]["type"]
    if explicit is not None:
        return explicit
    ann = hints.get(f.name)
    if isinstance(ann, types.UnionType) or typing.get_origin(ann) is typing.Union:  # "float | None"
        args = [a for a in typing.get_args(ann) if a is not type(None)]
        ann = args[0] if len(args) == 1 else ann
    if ann in _ANNOTATION_TYPES:
        return _ANNOTATION_TYPES[ann]
    raise TypeError(f"{options_cls.__name__}.{f.name}: annotation {ann!r} does not say the parameter type; "
                    "pass option(type=...)")


def _default(f: dataclasses.Field) -> Any:
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return REQUIRED if f.default is dataclasses.MISSING else f.default


def declare_params(options_cls: type) -> dict[str, Param]:
    """The :class:`~nodegraph.node.Param` declarations of an options dataclass, in field order."""
    hints = typing.get_type_hints(options_cls)
    out = {}
    for f in fields_of(options_cls):
        m = f.metadata[_META]
        out[f.name] = Param(_param_type(options_cls, f, hints), default=_default(f), unit=m["unit"], doc=m["doc"],
                            min=m["min"], max=m["max"], choices=m["choices"])
    return out


def make_options(options_cls: type, params: dict) -> Any:
    """An instance of ``options_cls`` from resolved parameters (every field present, checked by the engine)."""
    names = {f.name for f in fields_of(options_cls)}
    unknown = set(params) - names
    if unknown:
        raise TypeError(f"{options_cls.__name__}: unknown options {sorted(unknown)}")
    missing = [n for n in names if n not in params or params[n] is REQUIRED]
    if missing:
        raise TypeError(f"{options_cls.__name__}: missing options {sorted(missing)}")
    return options_cls(**params)
