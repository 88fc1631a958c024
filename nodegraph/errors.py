"""Error hierarchy. User errors carry the place: node id, port or parameter, and a JSON pointer.

``UserError`` and its subclasses are printed without a traceback and give a non-zero exit.
Anything else escaping a node is an internal error (a bug) and is reported as such.
"""
from __future__ import annotations


class UserError(Exception):
    """A problem with the user's input; printed without traceback."""

    exit_code = 2

    #: longest message kept (a node echoing a 10 MB input is cut, not printed whole)
    MAX_MESSAGE = 2000

    def __init__(self, message: str, *, node: str | None = None, pointer: str | None = None, hint: str | None = None):
        message = str(message)
        if len(message) > self.MAX_MESSAGE:
            message = message[:self.MAX_MESSAGE] + f"... (message cut, {len(message)} characters)"
        if hint is not None and len(str(hint)) > self.MAX_MESSAGE:
            hint = str(hint)[:self.MAX_MESSAGE] + "..."
        super().__init__(message)
        self.message = message
        self.node = node
        self.pointer = pointer
        self.hint = hint

    def __str__(self) -> str:
        parts = []
        if self.node is not None:
            parts.append(f"node {self.node!r}")
        if self.pointer is not None:
            parts.append(f"at {self.pointer}")
        where = (" (" + ", ".join(parts) + ")") if parts else ""
        hint = f"\n  hint: {self.hint}" if self.hint else ""
        return f"{self.message}{where}{hint}"

    def as_dict(self) -> dict:
        return {"message": self.message, "node": self.node, "pointer": self.pointer, "hint": self.hint}


class GraphError(UserError):
    """The graph file is malformed or invalid (validation errors)."""


class ValidationErrors(GraphError):
    """Several validation errors collected at once."""

    def __init__(self, errors: list[UserError]):
        self.errors = list(errors)
        super().__init__(f"{len(self.errors)} validation error(s)")

    def __str__(self) -> str:
        return "\n".join(f"error: {e}" for e in self.errors)


class NodeError(UserError):
    """Raised by a node for an expected failure: bad input, loads not in equilibrium, divergence.

    ``param`` or ``input`` names the offending parameter or input port; the engine turns it into
    a JSON pointer such as ``/nodes/<id>/params/<param>``.
    """

    exit_code = 3

    def __init__(self, message: str, *, param: str | None = None, input: str | None = None, hint: str | None = None):
        super().__init__(message, hint=hint)
        self.param = param
        self.input = input


class CacheError(UserError):
    """A cache problem that cannot be recovered by recomputing."""


class Cancelled(UserError):
    exit_code = 130


class InternalNodeError(Exception):
    """A node raised something other than NodeError (a bug in the node). Exit code 1.

    ``traceback_path`` is where the full traceback was written."""

    exit_code = 1

    def __init__(self, node: str, type_id: str, summary: str, traceback_path: str | None, traceback_text: str = ""):
        super().__init__(f"internal error in node {node!r} ({type_id}): {summary}")
        self.node = node
        self.type_id = type_id
        self.summary = summary
        self.traceback_path = traceback_path
        self.traceback_text = traceback_text

    def as_dict(self) -> dict:
        return {"message": str(self), "node": self.node, "internal": True, "traceback": self.traceback_path}
