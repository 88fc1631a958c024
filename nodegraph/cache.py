"""Result cache: a bounded in-memory store in front of a content-addressed disk store.

Disk layout (``<root>`` = ``--cache-dir``, else ``$NODEGRAPH_CACHE_DIR``, else
``$XDG_CACHE_HOME/nodegraph``, else ``~/.cache/nodegraph``)::

    <root>/entries/<k[:2]>/<key>.json    metadata of one node result: output types, digests, codec meta,
                                         metrics, the blob each output's arrays live in, and a checksum
    <root>/blobs/<s[:2]>/<sha256>.npz    the arrays of one output value; named by the SHA-256 of the file
    <root>/types/<type_id>@<version>.json  source hash of a node class (warns on change without bump)

Every file is written to a temporary name in its final directory and ``os.replace``-d into place, so a reader
never sees a partial file and two runs sharing a directory can only race to write identical content (a blob
name is its own checksum; an entry for a key is equivalent whichever writer wins). A corrupted or truncated
entry or blob is detected by its checksum, reported as a warning, removed and recomputed. Only ``.npz``
(loaded with ``allow_pickle=False``) and JSON are ever read: a cache from someone else cannot run code.
"""
from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import tempfile
import threading
import time
import zipfile
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .types import canonical_json, get_type

ENTRY_FORMAT = "nodegraph-cache-entry"
ENTRY_VERSION = 1


