"""List the functions that are too long or too complex: every function and method over ``--max-lines`` lines
or above cyclomatic complexity ``--max-cc``, largest first; exit 1 if there is any.

    python scripts/complexity.py [--max-lines 120] [--max-cc 30] [--top N] [PATH ...]

PATH is a file or a folder (searched for ``*.py``; default: nodegraph, nodes, viewer). A function's length is
the number of source lines from its ``def`` to its last line (a nested function counts in its parent's
length, and is listed on its own as well). Its cyclomatic complexity is 1 plus one for each decision point
in its body, not counting nested functions and classes: ``if``/``elif``, conditional expressions, ``for``,
``while`` (and their ``else``), each ``except`` and a ``try``'s ``else``, each extra operand of ``and``/``or``,
each ``for`` and ``if`` of a comprehension, each ``assert`` (one, whatever its condition) and each ``case``
of a ``match`` but a catch-all one.
These are the rules of radon's ``cc`` command, so the figures agree with ``radon cc -s``.
``--top N`` also prints the N largest functions by each measure, over the limits or not.
"""
from __future__ import annotations

import argparse
import ast
import sys
from dataclasses import dataclass
from pathlib import Path

DEFAULT_PATHS = ("nodegraph", "nodes", "viewer")
_FUNCTIONS = (ast.FunctionDef, ast.AsyncFunctionDef)
_SCOPES = (*_FUNCTIONS, ast.ClassDef)


@dataclass(frozen=True)
class Function:
    path: str
    line: int
    name: str  # qualified: Class.method, outer.inner
    lines: int
    cc: int

    def __str__(self) -> str:
        return f"{self.path}:{self.line} {self.name}: {self.lines} lines, complexity {self.cc}"


def _decisions(node: ast.AST) -> int:
    """The decision points ``node`` itself adds (not those of its children)."""
    if isinstance(node, (ast.If, ast.IfExp)):
        return 1
    if isinstance(node, (ast.For, ast.AsyncFor, ast.While)):
        return 1 + bool(node.orelse)
    if isinstance(node, ast.Try):
        return len(node.handlers) + bool(node.orelse)
    if isinstance(node, ast.BoolOp):
        return len(node.values) - 1
    if isinstance(node, ast.comprehension):
        return 1 + len(node.ifs)
    if isinstance(node, ast.Match):  # a catch-all case (``case _``, ``case name``) is the match's "else"
        catch_all = any(isinstance(c.pattern, ast.MatchAs) and c.pattern.pattern is None for c in node.cases)
        return max(0, len(node.cases) - catch_all)
    return 0


def complexity(func: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """Cyclomatic complexity of ``func``'s body; nested functions and classes are measured on their own."""
    cc = 1
    stack = list(func.body)  # not its decorators, default values or annotations
    while stack:
        node = stack.pop()
        if isinstance(node, _SCOPES):
            continue
        if isinstance(node, ast.Assert):  # one, whatever its condition holds
            cc += 1
            continue
        cc += _decisions(node)
        stack.extend(ast.iter_child_nodes(node))
    return cc


def functions(path: Path) -> list[Function]:
    """Every function and method of the file ``path``, nested ones included."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out: list[Function] = []

    def walk(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, _FUNCTIONS):
                name = prefix + child.name
                out.append(Function(str(path), child.lineno, name, child.end_lineno - child.lineno + 1,
                                    complexity(child)))
                walk(child, name + ".")
            elif isinstance(child, ast.ClassDef):
                walk(child, prefix + child.name + ".")
            else:
                walk(child, prefix)

    walk(tree, "")
    return out


def python_files(paths) -> list[Path]:
    files: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            files.extend(sorted(f for f in p.rglob("*.py") if not any(part.startswith(".") for part in f.parts)))
        elif p.suffix == ".py":
            files.append(p)
        else:
            raise SystemExit(f"complexity.py: {p} is neither a folder nor a .py file")
    return files


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("paths", nargs="*", metavar="PATH", default=list(DEFAULT_PATHS))
    ap.add_argument("--max-lines", type=int, default=120, help="longest function allowed, in lines (default 120)")
    ap.add_argument("--max-cc", type=int, default=30, help="highest cyclomatic complexity allowed (default 30)")
    ap.add_argument("--top", type=int, default=0, metavar="N", help="also list the N largest by each measure")
    args = ap.parse_args(argv)
    files = python_files(args.paths)
    found = [f for path in files for f in functions(path)]
    for key, label in ((lambda f: f.lines, "lines"), (lambda f: f.cc, "complexity")):
        if args.top:
            print(f"largest by {label}:")
            for f in sorted(found, key=key, reverse=True)[:args.top]:
                print(f"  {f}")
    over = sorted((f for f in found if f.lines > args.max_lines or f.cc > args.max_cc),
                  key=lambda f: (f.cc, f.lines), reverse=True)
    for f in over:
        print(f"over the limits: {f}")
    print(f"{len(found)} functions in {len(files)} files; {len(over)} over "
          f"{args.max_lines} lines or complexity {args.max_cc}")
    return 1 if over else 0


if __name__ == "__main__":
    sys.exit(main())
