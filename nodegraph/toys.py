"""Tiny node types for engine tests, examples and benchmarks. Not part of the catalogue: register them
explicitly, e.g. ``Registry(discover=False).load_module("nodegraph.toys")``."""
from __future__ import annotations

import time

import numpy as np

from .errors import NodeError
from .node import Input, Node, Output, Param

#: a counter of run() calls per type, for tests (per process)
CALLS: dict[str, int] = {}


def _count(name: str) -> None:
    CALLS[name] = CALLS.get(name, 0) + 1


class Source(Node):
    type_id = "toy.Source"
    version = 1
    doc = "An array 0..n-1 times scale."
    params = {"n": Param("int", default=10, min=1, max=10**8, doc="length"),
              "scale": Param("float", default=1.0, unit="1", doc="factor"),
              "sleep": Param("float", default=0.0, min=0.0, unit="s", doc="pretend to work this long")}
    outputs = {"values": Output("array", doc="the array"), "count": Output("int", doc="n")}

    def run(self, ctx, n, scale, sleep):
        _count(self.type_id)
        if sleep:
            time.sleep(sleep)
        return {"values": np.arange(n, dtype=np.float64) * scale, "count": n}, {"n": n}


class Scale(Node):
    type_id = "toy.Scale"
    version = 1
    doc = "Multiply an array by a factor."
    inputs = {"x": Input("array", doc="values")}
    outputs = {"y": Output("array", doc="scaled values")}
    params = {"factor": Param("float", default=2.0, min=-1e6, max=1e6, doc="multiplier"),
              "sleep": Param("float", default=0.0, min=0.0, unit="s")}

    def run(self, ctx, x, factor, sleep):
        _count(self.type_id)
        for i in range(3):
            ctx.check_cancelled()
            ctx.progress(f"step {i}", residual=10.0 ** -i)
            if sleep:
                time.sleep(sleep / 3)
        return {"y": x * factor}, {"factor": factor}


class Sum(Node):
    type_id = "toy.Sum"
    version = 1
    doc = "Sum of an array, plus an optional offset array's sum."
    inputs = {"x": Input("array"), "offset": Input("array", required=False)}
    outputs = {"total": Output("float"), "stats": Output("json")}
    params = {"mode": Param("str", default="sum", choices=("sum", "mean"))}

    def run(self, ctx, x, offset, mode):
        _count(self.type_id)
        v = float(x.sum() if mode == "sum" else x.mean())
        if offset is not None:
            v += float(offset.sum())
        return {"total": v, "stats": {"len": int(x.size), "mode": mode}}, {"total": v, "len": int(x.size)}


class Sign(Node):
    """Output depends only on the sign of the input: for early-cutoff tests."""

    type_id = "toy.Sign"
    version = 1
    inputs = {"x": Input("float")}
    outputs = {"positive": Output("bool")}

    def run(self, ctx, x):
        _count(self.type_id)
        return {"positive": bool(x > 0)}, {}


class Describe(Node):
    type_id = "toy.Describe"
    version = 1
    inputs = {"flag": Input("bool")}
    outputs = {"text": Output("str")}
    params = {}

    def run(self, ctx, flag):
        _count(self.type_id)
        return {"text": "positive" if flag else "not positive"}, {}


class Fail(Node):
    type_id = "toy.Fail"
    version = 1
    inputs = {"x": Input("array", required=False)}
    outputs = {"y": Output("array")}
    params = {"how": Param("str", default="node_error", choices=("node_error", "bug", "none"))}

    def run(self, ctx, x, how):
        _count(self.type_id)
        if how == "node_error":
            raise NodeError("the toy failed on purpose", param="how")
        if how == "bug":
            return {"y": 1 / 0}, {}
        return {"y": np.zeros(1) if x is None else x}, {}


class Clock(Node):
    type_id = "toy.Clock"
    version = 1
    pure = False
    outputs = {"t": Output("float")}

    def run(self, ctx):
        _count(self.type_id)
        return {"t": time.time()}, {}


class MakeFile(Node):
    type_id = "toy.MakeFile"
    version = 1
    inputs = {"text": Input("str")}
    outputs = {"file": Output("File")}
    params = {"name": Param("str", default="hello.usda"), "media_type": Param("str", default="model/vnd.usd")}

    def run(self, ctx, text, name, media_type):
        _count(self.type_id)
        data = np.frombuffer(("#usda 1.0\n# " + text + "\n").encode(), dtype=np.uint8).copy()
        return {"file": {"name": name, "data": data, "media_type": media_type}}, {"bytes": int(data.size)}


class Smooth(Node):
    """Real CPU work for benchmarks: Laplacian smoothing of the z coordinate of any record with V, F."""

    type_id = "toy.Smooth"
    version = 1
    inputs = {"mesh": Input("any", doc="a record with V (n,3) and F (m,3)")}
    outputs = {"z": Output("array", doc="smoothed heights")}
    params = {"iterations": Param("int", default=100, min=0, max=100000),
              "weight": Param("float", default=0.5, min=0.0, max=1.0),
              "bump": Param("float", default=1.0, doc="initial height bump at the centre")}

    def run(self, ctx, mesh, iterations, weight, bump):
        import scipy.sparse as sp

        _count(self.type_id)
        V, F = np.asarray(mesh["V"], float), np.asarray(mesh["F"], np.int64)
        n = len(V)
        i = np.concatenate([F[:, 0], F[:, 1], F[:, 2], F[:, 1], F[:, 2], F[:, 0]])
        j = np.concatenate([F[:, 1], F[:, 2], F[:, 0], F[:, 0], F[:, 1], F[:, 2]])
        A = sp.csr_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
        A.data[:] = 1.0
        deg = np.asarray(A.sum(axis=1)).ravel()
        P = sp.diags(1.0 / np.maximum(deg, 1)) @ A
        c = V[:, :2].mean(axis=0)
        r2 = ((V[:, :2] - c) ** 2).sum(axis=1)
        z = bump * np.exp(-r2 / max(r2.mean(), 1e-12))
        for it in range(iterations):
            z = (1 - weight) * z + weight * (P @ z)
            if it % 50 == 0:
                ctx.check_cancelled()
                ctx.progress(f"iteration {it}", max_z=float(z.max()))
        return {"z": z}, {"max_z": float(z.max()), "mean_z": float(z.mean()), "vertices": int(n)}