def default_cache_dir() -> Path:
    env = os.environ.get("NODEGRAPH_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "nodegraph"


class CorruptEntry(Exception):
    """A cache file failed its checksum or could not be parsed (internal; the engine recomputes).
    ``paths`` are the damaged files (removed by :meth:`Store.discard`)."""

    def __init__(self, message: str, paths=()):
        super().__init__(message)
        self.paths = [Path(p) for p in paths]


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """A deterministic .npz (fixed timestamps, sorted members, no pickle): equal arrays, equal bytes."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED, allowZip64=True) as zf:
        for k in sorted(arrays):
            zi = zipfile.ZipInfo(f"{k}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            with zf.open(zi, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.ascontiguousarray(arrays[k]), allow_pickle=False)
    return buf.getvalue()


def atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def _freeze(value: Any) -> Any:
    """Make arrays read-only so that a node mutating its input cannot corrupt cached values."""
    if isinstance(value, np.ndarray):
        value.flags.writeable = False
    elif isinstance(value, dict):
        for v in value.values():
            if isinstance(v, np.ndarray):
                v.flags.writeable = False
    return value


def _nbytes(value: Any) -> int:
    if isinstance(value, np.ndarray):
        return value.nbytes
    if isinstance(value, dict):
        return sum(v.nbytes for v in value.values() if isinstance(v, np.ndarray)) + 256
    return 64


@dataclass
class Entry:  # noqa: D101 (documented below)
    """A cached node result. ``values`` may be None (not loaded yet); ``meta`` is the disk metadata."""

    key: str
    types: dict[str, str]  # port -> type name
    digests: dict[str, str]  # port -> value digest
    metrics: dict
    wall_s: float = 0.0
    values: dict | None = None
    meta: dict | None = None  # disk entry document
    source: str = "memory"  # "memory" | "disk"

    def without_values(self) -> "Entry":
        """A metadata-only handle (the runner keeps these, so that released values can be freed)."""
        return Entry(self.key, self.types, self.digests, self.metrics, self.wall_s, None, self.meta, self.source)


class MemoryStore:
    """Process-wide LRU of recent node results, bounded by array bytes ($NODEGRAPH_MEMORY_CACHE_MB, 1024)."""

    def __init__(self, budget_bytes: int | None = None):
        if budget_bytes is None:
            budget_bytes = int(float(os.environ.get("NODEGRAPH_MEMORY_CACHE_MB", "1024")) * 2**20)
        self.budget = budget_bytes
        self._d: OrderedDict[str, tuple[Entry, int]] = OrderedDict()
        self._size = 0
        self._lock = threading.Lock()

    def get(self, key: str) -> Entry | None:
        with self._lock:
            item = self._d.get(key)
            if item is None:
                return None
            self._d.move_to_end(key)
            return item[0]

    def put(self, entry: Entry) -> None:
        if entry.values is None:
            return
        size = sum(_nbytes(v) for v in entry.values.values())
        if size > self.budget:
            return
        with self._lock:
            old = self._d.pop(entry.key, None)
            if old is not None:
                self._size -= old[1]
            self._d[entry.key] = (entry, size)
            self._size += size
            while self._size > self.budget and self._d:
                _, (_, s) = self._d.popitem(last=False)
                self._size -= s

    def clear(self) -> None:
        with self._lock:
            self._d.clear()
            self._size = 0


_MEMORY: dict[str, MemoryStore] = {}


def memory_for(root: Path) -> MemoryStore:
    """The process-wide memory store in front of the disk cache at ``root``."""
    k = str(Path(root).resolve())
    if k not in _MEMORY:
        _MEMORY[k] = MemoryStore()
    return _MEMORY[k]


class DiskStore:
    def __init__(self, root: str | os.PathLike | None = None):
        self.root = Path(root).expanduser() if root is not None else default_cache_dir()

    # -- paths ------------------------------------------------------------------------------
    def entry_path(self, key: str) -> Path:
        return self.root / "entries" / key[:2] / f"{key}.json"

    def blob_path(self, sha: str) -> Path:
        return self.root / "blobs" / sha[:2] / f"{sha}.npz"

    # -- read -------------------------------------------------------------------------------
    def lookup(self, key: str) -> Entry | None:
        """The entry for ``key`` (metadata only; values load lazily), None if absent.
        Raises CorruptEntry if the entry file is damaged."""
        path = self.entry_path(key)
        try:
            raw = path.read_bytes()
        except FileNotFoundError:
            return None
        except OSError as e:
            raise CorruptEntry(f"cache entry {path} unreadable: {e}") from None
        try:
            doc = json.loads(raw.decode("utf-8"))
            body = {k: v for k, v in doc.items() if k != "checksum"}
            ok = doc.get("checksum") == hashlib.sha256(canonical_json(body).encode()).hexdigest()
        except (ValueError, UnicodeDecodeError, AttributeError, TypeError):
            ok = False
        if not ok:
            raise CorruptEntry(f"cache entry {path} is corrupted or truncated (checksum mismatch)", [path])
        if doc.get("format") != ENTRY_FORMAT or doc.get("version") != ENTRY_VERSION or doc.get("key") != key:
            raise CorruptEntry(f"cache entry {path} has an unexpected format", [path])
        for port, o in doc["outputs"].items():
            if o.get("blob"):
                bp = self.blob_path(o["blob"])
                try:
                    size = bp.stat().st_size
                except OSError:
                    raise CorruptEntry(f"cache blob {bp} of entry {key[:12]} is missing") from None
                if size != o.get("blob_size"):
                    raise CorruptEntry(f"cache blob {bp} is truncated ({size} of {o.get('blob_size')} bytes)", [bp])
        return Entry(key, {p: o["type"] for p, o in doc["outputs"].items()},
                     {p: o["digest"] for p, o in doc["outputs"].items()}, doc.get("metrics", {}),
                     doc.get("wall_s", 0.0), None, doc, "disk")

    def load_values(self, entry: Entry) -> dict:
        """Read and verify every output value of ``entry``. Raises CorruptEntry."""
        values = {}
        for port, o in entry.meta["outputs"].items():
            arrays: dict[str, np.ndarray] = {}
            if o.get("blob"):
                bp = self.blob_path(o["blob"])
                try:
                    data = bp.read_bytes()
                except OSError:
                    raise CorruptEntry(f"cache blob {bp} is missing") from None
                if hashlib.sha256(data).hexdigest() != o["blob"]:
                    raise CorruptEntry(f"cache blob {bp} is corrupted (checksum mismatch)", [bp])
                try:
                    with np.load(io.BytesIO(data), allow_pickle=False) as z:
                        arrays = {k: z[k] for k in z.files}
                except Exception as e:
                    raise CorruptEntry(f"cache blob {bp} cannot be read: {e}", [bp]) from None
            try:
                values[port] = get_type(o["type"]).decode(arrays, o["meta"])
            except Exception as e:
                raise CorruptEntry(f"cache entry {entry.key[:12]} output {port!r} cannot be decoded: {e}") from None
        return values

    # -- write ------------------------------------------------------------------------------
    def put(self, key: str, types: dict[str, str], values: dict, digests: dict, metrics: dict, wall_s: float,
            info: dict | None = None) -> dict:
        outputs = {}
        for port, value in values.items():
            t = get_type(types[port])
            arrays, meta = t.encode(value)
            o = {"type": t.name, "digest": digests[port], "meta": meta, "blob": None, "blob_size": 0}
            if arrays:
                data = npz_bytes(arrays)
                sha = hashlib.sha256(data).hexdigest()
                bp = self.blob_path(sha)
                if not (bp.exists() and bp.stat().st_size == len(data)):
                    atomic_write_bytes(bp, data)
                o["blob"], o["blob_size"] = sha, len(data)
            outputs[port] = o
        body = {"format": ENTRY_FORMAT, "version": ENTRY_VERSION, "key": key, "outputs": outputs,
                "metrics": json.loads(canonical_json(_jsonable_metrics(metrics))), "wall_s": wall_s,
                "created": time.time(), **({"info": info} if info else {})}
        body["checksum"] = hashlib.sha256(canonical_json({k: v for k, v in body.items()}).encode()).hexdigest()
        atomic_write_bytes(self.entry_path(key), json.dumps(body, sort_keys=True).encode())
        return body

    def discard(self, key: str) -> None:
        try:
            os.unlink(self.entry_path(key))
        except OSError:
            pass

    # -- source hashes ----------------------------------------------------------------------
    def check_source(self, type_id: str, version: int, src_hash: str | None) -> str | None:
        """Remember a node class's source hash; return a warning if it changed without a version bump."""
        if not src_hash:
            return None
        safe = "".join(c if c.isalnum() or c in "._-" else "_" for c in type_id)
        p = self.root / "types" / f"{safe}@{version}.json"
        try:
            old = json.loads(p.read_text()).get("source_hash")
        except (OSError, ValueError, AttributeError):
            old = None
        if old == src_hash:
            return None
        try:
            atomic_write_bytes(p, json.dumps({"type": type_id, "version": version, "source_hash": src_hash}).encode())
        except OSError:
            pass
        if old is not None:
            return (f"the source of node type {type_id!r} changed but its version is still {version}: "
                    f"cached results may be stale (bump `version` if the results change)")
        return None

    # -- maintenance ------------------------------------------------------------------------
    def info(self) -> dict:
        out = {"path": str(self.root), "entries": 0, "blobs": 0, "bytes": 0}
        for sub, k in (("entries", "entries"), ("blobs", "blobs")):
            d = self.root / sub
            if not d.is_dir():
                continue
            for dirpath, _, files in os.walk(d):
                for fn in files:
                    if fn.startswith(".tmp-"):
                        continue
                    out[k] += 1
                    try:
                        out["bytes"] += os.path.getsize(os.path.join(dirpath, fn))
                    except OSError:
                        pass
        return out

    def clear(self) -> dict:
        info = self.info()
        for sub in ("entries", "blobs", "types"):
            d = self.root / sub
            if d.is_dir():
                trash = self.root / f".trash-{sub}-{os.getpid()}-{time.time_ns()}"
                try:
                    os.replace(d, trash)
                except OSError:
                    continue
                shutil.rmtree(trash, ignore_errors=True)
        return info


def _jsonable_metrics(m: Any) -> Any:
    from .types import _to_jsonable

    return _to_jsonable(m if m is not None else {})


@dataclass
class Store:
    """What the runner talks to: memory in front of disk (either may be absent)."""

    disk: DiskStore | None
    memory: MemoryStore | None = None

    @classmethod
    def open(cls, cache_dir=None, use_cache: bool = True, memory: bool = True) -> "Store | None":
        if not use_cache:
            return None
        disk = DiskStore(cache_dir)
        return cls(disk, memory_for(disk.root) if memory else None)

    def lookup(self, key: str) -> Entry | None:
        if self.memory is not None:
            e = self.memory.get(key)
            if e is not None:
                return e
        if self.disk is not None:
            return self.disk.lookup(key)
        return None

    def load(self, entry: Entry) -> dict:
        if entry.values is None and self.memory is not None:
            m = self.memory.get(entry.key)
            if m is not None and m.values is not None:
                return m.values
        if entry.values is not None:
            return entry.values
        if entry.meta is None or self.disk is None:
            raise CorruptEntry(f"cache entry {entry.key[:12]} has no values")
        values = {k: _freeze(v) for k, v in self.disk.load_values(entry).items()}
        if self.memory is not None:
            self.memory.put(Entry(entry.key, entry.types, entry.digests, entry.metrics, entry.wall_s,
                                  values, entry.meta, "memory"))
        return values

    def put(self, entry: Entry, info: dict | None = None) -> None:
        if self.memory is not None:
            self.memory.put(entry)
        if self.disk is not None:
            entry.meta = self.disk.put(entry.key, entry.types, entry.values, entry.digests, entry.metrics,
                                       entry.wall_s, info)

    def discard(self, key: str, error: CorruptEntry | None = None) -> None:
        if self.disk is not None:
            self.disk.discard(key)
            for p in (error.paths if error is not None else []):
                try:
                    os.unlink(p)
                except OSError:
                    pass
        if self.memory is not None:
            with self.memory._lock:
                item = self.memory._d.pop(key, None)
                if item is not None:
                    self.memory._size -= item[1]
