"""Result cache: a bounded in-memory store in front of a content-addressed disk store.

Disk layout (``<root>`` = ``--cache-dir``, else ``$NODEGRAPH_CACHE_DIR``, else
``$XDG_CACHE_HOME/nodegraph``, else ``~/.cache/nodegraph``)::

    <root>/entries/<k[:2]>/<key>.json    metadata of one node result: output types, digests, codec meta,
                                         metrics, the blob each output's arrays live in, and a checksum
    <root>/blobs/<s[:2]>/<sha256>.npz    the arrays of one output value; named by the SHA-256 of the file

Every file is written to a temporary name in its final directory and ``os.replace``-d into place, so a reader
never sees a partial file and two runs sharing a directory can only race to write identical content (a blob
name is its own checksum; an entry for a key is equivalent whichever writer wins). A corrupted or truncated
entry or blob is detected by its checksum, reported as a warning, removed and recomputed. Only ``.npz``
(loaded with ``allow_pickle=False``) and JSON are ever read: a cache from someone else cannot run code.

File names are never taken from file contents: keys and blob names must be 64 lowercase hex digits (an entry
naming a blob ``../x`` is a corrupted entry), no file is opened through a symbolic link and a folder of the
cache that is a symbolic link is refused (CacheError), so nothing outside the cache folder is read, written or
removed. Files are created with the permissions the umask allows (a group can share a cache folder).
An entry's last use is its file's modification time (touched on every hit): :meth:`DiskStore.prune`
removes the least recently used entries, and blobs no entry refers to.

Trust: the checksums detect accidents (truncation, bit rot, a half-copied folder), not a forger who can write
the folder: anyone who can write a shared cache decides what its readers get. With
``$NODEGRAPH_CACHE_SECRET`` set, entry checksums are HMAC-SHA256 under that secret, and an entry written
without it (or with another) is treated as corrupted and recomputed.
"""
from __future__ import annotations

import errno
import hashlib
import hmac
import io
import json
import os
import re
import shutil
import stat
import tempfile
import threading
import time
import zipfile
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from .errors import CacheError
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


_UMASK: int | None = None


def file_mode() -> int:
    """0o666 minus the process umask (what ``open()`` would create; mkstemp alone gives 0600)."""
    global _UMASK
    if _UMASK is None:
        old = os.umask(0o022)
        os.umask(old)
        _UMASK = old
    return 0o666 & ~_UMASK


def atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", dir=path.parent)
    try:
        try:
            os.fchmod(fd, file_mode())
        except OSError:
            pass
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        _unlink_quietly(tmp)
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

    def without_values(self) -> Entry:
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


_HEX64 = re.compile(r"[0-9a-f]{64}")
#: temp files and trash folders older than this are leftovers of interrupted processes
STALE_S = 15 * 60
_CLEANED: set[str] = set()


def is_digest(name: Any) -> bool:
    """Is ``name`` a SHA-256 hex digest (the only form of cache keys and blob names)?"""
    return isinstance(name, str) and _HEX64.fullmatch(name) is not None


def _secret() -> bytes | None:
    s = os.environ.get("NODEGRAPH_CACHE_SECRET")
    return s.encode() if s else None


def entry_checksum(body: dict) -> str:
    """SHA-256 of the canonical body, or HMAC-SHA256 under ``$NODEGRAPH_CACHE_SECRET`` when it is set."""
    text = canonical_json(body).encode()
    key = _secret()
    if key is None:
        return hashlib.sha256(text).hexdigest()
    return "hmac-sha256:" + hmac.new(key, text, hashlib.sha256).hexdigest()


