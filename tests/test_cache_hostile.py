"""The cache never reaches outside its folder, keys on the node's code and backend, prunes, and shares."""
import importlib
import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import NODEGRAPH_EXE

import nodegraph
from nodegraph import fingerprint
from nodegraph.cache import DiskStore, Store, entry_checksum, memory_for, npz_bytes
from nodegraph.errors import CacheError


def graph(n=50):
    return {"format": "nodegraph", "format_version": 1, "name": "toy",
            "nodes": {"src": {"type": "toy.Source", "params": {"n": n}},
                      "sc": {"type": "toy.Scale", "inputs": {"x": {"from": "src.values"}}},
                      "sum": {"type": "toy.Sum", "inputs": {"x": {"from": "sc.y"}}}},
            "outputs": {"total": "sum.total", "arr": "sc.y"}}


def run(tmp_path, reg, g=None, **kw):
    memory_for(tmp_path / "cache").clear()  # every run reads the disk, as a new process would
    return nodegraph.run(g or graph(), registry=reg, cache_dir=tmp_path / "cache", **kw)


def forge(store: DiskStore, key: str, mutate) -> None:
    """Rewrite an entry with ``mutate(doc)`` applied and a *valid* checksum (what a writer of the folder can do)."""
    p = store.entry_path(key)
    doc = json.loads(p.read_text())
    mutate(doc)
    body = {k: v for k, v in doc.items() if k != "checksum"}
    doc["checksum"] = entry_checksum(body)
    p.write_text(json.dumps(doc))


def test_blob_name_with_dotdot_never_reads_or_unlinks_outside(tmp_path, toy_registry):
    r = run(tmp_path, toy_registry)
    key = r.report["nodes"]["sc"]["key"]
    victim = tmp_path / "victim.npz"
    data = npz_bytes({"value": np.arange(50.0) * 2})
    victim.write_bytes(data)
    import hashlib

    def evil(doc):
        doc["outputs"]["y"]["blob"] = "../../../victim"
        doc["outputs"]["y"]["blob_size"] = len(data)
    forge(DiskStore(tmp_path / "cache"), key, evil)
    r2 = run(tmp_path, toy_registry)
    assert r2.report["nodes"]["sc"]["cache"] == "miss"
    assert any("invalid blob" in w for w in r2.report["warnings"])
    assert victim.read_bytes() == data and hashlib.sha256(data).hexdigest()  # still there, untouched
    with pytest.raises(ValueError, match="not a SHA-256"):
        DiskStore(tmp_path / "cache").blob_path("../../../victim")


def test_symlinked_blobs_folder_is_refused(tmp_path, toy_registry):
    cache = tmp_path / "cache"
    outside = tmp_path / "outside"
    outside.mkdir()
    cache.mkdir()
    os.symlink(outside, cache / "blobs")
    with pytest.raises(CacheError, match="symbolic link") as e:
        run(tmp_path, toy_registry)
    assert e.value.exit_code == 2
    assert os.listdir(outside) == []
    # a symlinked two-letter folder inside blobs/ is refused as well, when it is reached
    os.unlink(cache / "blobs")
    run(tmp_path, toy_registry)
    sub = next((cache / "blobs").iterdir())
    os.rename(sub, outside / sub.name)
    os.symlink(outside / sub.name, sub)
    with pytest.raises(CacheError, match="symbolic link"):
        run(tmp_path, toy_registry)


def test_entry_file_that_is_a_symlink_is_not_followed(tmp_path, toy_registry):
    r = run(tmp_path, toy_registry)
    store = DiskStore(tmp_path / "cache")
    p = store.entry_path(r.report["nodes"]["sum"]["key"])
    target = tmp_path / "elsewhere.json"
    target.write_bytes(p.read_bytes())
    p.unlink()
    os.symlink(target, p)
    r2 = run(tmp_path, toy_registry)
    assert r2.report["nodes"]["sum"]["cache"] == "miss" and target.exists()


MOD_V1 = '''
from nodegraph.node import Node, Output
from {pkg}.helper import factor


class Node1(Node):
    type_id = "fp.Node1"
    outputs = {{"v": Output("float")}}

    def run(self, ctx):
        return {{"v": factor()}}, {{}}
'''


