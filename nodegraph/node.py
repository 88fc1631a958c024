"""How a node type declares itself: ports, parameters, version, and its run function.

A node type is a class deriving from :class:`Node`. It is *declarative* and *thin*: it names its
ports and parameters and calls pure numeric functions (arrays in, arrays out) living elsewhere.

    class Scale(Node):
        type_id = "Scale"
        version = 1
        doc = "Multiply a float by a factor."
        inputs = {"x": Input("float", doc="value to scale")}
        outputs = {"y": Output("float", doc="scaled value")}
        params = {"factor": Param("float", default=2.0, unit="1", doc="multiplier")}

        def run(self, ctx, x, factor):
            return {"y": x * factor}, {"factor": factor}

``run`` receives the node's inputs and parameters as keyword arguments (inputs first, by port
name; parameters by name; or, for a node that declares ``options``, a frozen dataclass of its parameters
as ``opts``: :mod:`nodegraph.options`) and returns ``(outputs, metrics)``: ``outputs`` maps every declared
output port to its value; ``metrics`` is a small JSON-able dict (counts, residuals, masses) that
goes into ``report.json``. Expected failures (bad input, a diverging solver) are raised as
:class:`nodegraph.errors.NodeError`; the engine adds the node id and JSON pointer.

Long nodes report progress with ``ctx.progress("iteration 3", residual=1e-4)`` and call
``ctx.check_cancelled()`` between steps.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

__all__ = ["Input", "Output", "Param", "Node", "Context", "REQUIRED"]


class _Required:
    def __repr__(self) -> str:  # pragma: no cover - cosmetic
        return "REQUIRED"


REQUIRED: Any = _Required()

PARAM_TYPES = ("float", "int", "bool", "str", "array", "json", "number_or_array", "path")


@dataclass(frozen=True)
class Input:
    """An input port. ``type`` is a port type name known to :mod:`nodegraph.types`."""

    type: str
    doc: str = ""
    required: bool = True


@dataclass(frozen=True)
class Output:
    """An output port. ``type`` is a port type name known to :mod:`nodegraph.types`."""

    type: str
    doc: str = ""


@dataclass(frozen=True)
class Param:
    """A literal parameter of a node.

    type: one of ``float, int, bool, str, array, json, number_or_array, path``.
      ``array`` is a (nested) JSON list of numbers or strings; ``json`` any JSON value;
      ``number_or_array`` a number or a list of numbers (e.g. one height or one per vertex);
      ``path`` a file path relative to the graph file's folder: the engine refuses paths leaving that
      folder (also through symlinks) and hands ``run`` ``{"path": as given, "file": absolute path,
      "sha256": content digest}``, so the file's content is part of the node's cache key.
    default: the default value, or ``REQUIRED``; ``None`` means "optional, absent".
    unit: SI unit of the value ("m", "N", "Pa", "kg", "N/m^2", "1" for dimensionless).
    min, max: inclusive numeric bounds (checked for numbers and every number of an array).
    choices: allowed values (for ``str``, or every string element of an ``array``).
    """

    type: str
    default: Any = REQUIRED
    unit: str = ""
    doc: str = ""
    min: float | None = None
    max: float | None = None
    choices: tuple | None = None

    def __post_init__(self) -> None:
        if self.type not in PARAM_TYPES:
            raise TypeError(f"unknown parameter type {self.type!r}; use one of {PARAM_TYPES}")

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def describe(self) -> dict:
        d: dict[str, Any] = {"type": self.type, "unit": self.unit, "doc": self.doc}
        d["default"] = None if self.required else self.default
        d["required"] = self.required
        if self.min is not None:
            d["min"] = self.min
        if self.max is not None:
            d["max"] = self.max
        if self.choices is not None:
            d["choices"] = list(self.choices)
        return d


class Context:
    """What a running node may use from the engine: progress, cancellation, warnings, its own id.

    A warning (``ctx.warn``) says that a result stopped short (an optimizer at its iteration limit, a
    check that failed). It is stored with the node's metrics (``metrics["warnings"]``), so a cache hit
    repeats it; the engine puts it into report.json ``warnings``, the top of report.md and stderr."""

    def __init__(self, node_id: str = "<test>", on_progress=None, cancel_event=None):
        self.node_id = node_id
        self._on_progress = on_progress
        self._cancel = cancel_event
        self.warnings: list[str] = []

    def warn(self, message: str) -> None:
        self.warnings.append(str(message))

    def progress(self, message: str, **fields: Any) -> None:
        if self._on_progress is not None:
            self._on_progress(self.node_id, message, fields)

    def check_cancelled(self) -> None:
        if self._cancel is not None and self._cancel.is_set():
            from .errors import Cancelled

            raise Cancelled(f"node {self.node_id!r} was cancelled")


class Node:
    """Base class of node types. Subclasses set the class attributes and implement ``run``."""

    type_id: ClassVar[str] = ""
    version: ClassVar[int] = 1
    doc: ClassVar[str] = ""
    inputs: ClassVar[dict[str, Input]] = {}
    outputs: ClassVar[dict[str, Output]] = {}
    params: ClassVar[dict[str, Param]] = {}
    #: a frozen dataclass of options (fields made with :func:`nodegraph.options.option`): when set, ``params``
    #: is generated from its fields and ``run`` receives one instance of it as ``opts`` instead of one keyword
    #: argument per parameter (each parameter is declared once, in the dataclass)
    options: ClassVar[type | None] = None
    #: pure nodes are cached; an impure node (reads a clock, a file by name...) always reruns
    pure: ClassVar[bool] = True
    #: outputs that may hold NaN or infinite floats by design ("port" or "port.field", e.g. a utilization
    #: that is inf for an inadmissible section); any other non-finite output value fails the node
    allow_nonfinite: ClassVar[tuple[str, ...]] = ()

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if cls.__dict__.get("options") is not None:
            from .options import declare_params

            if "params" in cls.__dict__:
                raise TypeError(f"{cls.__name__} declares both 'options' and 'params': declare each parameter once")
            cls.params = declare_params(cls.options)

    @classmethod
    def call_run(cls, ctx: Context, inputs: dict, params: dict) -> Any:
        """Call ``run`` with the inputs and the resolved parameters, bound as the node declares them: one
        keyword argument per parameter, or (``options`` set) one options instance ``opts``."""
        if cls.options is not None:
            from .options import make_options

            return cls().run(ctx, **inputs, opts=make_options(cls.options, params))
        return cls().run(ctx, **inputs, **params)

    @classmethod
    def check_params(cls, params: dict) -> list:
        """Checks of the resolved parameters (defaults filled in) that need no computation, run by
        ``nodegraph validate`` and before every run: a list of ``NodeError(message, param=name)`` (or
        strings), empty if the parameters are fine. Override in a node type; keep it cheap (no meshing,
        no solving): bounds that depend on several parameters, list lengths, estimated work."""
        return []

    def run(self, ctx: Context, **kwargs: Any) -> tuple[dict, dict]:  # pragma: no cover
        raise NotImplementedError

    @classmethod
    def describe(cls) -> dict:
        return {
            "type": cls.type_id,
            "version": cls.version,
            "doc": (cls.doc or "").strip(),
            "inputs": {k: {"type": p.type, "doc": p.doc, "required": p.required} for k, p in cls.inputs.items()},
            "outputs": {k: {"type": p.type, "doc": p.doc} for k, p in cls.outputs.items()},
            "params": {k: p.describe() for k, p in cls.params.items()},
        }


@dataclass
class NodeResult:
    outputs: dict
    metrics: dict = field(default_factory=dict)
