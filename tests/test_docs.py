"""The generated node reference (docs/nodes/) is current, and the generator renders what a node declares."""
import os
import subprocess
import sys
from pathlib import Path

from nodegraph.docgen import GENERATED_MARK, index_page, node_page, render_pages, write_pages
from nodegraph.node import Input, Node, Output, Param
from nodegraph.registry import Registry
from nodegraph.types import TYPES, register_record

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs" / "nodes"
REGENERATE = "run `.venv/bin/nodegraph nodes --markdown --out docs/nodes`"


def _generate(tmp_path) -> Path:
    """The documented command, in a clean process (no extra node modules from the environment)."""
    env = {k: v for k, v in os.environ.items() if k != "NODEGRAPH_MODULES"}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    out = tmp_path / "nodes"
    proc = subprocess.run([sys.executable, "-m", "nodegraph.cli", "nodes", "--markdown", "--out", str(out)],
                          env=env, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return out


def test_docs_nodes_is_current(tmp_path):
    fresh = _generate(tmp_path)
    want = {p.name: p.read_text(encoding="utf-8") for p in fresh.glob("*.md")}
    have = {p.name: p.read_text(encoding="utf-8") for p in DOCS.glob("*.md")} if DOCS.is_dir() else {}
    assert "README.md" in want and len(want) > 1
    missing, stale = sorted(set(want) - set(have)), sorted(set(have) - set(want))
    assert not missing and not stale, f"docs/nodes/: missing {missing}, stale {stale}; {REGENERATE}"
    differ = sorted(n for n in want if want[n] != have[n])
    assert not differ, f"docs/nodes/ is out of date ({', '.join(differ)}); {REGENERATE}"


def test_every_declared_name_is_on_its_page():
    """Each page holds every port, every parameter and every record field of its port types."""
    from nodegraph.registry import default_registry

    classes = default_registry().types()
    pages = render_pages(classes, TYPES)
    assert set(pages) == {f"{t}.md" for t in classes} | {"README.md"}
    for t, cls in classes.items():
        page = pages[f"{t}.md"]
        for name in list(cls.inputs) + list(cls.outputs) + list(cls.params):
            assert f"| `{name}` |" in page, (t, name)
        for port in list(cls.inputs.values()) + list(cls.outputs.values()):
            for field in TYPES[port.type].fields:
                assert f"| `{field}` |" in page, (t, port.type, field)
        assert f"[{t}]({t}.md)" in pages["README.md"]


class _Demo(Node):
    type_id = "DocDemo"
    version = 7
    doc = """Scale a value.

    Second paragraph: x | y."""
    inputs = {"x": Input("DocDemoRecord", doc="the value"), "o": Input("float", doc="offset", required=False)}
    outputs = {"y": Output("float", doc="scaled value")}
    params = {
        "factor_m": Param("float", default=2.5, unit="m", min=0.0, max=10.0, doc="a length | with a pipe"),
        "mode": Param("str", default="fast", choices=("fast", "exact"), doc="how"),
        "need": Param("int", doc="required one"),
        "maybe": Param("array", default=None, unit="N", doc="optional"),
    }


def test_page_rows_render_the_declaration():
    register_record("DocDemoRecord", "A demo record.", {"a": "(n,) float64, m: lengths", "b": "int: count"})
    page = node_page(dict(_Demo.describe(), pure=False, module="tests.test_docs"), TYPES)
    assert page.startswith(GENERATED_MARK + "\n")
    assert "# DocDemo\n" in page and "version 7; impure" in page
    assert "Scale a value.\n\nSecond paragraph: x | y." in page  # doc string dedented, paragraphs kept
    assert "| `x` | [DocDemoRecord](#type-docdemorecord) | yes | the value |" in page
    assert "| `o` | [float](#type-float) | no | offset |" in page
    assert "| `y` | [float](#type-float) | scaled value |" in page
    assert "| `factor_m` | float | `2.5` | [0.0, 10.0] | m | a length \\| with a pipe |" in page
    assert '| `mode` | str | `"fast"` | `"fast"`, `"exact"` | — | how |' in page
    assert "| `need` | int | **required** | — | — | required one |" in page
    assert "| `maybe` | array | optional (absent) | — | N | optional |" in page
    assert "| `a` | (n,) float64, m: lengths |" in page and "| `b` | int: count |" in page
    assert page.count('<a id="type-float"></a>') == 1  # a type used twice is described once
    idx = index_page([_Demo.describe()])
    assert "| [DocDemo](DocDemo.md) | 7 | x, o | y | Scale a value. |" in idx


def test_text_renders_as_written():
    """Markdown specials in docs are escaped (N*m would start emphasis, <x> a tag), code spans kept."""
    desc = {"type": "T", "version": 1, "doc": "load rho*h*g in N*m; <grad_j, x> = `a*b <c>`", "inputs": {},
            "outputs": {}, "params": {"p": Param("float", default=1.0, doc="x|y in N*m", choices=None).describe()}}
    page = node_page(desc, TYPES)
    assert "load rho\\*h\\*g in N\\*m; \\<grad_j, x> = `a*b <c>`" in page
    assert "| x\\|y in N\\*m |" in page
    assert "| [T](T.md) | 1 | — | — | load rho\\*h\\*g in N\\*m; \\<grad_j, x> = `a*b <c>` |" in index_page([desc])


def test_write_pages_replaces_only_generated_files(tmp_path):
    reg = Registry(discover=False)
    reg.register(_Demo)
    register_record("DocDemoRecord", "A demo record.", {"a": "(n,) float64, m: lengths"})
    (tmp_path / "Gone.md").write_text(GENERATED_MARK + "\n# Gone\n")
    (tmp_path / "notes.md").write_text("# my notes\n")
    write_pages(render_pages(reg.types(), TYPES), tmp_path)
    assert sorted(p.name for p in tmp_path.glob("*.md")) == ["DocDemo.md", "README.md", "notes.md"]
    assert (tmp_path / "notes.md").read_text() == "# my notes\n"