def test_code_change_in_an_imported_module_changes_the_key(tmp_path, monkeypatch):
    pkg = "fp_pkg_" + str(os.getpid())
    d = tmp_path / "src" / pkg
    d.mkdir(parents=True)
    (d / "__init__.py").write_text("")
    (d / "node.py").write_text(MOD_V1.format(pkg=pkg))
    helper = d / "helper.py"
    helper.write_text('"""Helper."""\ndef factor():\n    """2."""\n    return 2.0\n')
    monkeypatch.syspath_prepend(str(tmp_path / "src"))
    g = {"format": "nodegraph", "format_version": 1, "name": "fp", "nodes": {"n": {"type": "fp.Node1"}},
         "outputs": {"v": "n.v"}}

    def once():
        for m in [k for k in sys.modules if k.startswith(pkg)]:
            del sys.modules[m]
        importlib.invalidate_caches()
        reg = nodegraph.Registry(discover=False)
        reg.load_module(f"{pkg}.node")
        return run(tmp_path, reg, g)

    r1 = once()
    assert r1.outputs["v"] == 2.0 and r1.report["nodes"]["n"]["cache"] == "miss"
    assert set(fingerprint.code_modules(sys.modules[f"{pkg}.node"].Node1)) == {pkg, f"{pkg}.node", f"{pkg}.helper"}
    r2 = once()
    assert r2.report["nodes"]["n"]["cache"] == "hit"
    # comments, the text of docstrings and moved lines change nothing
    helper.write_text('"""Helpers."""\n\n\n# the factor\ndef factor():\n    """Two."""\n    return 2.0\n')
    r3 = once()
    n1, n3 = r1.report["nodes"]["n"], r3.report["nodes"]["n"]
    assert n3["cache"] == "hit" and n3["key"] == n1["key"]
    # a code change in the helper (the node's version unchanged): a miss and the new value
    helper.write_text('"""Helper."""\ndef factor():\n    """2."""\n    return 3.0\n')
    os.utime(helper, ns=(time.time_ns() + 10**9,) * 2)
    r4 = once()
    assert r4.report["nodes"]["n"]["cache"] == "miss" and r4.outputs["v"] == 3.0


def test_environment_fingerprint_enters_the_key(tmp_path, toy_registry):
    backend = {"name": "cholmod"}
    fingerprint.register_environment("test_backend", lambda: backend["name"], used_by=("nodegraph.toys",))
    try:
        k1 = run(tmp_path, toy_registry).report["nodes"]["sc"]["key"]
        backend["name"] = "splu"
        fingerprint.clear_caches()  # a new process, on a machine without CHOLMOD
        r = run(tmp_path, toy_registry)
        assert r.report["nodes"]["sc"]["key"] != k1 and r.report["nodes"]["sc"]["cache"] == "miss"
        # a registration for other modules leaves these keys alone
        fingerprint.register_environment("test_backend", lambda: "other", used_by=("nodes.solver.linalg",))
        assert fingerprint.environment_fingerprint(toy_registry.get("toy.Scale")).get("test_backend") is None
    finally:
        fingerprint._ENV.pop("test_backend", None)
        fingerprint.clear_caches()


def test_library_registers_the_sparse_backend():
    from nodes.solver import linalg

    fp = fingerprint.environment_fingerprint(nodegraph.registry.default_registry().get("FEMCheck"))
    assert fp["sparse_backend"].startswith("cholmod" if linalg.cholmod_available() else "splu")


def _blobs(cache):
    return sorted(p.name[:-4] for p in (cache / "blobs").rglob("*.npz"))


def _referenced(cache):
    out = set()
    for p in (cache / "entries").rglob("*.json"):
        out |= {o["blob"] for o in json.loads(p.read_text())["outputs"].values() if o["blob"]}
    return out


def test_discard_leaves_no_orphan_blobs(tmp_path, toy_registry):
    r = run(tmp_path, toy_registry)
    cache = tmp_path / "cache"
    store = DiskStore(cache)
    key = r.report["nodes"]["sc"]["key"]
    assert set(_blobs(cache)) == _referenced(cache) and len(_blobs(cache)) == 2
    store.discard(key)
    assert set(_blobs(cache)) == _referenced(cache) and len(_blobs(cache)) == 1
    # a blob shared with another entry stays
    r = run(tmp_path, toy_registry, g=graph(7))
    r = run(tmp_path, toy_registry)
    shared = json.loads(store.entry_path(r.report["nodes"]["src"]["key"]).read_text())["outputs"]["values"]["blob"]
    other = r.report["nodes"]["src"]["key"]
    forge(store, r.report["nodes"]["sum"]["key"], lambda d: d["outputs"]["total"].update(blob=shared))
    store.discard(other)
    assert shared in _blobs(cache)