def _read_nofollow(path: Path) -> bytes:
    """Read a regular file, refusing a symbolic link (O_NOFOLLOW)."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise OSError(f"{path} is not a regular file")
        chunks = []
        while True:
            b = os.read(fd, 1 << 22)
            if not b:
                break
            chunks.append(b)
        return b"".join(chunks)
    finally:
        os.close(fd)


class DiskStore:
    def __init__(self, root: str | os.PathLike | None = None):
        self.root = Path(root).expanduser() if root is not None else default_cache_dir()

    # -- paths ------------------------------------------------------------------------------
    def _dir(self, sub: str, two: str) -> Path:
        """``<root>/<sub>/<two>``, refusing symbolic links on the way (CacheError)."""
        d = self.root / sub
        for p in (d, d / two):
            if p.is_symlink():
                raise CacheError(f"cache folder {p} is a symbolic link; refusing to use it (it could make the "
                                 "cache read or write outside its folder)",
                                 hint="remove the link, or point --cache-dir / $NODEGRAPH_CACHE_DIR elsewhere")
        return d / two

    def entry_path(self, key: str) -> Path:
        if not is_digest(key):
            raise ValueError(f"cache key {key!r:.80} is not a SHA-256 hex digest")
        return self._dir("entries", key[:2]) / f"{key}.json"

    def blob_path(self, sha: str) -> Path:
        if not is_digest(sha):
            raise ValueError(f"blob name {sha!r:.80} is not a SHA-256 hex digest")
        return self._dir("blobs", sha[:2]) / f"{sha}.npz"

    def check_layout(self) -> None:
        """CacheError if a top folder of the cache is a symbolic link."""
        for sub in ("entries", "blobs"):
            if (self.root / sub).is_symlink():
                self._dir(sub, "00")

    # -- read -------------------------------------------------------------------------------
    def lookup(self, key: str) -> Entry | None:
        """The entry for ``key`` (metadata only; values load lazily), None if absent.
        Raises CorruptEntry if the entry file is damaged."""
        path = self.entry_path(key)
        doc = self._read_entry(path, key)
        if doc is None:
            return None
        try:
            self._check_blobs(path, key, doc["outputs"])
            entry = Entry(key, {p: o["type"] for p, o in doc["outputs"].items()},
                          {p: o["digest"] for p, o in doc["outputs"].items()}, doc.get("metrics", {}),
                          doc.get("wall_s", 0.0), None, doc, "disk")
        except (AttributeError, KeyError, TypeError) as e:
            raise CorruptEntry(f"cache entry {path} has an unexpected format ({type(e).__name__})", [path]) from None
        try:
            os.utime(path)  # the entry's last use, for prune (least recently used first)
        except OSError:
            pass
        return entry

    @staticmethod
    def _read_entry(path: Path, key: str) -> dict | None:
        """The entry document at ``path`` with its checksum and format verified; None if there is no file.
        Raises CorruptEntry."""
        try:
            raw = _read_nofollow(path)
        except FileNotFoundError:
            return None
        except OSError as e:
            # a link or a non-file in its place is removed; a file we may not read (another user's) is left
            broken = e.errno == errno.ELOOP or "not a regular file" in str(e)
            raise CorruptEntry(f"cache entry {path} unreadable: {e}", [path] if broken else []) from None
        try:
            doc = json.loads(raw.decode("utf-8"))
            body = {k: v for k, v in doc.items() if k != "checksum"}
            ok = hmac.compare_digest(str(doc.get("checksum")), entry_checksum(body))
        except (ValueError, UnicodeDecodeError, AttributeError, TypeError, RecursionError):
            ok = False
        if not ok:
            raise CorruptEntry(f"cache entry {path} is corrupted or truncated (checksum mismatch)", [path])
        if doc.get("format") != ENTRY_FORMAT or doc.get("version") != ENTRY_VERSION or doc.get("key") != key \
                or not isinstance(doc.get("outputs"), dict):
            raise CorruptEntry(f"cache entry {path} has an unexpected format", [path])
        return doc

    def _check_blobs(self, path: Path, key: str, outputs: dict) -> None:
        """Every blob the entry's ``outputs`` name exists as a regular file of the recorded size (the content
        is verified when the values load). Raises CorruptEntry."""
        for o in outputs.values():
            if not o.get("blob"):
                continue
            if not is_digest(o["blob"]):
                raise CorruptEntry(f"cache entry {path} names an invalid blob {str(o['blob'])[:80]!r}", [path])
            bp = self.blob_path(o["blob"])
            try:
                st = os.lstat(bp)
            except OSError:
                raise CorruptEntry(f"cache blob {bp} of entry {key[:12]} is missing") from None
            if not stat.S_ISREG(st.st_mode) or st.st_size != o.get("blob_size"):
                raise CorruptEntry(f"cache blob {bp} is truncated or not a file ({st.st_size} of "
                                   f"{o.get('blob_size')} bytes)", [bp])

    def load_values(self, entry: Entry) -> dict:
        """Read and verify every output value of ``entry``. Raises CorruptEntry."""
        values = {}
        for port, o in entry.meta["outputs"].items():
            arrays: dict[str, np.ndarray] = {}
            if o.get("blob"):
                if not is_digest(o["blob"]):
                    raise CorruptEntry(f"cache entry {entry.key[:12]} names an invalid blob")
                bp = self.blob_path(o["blob"])
                try:
                    data = _read_nofollow(bp)
                except OSError:
                    raise CorruptEntry(f"cache blob {bp} is missing or not a file") from None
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
        body["checksum"] = entry_checksum(body)
        atomic_write_bytes(self.entry_path(key), canonical_json(body).encode())
        return body

    def discard(self, key: str, also: list | tuple = ()) -> None:
        """Remove the entry of ``key`` and the damaged files ``also`` (inside the cache), then every blob the
        entry named that no other entry refers to (no orphans)."""
        path = self.entry_path(key)
        blobs: list[str] = []
        try:
            doc = json.loads(_read_nofollow(path).decode("utf-8", "replace"))
            blobs = [o.get("blob") for o in doc.get("outputs", {}).values() if isinstance(o, dict)]
        except PermissionError:
            return  # another user's file we may not read: not ours to remove
        except (OSError, ValueError, AttributeError, TypeError, RecursionError):
            pass
        for p in [path, *also]:
            p = Path(p)
            if self._inside(p):
                _unlink_quietly(p)
        blobs = [b for b in dict.fromkeys(blobs) if is_digest(b)]
        if blobs:
            used = self._referenced(set(blobs))
            for b in blobs:
                if b not in used:
                    _unlink_quietly(self.blob_path(b))

    def _inside(self, p: Path) -> bool:
        """Is ``p`` a file name inside ``<root>/entries`` or ``<root>/blobs`` (no link, no "..")?"""
        try:
            rel = Path(os.path.abspath(p)).relative_to(Path(os.path.abspath(self.root)))
        except ValueError:
            return False
        parts = rel.parts
        if len(parts) != 3 or parts[0] not in ("entries", "blobs") or ".." in parts:
            return False
        try:
            self._dir(parts[0], parts[1])
        except CacheError:
            return False
        return True

    def _entry_files(self):
        d = self.root / "entries"
        if not d.is_dir() or d.is_symlink():
            return
        for sub in os.scandir(d):
            if not sub.is_dir(follow_symlinks=False):
                continue
            for f in os.scandir(sub.path):
                if f.name.endswith(".json") and not f.name.startswith(".") and f.is_file(follow_symlinks=False):
                    yield f

    def _referenced(self, blobs: set[str]) -> set[str]:
        """Which of ``blobs`` some entry file mentions (a byte search, no parsing)."""
        found: set[str] = set()
        want = {b: b.encode() for b in blobs}
        for f in self._entry_files():
            try:
                raw = _read_nofollow(Path(f.path))
            except OSError:
                continue
            for b, bb in want.items():
                if b not in found and bb in raw:
                    found.add(b)
            if len(found) == len(want):
                break
        return found

    # -- maintenance ------------------------------------------------------------------------
    def info(self) -> dict:
        out = {"path": str(self.root), "entries": 0, "blobs": 0, "bytes": 0}
        for sub, k in (("entries", "entries"), ("blobs", "blobs")):
            d = self.root / sub
            if not d.is_dir() or d.is_symlink():
                continue
            for dirpath, _, files in os.walk(d):
                for fn in files:
                    if fn.startswith(".tmp-"):
                        continue
                    out[k] += 1
                    try:
                        out["bytes"] += os.lstat(os.path.join(dirpath, fn)).st_size
                    except OSError:
                        pass
        return out

    def clear(self) -> dict:
        info = self.info()
        for sub in ("entries", "blobs", "types"):
            d = self.root / sub
            if d.is_symlink():
                os.unlink(d)  # the link only, never what it points to
            elif d.is_dir():
                trash = self.root / f".trash-{sub}-{os.getpid()}-{time.time_ns()}"
                try:
                    os.replace(d, trash)
                except OSError:
                    continue
                shutil.rmtree(trash, ignore_errors=True)
        return info

    def clean_stale(self, max_age_s: float = STALE_S, force: bool = False) -> int:
        """Remove leftovers of interrupted processes: ``.tmp-*`` files and ``.trash-*`` folders older than
        ``max_age_s``, and the ``types/`` folder of older versions. Done at most once an hour per cache
        (``<root>/.last-clean``) unless ``force``. Returns the number of items removed."""
        stamp = self.root / ".last-clean"
        now = time.time()
        if not force:
            try:
                if now - os.lstat(stamp).st_mtime < 3600:
                    return 0
            except OSError:
                pass
            if not self.root.is_dir():
                return 0
        removed = self._remove_old_trash(now, max_age_s)
        if (self.root / "types").is_dir() and not (self.root / "types").is_symlink():
            shutil.rmtree(self.root / "types", ignore_errors=True)
        removed += self._remove_old_temp_files(now, max_age_s)
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            stamp.touch()
        except OSError:
            pass
        return removed

    def _remove_old_trash(self, now: float, max_age_s: float) -> int:
        """Remove the ``<root>/.trash-*`` folders (and files) older than ``max_age_s``; their count."""
        removed = 0
        for p in list(self.root.glob(".trash-*")):
            try:
                if now - os.lstat(p).st_mtime > max_age_s:
                    shutil.rmtree(p, ignore_errors=True) if p.is_dir() and not p.is_symlink() else os.unlink(p)
                    removed += 1
            except OSError:
                pass
        return removed

    def _remove_old_temp_files(self, now: float, max_age_s: float) -> int:
        """Remove the ``.tmp-*`` files of ``entries/`` and ``blobs/`` older than ``max_age_s``; their count."""
        removed = 0
        for sub in ("entries", "blobs"):
            d = self.root / sub
            if not d.is_dir() or d.is_symlink():
                continue
            for two in [d, *(Path(e.path) for e in os.scandir(d) if e.is_dir(follow_symlinks=False))]:
                for f in os.scandir(two):
                    if not f.name.startswith(".tmp-"):
                        continue
                    try:
                        if now - f.stat(follow_symlinks=False).st_mtime > max_age_s:
                            os.unlink(f.path)
                            removed += 1
                    except OSError:
                        pass
        return removed

    def prune(self, max_bytes: int | None = None, older_than_s: float | None = None, grace_s: float = STALE_S,
              dry_run: bool = False) -> dict:
        """Remove entries unused for ``older_than_s`` seconds, then the least recently used entries until the
        cache holds at most ``max_bytes``, then every blob no remaining entry refers to (orphans; blobs younger
        than ``grace_s`` are kept, a running process may be about to write their entry), damaged entries and
        leftovers of interrupted processes. Blobs of the removed entries go at once. Returns counts and sizes
        before and after."""
        now = time.time()
        entries, damaged = self._scan_entries()
        blob_files = self._scan_blobs()
        refs: dict[str, int] = {}
        for e in entries:
            for b in e.blobs:
                refs[b] = refs.get(b, 0) + 1
        before = sum(e.size for e in entries) + sum(v[1] for v in blob_files.values())
        n_before = (len(entries), len(blob_files))
        drop, keep = _select_for_prune(entries, blob_files, refs, max_bytes, older_than_s, now)
        orphans = [b for b, (_, _, mtime) in blob_files.items()
                   # a blob no entry referred to at the scan may belong to an entry being written: keep it a while
                   if refs.get(b, 0) == 0 and (b in refs or now - mtime > grace_s)]
        if not dry_run:
            for path in [*damaged, *(e.path for e in drop), *(blob_files[b][0] for b in orphans)]:
                _unlink_quietly(path)
        freed = sum(e.size for e in drop) + sum(blob_files[b][1] for b in orphans)
        stale = 0 if dry_run else self.clean_stale(grace_s, force=True)
        return {"path": str(self.root), "entries_before": n_before[0], "blobs_before": n_before[1],
                "bytes_before": before, "removed_entries": len(damaged) + len(drop), "removed_blobs": len(orphans),
                "removed_temp_files": stale, "bytes_freed": freed, "entries": len(keep),
                "bytes": before - freed}

    def _scan_entries(self) -> tuple[list[_EntryFile], list[str]]:
        """The readable entry files (with the blobs they name), and the paths of the damaged ones."""
        entries, damaged = [], []
        for f in self._entry_files():
            try:
                st = f.stat(follow_symlinks=False)
                doc = json.loads(_read_nofollow(Path(f.path)).decode("utf-8"))
                blobs = tuple(dict.fromkeys(o["blob"] for o in doc["outputs"].values() if o.get("blob")))
                if not all(is_digest(b) for b in blobs) or not is_digest(f.name[:-5]):
                    raise ValueError("invalid blob name")
            except (OSError, ValueError, KeyError, TypeError, AttributeError, RecursionError):
                damaged.append(f.path)
                continue
            entries.append(_EntryFile(st.st_mtime, f.path, st.st_size, blobs))
        return entries, damaged

    def _scan_blobs(self) -> dict[str, tuple[str, int, float]]:
        """Every blob file of the cache: digest -> (path, size in bytes, mtime)."""
        blob_files: dict[str, tuple[str, int, float]] = {}
        d = self.root / "blobs"
        if not d.is_dir() or d.is_symlink():
            return blob_files
        for two in os.scandir(d):
            if not two.is_dir(follow_symlinks=False):
                continue
            for f in os.scandir(two.path):
                if f.name.endswith(".npz") and is_digest(f.name[:-4]) and f.is_file(follow_symlinks=False):
                    st = f.stat(follow_symlinks=False)
                    blob_files[f.name[:-4]] = (f.path, st.st_size, st.st_mtime)
        return blob_files


class _EntryFile(NamedTuple):
    """An entry file as :meth:`DiskStore.prune` sees it (sorts by last use)."""

    mtime: float
    path: str
    size: int
    blobs: tuple[str, ...]


def _select_for_prune(entries: list[_EntryFile], blob_files: dict, refs: dict[str, int], max_bytes: int | None,
                      older_than_s: float | None, now: float) -> tuple[list[_EntryFile], list[_EntryFile]]:
    """Split ``entries`` into (remove, keep), least recently used first: an entry goes if it is older than
    ``older_than_s``, names a missing blob, or the cache is still above ``max_bytes``. ``refs`` (blob ->
    number of entries naming it) is decremented for the removed entries."""
    total = sum(e.size for e in entries) + sum(blob_files[b][1] for b in refs if b in blob_files)
    drop, keep = [], []
    for e in sorted(entries):
        too_old = older_than_s is not None and now - e.mtime > older_than_s
        broken = any(b not in blob_files for b in e.blobs)
        if not (too_old or broken or (max_bytes is not None and total > max_bytes)):
            keep.append(e)
            continue
        drop.append(e)
        total -= e.size
        for b in e.blobs:
            refs[b] -= 1
            if refs[b] == 0 and b in blob_files:
                total -= blob_files[b][1]
    return drop, keep


def _unlink_quietly(path: str | os.PathLike) -> None:
    """Remove a file; one already gone (or not ours to remove) is no error."""
    try:
        os.unlink(path)
    except OSError:
        pass


def _jsonable_metrics(m: Any) -> Any:
    from .types import _to_jsonable

    return _to_jsonable(m if m is not None else {})


@dataclass
class Store:
    """What the runner talks to: memory in front of disk (either may be absent)."""

    disk: DiskStore | None
    memory: MemoryStore | None = None

    @classmethod
    def open(cls, cache_dir=None, use_cache: bool = True, memory: bool = True) -> Store | None:
        if not use_cache:
            return None
        disk = DiskStore(cache_dir)
        disk.check_layout()
        root = str(disk.root.absolute())
        if root not in _CLEANED:
            _CLEANED.add(root)
            disk.clean_stale()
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
            self.disk.discard(key, error.paths if error is not None else ())
        if self.memory is not None:
            with self.memory._lock:
                item = self.memory._d.pop(key, None)
                if item is not None:
                    self.memory._size -= item[1]
