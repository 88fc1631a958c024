"""Options dataclasses (nodegraph/options.py): one declaration per parameter, bound to ``run`` as ``opts``."""
from __future__ import annotations

from dataclasses import FrozenInstanceError, dataclass, field

import pytest

from nodegraph.errors import ValidationErrors
from nodegraph.node import Input, Node, Output, Param
from nodegraph.options import declare_params, make_options, option
from nodegraph.testing import run_node
from nodes.airy import AiryStrip, AiryStripOptions
from nodes.quad.node import CrossField, QuadExtract


@dataclass(frozen=True)
class ScaleOptions:
    factor: float = option(unit="1", min=0.0, doc="multiplier (required)")
    offset: float | None = option(None, unit="m", doc="added after scaling, optional")
    labels: list = option([], type="array", doc="a mutable default")
    mode: str = option("plain", choices=("plain", "abs"), doc="how to scale")
    steps: int = option(3, min=1, max=10, unit="1", doc="repeats")


class Scale(Node):
    type_id = "ScaleWithOptions"
    inputs = {"x": Input("float", doc="value")}
    outputs = {"y": Output("float", doc="scaled value")}
    options = ScaleOptions

    def run(self, ctx, x, opts):
        y = x * opts.factor * opts.steps
        y = abs(y) if opts.mode == "abs" else y
        return {"y": y + (opts.offset or 0.0)}, {"labels": list(opts.labels)}


def test_params_generated_from_the_fields():
    p = Scale.params
    assert list(p) == ["factor", "offset", "labels", "mode", "steps"]
    assert p["factor"] == Param("float", unit="1", min=0.0, doc="multiplier (required)") and p["factor"].required
    assert p["offset"].type == "float" and p["offset"].default is None and not p["offset"].required
    assert p["labels"].type == "array" and p["labels"].default == []
    assert p["mode"].choices == ("plain", "abs") and p["mode"].type == "str"
    assert p["steps"] == Param("int", default=3, unit="1", min=1, max=10, doc="repeats")


def test_run_receives_one_frozen_options_instance():
    out, metrics = run_node(Scale, {"x": -2.0}, {"factor": 1.5, "mode": "abs", "steps": 2, "offset": 0.5})
    assert out["y"] == pytest.approx(abs(-2.0 * 1.5 * 2) + 0.5)
    out, _ = run_node(Scale, {"x": -2.0}, {"factor": 1.5})  # defaults filled in by the engine's resolution
    assert out["y"] == pytest.approx(-2.0 * 1.5 * 3)
    opts = make_options(ScaleOptions, {"factor": 1.0, "offset": None, "labels": [], "mode": "plain", "steps": 1})
    with pytest.raises(FrozenInstanceError):
        opts.factor = 2.0


def test_engine_validation_applies_to_generated_params():
    with pytest.raises(ValidationErrors) as e:
        run_node(Scale, {"x": 1.0}, {"factor": -1.0, "steps": 11, "mode": "square"})
    text = str(e.value)
    for name in ("factor", "steps", "mode"):
        assert name in text
    with pytest.raises(ValidationErrors, match="factor"):
        run_node(Scale, {"x": 1.0}, {})  # required


def test_mutable_default_is_copied_per_instance():
    a, b = ScaleOptions(factor=1.0), ScaleOptions(factor=1.0)
    a.labels.append("x")
    assert b.labels == [] and Scale.params["labels"].default == []


def test_declaration_errors():
    @dataclass(frozen=True)
    class NoType:
        thing: object = option(1)

    with pytest.raises(TypeError, match="type="):
        declare_params(NoType)

    @dataclass(frozen=True)
    class PlainField:
        x: float = field(default=1.0)

    with pytest.raises(TypeError, match="option"):
        declare_params(PlainField)

    with pytest.raises(TypeError, match="both 'options' and 'params'"):
        class Both(Node):  # noqa: F841 - the class statement itself must fail
            type_id = "Both"
            options = ScaleOptions
            params = {"factor": Param("float")}

    with pytest.raises(TypeError, match="unknown options"):
        make_options(ScaleOptions, {"factor": 1.0, "nope": 2})
    with pytest.raises(TypeError, match="missing options"):
        make_options(ScaleOptions, {"offset": 1.0})


def test_paper_nodes_declare_each_parameter_once():
    """The converted nodes' params are exactly their options' fields, and their numeric functions take the
    same options class (so a default lives in one place)."""
    import inspect

    from nodes.airy import airy_strip
    from nodes.quad.crossfield import cross_field
    from nodes.quad.quadmesh import quad_extract

    for node, fn in ((AiryStrip, airy_strip), (CrossField, cross_field), (QuadExtract, quad_extract)):
        assert node.options is not None
        assert list(node.params) == list(declare_params(node.options))
        sig = inspect.signature(fn)
        assert "opts" in sig.parameters
        assert not set(node.params) & set(sig.parameters), f"{fn.__name__} repeats a parameter as an argument"
    assert AiryStripOptions().rel_tol == AiryStrip.params["rel_tol"].default == 1e-6


def test_record_outputs_must_carry_their_required_fields():
    """A record port type's declared fields are checked on every node output; "optional" ones may be absent."""
    from nodegraph.types import register_record

    register_record("test.OptRec", "a record for this test", {"a": "(n,) float64", "b": "optional: float"})

    class Make(Node):
        type_id = "test.MakeOptRec"
        outputs = {"rec": Output("test.OptRec", doc="the record")}
        params = {"with_a": Param("bool", default=True, doc="emit the required field")}

        def run(self, ctx, with_a):
            import numpy as np

            return {"rec": {"a": np.zeros(2)} if with_a else {"b": 1.0}}, {}

    out, _ = run_node(Make, {}, {})
    assert set(out["rec"]) == {"a"}
    with pytest.raises(RuntimeError, match="lacks its required field.*'a'"):
        run_node(Make, {}, {"with_a": False})