def test_prune_lru_size_age_and_orphans(tmp_path, toy_registry):
    cache = tmp_path / "cache"
    store = DiskStore(cache)
    for n in (1000, 2000, 3000):
        run(tmp_path, toy_registry, g=graph(n))
    entries = sorted((cache / "entries").rglob("*.json"))
    assert len(entries) == 9
    old = time.time() - 30 * 86400
    for i, p in enumerate(entries):
        os.utime(p, (old + i, old + i))
    run(tmp_path, toy_registry, g=graph(3000))  # every n=3000 entry is touched: most recently used
    orphan = cache / "blobs" / "ab" / ("ab" + "0" * 62 + ".npz")
    orphan.parent.mkdir(exist_ok=True)
    orphan.write_bytes(b"x")
    os.utime(orphan, (old, old))
    tmp = cache / "blobs" / "ab" / ".tmp-zzz"
    tmp.write_bytes(b"half")
    os.utime(tmp, (old, old))
    info = store.prune(older_than_s=7 * 86400)
    assert info["removed_entries"] == 6 and info["removed_blobs"] >= 1 and not orphan.exists() and not tmp.exists()
    assert set(_blobs(cache)) == _referenced(cache)
    r = run(tmp_path, toy_registry, g=graph(3000))
    assert set(n["cache"] for n in r.report["nodes"].values()) == {"hit"}
    # size bound: keep the most recently used until under the bound
    for n in (1000, 2000):
        run(tmp_path, toy_registry, g=graph(n))
        time.sleep(0.02)
    size = store.prune()["bytes"]
    info = store.prune(max_bytes=size // 2)
    assert info["bytes"] <= size // 2 and info["entries"] >= 1
    assert set(_blobs(cache)) == _referenced(cache)
    r = run(tmp_path, toy_registry, g=graph(2000))  # the last used survives
    assert r.report["nodes"]["sum"]["cache"] == "hit"


def test_cli_cache_prune(tmp_path, cli_env):
    g = tmp_path / "g.json"
    g.write_text(json.dumps({"format": "nodegraph", "format_version": 1, "name": "t",
                             "nodes": {"s": {"type": "toy.Source", "params": {"n": 100000}}},
                             "outputs": {"v": "s.values"}}))
    subprocess.run(NODEGRAPH_EXE + ["run", str(g), "--out", str(tmp_path / "o"), "-q"], env=cli_env, check=True)
    r = subprocess.run(NODEGRAPH_EXE + ["cache", "prune", "--max-size", "1K", "--json"], env=cli_env,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["removed_entries"] == 1 and info["bytes"] <= 1024 and info["bytes_freed"] > 800000
    r = subprocess.run(NODEGRAPH_EXE + ["cache", "prune", "--max-size", "lots"], env=cli_env,
                       capture_output=True, text=True)
    assert r.returncode == 2 and "--max-size" in r.stderr


def test_stale_temp_files_cleaned_on_start(tmp_path, toy_registry):
    cache = tmp_path / "cache"
    run(tmp_path, toy_registry)
    d = next((cache / "entries").iterdir())
    stale, young = d / ".tmp-stale", d / ".tmp-young"
    stale.write_bytes(b"x")
    young.write_bytes(b"y")
    old = time.time() - 3600
    os.utime(stale, (old, old))
    trash = cache / ".trash-blobs-1-2"
    trash.mkdir()
    os.utime(trash, (old, old))
    (cache / ".last-clean").unlink(missing_ok=True)
    nodegraph.cache._CLEANED.clear()
    Store.open(cache)
    assert not stale.exists() and young.exists() and not trash.exists()


def test_cache_files_honour_the_umask(tmp_path, toy_registry):
    old = os.umask(0o002)
    try:
        nodegraph.cache._UMASK = None
        run(tmp_path, toy_registry)
    finally:
        os.umask(old)
        nodegraph.cache._UMASK = None
    files = list((tmp_path / "cache" / "entries").rglob("*.json")) + list((tmp_path / "cache" / "blobs").rglob("*.npz"))
    assert files and all(p.stat().st_mode & 0o777 == 0o664 for p in files)


def test_keyed_checksum_rejects_unkeyed_entries(tmp_path, toy_registry, monkeypatch):
    r = run(tmp_path, toy_registry)  # written without a secret
    monkeypatch.setenv("NODEGRAPH_CACHE_SECRET", "team-secret")
    r2 = run(tmp_path, toy_registry)
    assert set(n["cache"] for n in r2.report["nodes"].values()) == {"miss"}
    p = DiskStore(tmp_path / "cache").entry_path(r.report["nodes"]["sum"]["key"])
    assert json.loads(p.read_text())["checksum"].startswith("hmac-sha256:")
    r3 = run(tmp_path, toy_registry)
    assert set(n["cache"] for n in r3.report["nodes"].values()) == {"hit"}
    monkeypatch.setenv("NODEGRAPH_CACHE_SECRET", "another")
    assert run(tmp_path, toy_registry).report["nodes"]["sum"]["cache"] == "miss"


def test_code_fingerprint_is_the_same_in_every_process(tmp_path):
    """marshal bytes depend on reference counts and frozensets on the hash seed: neither may leak in."""
    code = ("import sys; {pre}from nodegraph import fingerprint, toys; "
            "print(fingerprint.code_fingerprint(toys.Source))")
    outs = set()
    for seed, pre in (("1", ""), ("2", "import nodegraph.cli, nodegraph.sweep; "), ("3", "import numpy; ")):
        env = dict(os.environ, PYTHONHASHSEED=seed)
        r = subprocess.run([sys.executable, "-c", code.format(pre=pre)], env=env, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        outs.add(r.stdout.strip())
    assert len(outs) == 1 and len(outs.pop()) == 64
