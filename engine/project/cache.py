"""Stage outputs keyed by a hash of their inputs, so a stage re-runs only when an input changed.

Layout inside a project's ``cache/``::

    _fingerprints.json            memo of file content hashes, keyed by (path, size, mtime_ns, inode)
    <stage>/<key>/...             one complete entry: the stage's files + _complete.json (last)
    <stage>/.tmp-<random>/        an entry being written (never returned by lookup)

An entry is written into a temp folder, sealed with a manifest (file list with sizes) and renamed
into place, so a crash, an exception or a cancel can never leave an entry that looks complete.
Keys are content-based (file paths are not part of them), so moving the project keeps its cache.
Entries are read-only once sealed: a stage that wants to change one writes a new entry.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import re
import secrets
import shutil
import stat
import tempfile
import time
from pathlib import Path, PurePosixPath
from typing import Any, Iterable, Iterator, Mapping

from ..atomic import _fsync_dir, atomic_write_text
from ..errors import InputError
from ..progress import Progress, report

MANIFEST = "_complete.json"
INDEX_FILE = "_fingerprints.json"
TMP_PREFIX = ".tmp-"
OLD_PREFIX = ".old-"
KEY_VERSION = 1            # bump to invalidate every key (e.g. the key recipe changed)
INDEX_MAX_ENTRIES = 512
RACY_WINDOW_NS = 3_000_000_000  # files changed this recently are hashed but not memoised
STALE_TMP_S = 24 * 3600    # prune removes temp folders untouched for this long (crashed writers)
_CHUNK = 8 << 20
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*\Z")


def _check_name(name: Any, what: str) -> str:
    """Stage names and keys become folder names: no separators, no leading dot or underscore."""
    if not isinstance(name, str) or not _NAME.match(name) or len(name) > 128:
        raise ValueError(f"invalid cache {what} {name!r} (letters, digits, _ . - only)")
    return name


def _rmtree(path: Path) -> None:
    shutil.rmtree(path, ignore_errors=True)


# --------------------------------------------------------------------------------------------
# file fingerprints


def _hash_file(path: Path, size: int, progress: Progress | None) -> str:
    h = hashlib.blake2b(digest_size=32)
    done = 0
    with open(path, "rb") as fh:
        while chunk := fh.read(_CHUNK):
            h.update(chunk)
            done += len(chunk)
            report(progress, done, max(size, done), f"hashing {path.name}")
    return h.hexdigest()


def _signature(st: os.stat_result) -> dict[str, int]:
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns, "ino": st.st_ino}


def _load_index(cache_dir: Path) -> dict[str, dict]:
    """The memo; a missing, corrupt or foreign index is simply an empty one (it is rebuilt)."""
    try:
        raw = json.loads((cache_dir / INDEX_FILE).read_text("utf-8"))
        entries = raw["entries"] if raw.get("schema_version") == 1 else {}
        return {k: v for k, v in entries.items()
                if isinstance(k, str) and isinstance(v, dict)
                and isinstance(v.get("blake2b"), str) and len(v["blake2b"]) == 64}
    except (OSError, ValueError, TypeError, KeyError, AttributeError):
        return {}


def _save_index(cache_dir: Path, entries: dict[str, dict]) -> None:
    live = {k: v for k, v in entries.items() if os.path.exists(k)}
    if len(live) > INDEX_MAX_ENTRIES:
        newest = sorted(live, key=lambda k: live[k].get("hashed_ns", 0))[-INDEX_MAX_ENTRIES:]
        live = {k: live[k] for k in newest}
    doc = {"schema_version": 1, "entries": {k: live[k] for k in sorted(live)}}
    try:
        atomic_write_text(cache_dir / INDEX_FILE, json.dumps(doc, indent=1) + "\n")
    except OSError:
        pass  # a memo we cannot write only costs a re-hash next time


def fingerprint_file(path: str | os.PathLike, cache_dir: str | os.PathLike | None = None,
                     progress: Progress | None = None) -> str:
    """blake2b-256 (hex) of a file's content.

    With ``cache_dir`` the result is memoised in ``cache_dir/_fingerprints.json`` under
    (absolute path, size, mtime_ns, inode), so an unchanged 2 GB video is not read again. A file
    modified in the last few seconds is not memoised (its mtime might not change on the next
    write within the filesystem's timestamp resolution).
    """
    p = Path(os.path.abspath(path))
    try:
        st = p.stat()
    except FileNotFoundError:
        raise InputError("input file not found", p) from None
    except OSError as exc:
        raise InputError(f"cannot read input file ({exc.strerror or exc})", p) from None
    if not stat.S_ISREG(st.st_mode):
        raise InputError("input is not a regular file", p)
    sig = _signature(st)
    index = None
    if cache_dir is not None:
        cache_dir = Path(cache_dir)
        index = _load_index(cache_dir)
        entry = index.get(str(p))
        if entry is not None and all(entry.get(k) == v for k, v in sig.items()):
            return entry["blake2b"]
    try:
        digest = _hash_file(p, st.st_size, progress)
        after = os.stat(p)
    except OSError as exc:
        raise InputError(f"cannot read input file ({exc.strerror or exc})", p) from None
    if index is not None and _signature(after) == sig \
            and time.time_ns() - st.st_mtime_ns > RACY_WINDOW_NS:
        index[str(p)] = {**sig, "blake2b": digest, "hashed_ns": time.time_ns()}
        _save_index(cache_dir, index)
    return digest


# --------------------------------------------------------------------------------------------
# keys


def _canonical(v: Any, where: str) -> Any:
    """Params as plain JSON: str-keyed dicts, lists, finite numbers; anything else is a bug."""
    if v is None or isinstance(v, (bool, str, int)):
        return v
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cache_key: {where} is {v!r}; NaN/inf cannot be part of a key")
        return float(v)  # numpy float64 → float: repr is exact and shortest
    if isinstance(v, Mapping):
        out = {}
        for k, x in v.items():
            if not isinstance(k, str):
                raise TypeError(f"cache_key: {where} has a non-string key {k!r}")
            out[k] = _canonical(x, f"{where}.{k}")
        return out
    if isinstance(v, (list, tuple)):
        return [_canonical(x, f"{where}[{i}]") for i, x in enumerate(v)]
    if isinstance(v, os.PathLike):
        return os.fspath(v)
    if hasattr(v, "dtype") and hasattr(v, "tolist"):  # numpy scalar or array, without numpy
        return _canonical(v.tolist(), where)
    raise TypeError(f"cache_key: {where} has type {type(v).__name__}, not a JSON value")


def canonical_json(params: Mapping[str, Any]) -> str:
    """Sorted keys, no spaces, floats by repr (exact); the text a key hashes."""
    return json.dumps(_canonical(params, "params"), sort_keys=True, separators=(",", ":"),
                      ensure_ascii=False, allow_nan=False)


def cache_key(stage: str, params: Mapping[str, Any],
              input_files: Iterable[str | os.PathLike] = (), upstream: Iterable[str] = (),
              cache_dir: str | os.PathLike | None = None,
              progress: Progress | None = None) -> str:
    """A stable 32-hex-digit key for one run of ``stage``.

    It covers the stage name, the params (1 and 1.0 and True are different values), the content
    of each input file (not its path or mtime) and the keys of the upstream stages the run read,
    so a new SfM result changes every lighting key built on it. Order of files and upstream
    keys matters. ``cache_dir`` enables the fingerprint memo.
    """
    _check_name(stage, "stage")
    if not isinstance(params, Mapping):
        raise TypeError(f"cache_key: params must be a dict, got {type(params).__name__}")
    ups = list(upstream)
    for u in ups:
        if not isinstance(u, str) or not u:
            raise TypeError(f"cache_key: upstream keys must be non-empty strings, got {u!r}")
    doc = {
        "key_version": KEY_VERSION,
        "stage": stage,
        "params": _canonical(params, "params"),
        "inputs": [fingerprint_file(f, cache_dir, progress) for f in input_files],
        "upstream": ups,
    }
    blob = json.dumps(doc, sort_keys=True, separators=(",", ":"), ensure_ascii=False,
                      allow_nan=False)
    return hashlib.blake2b(blob.encode("utf-8"), digest_size=16,
                           person=b"panocomp-cache").hexdigest()


# --------------------------------------------------------------------------------------------
# the cache


def _list_files(folder: Path) -> dict[str, int]:
    files: dict[str, int] = {}
    for dirpath, _dirs, names in os.walk(folder):
        for name in names:
            full = Path(dirpath) / name
            rel = full.relative_to(folder).as_posix()
            files[rel] = full.stat().st_size
    return dict(sorted(files.items()))


def _fsync_file(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # Windows cannot fsync a read-only handle; the rename below still orders it
    finally:
        os.close(fd)


def _read_manifest(folder: Path) -> dict | None:
    """The manifest if ``folder`` is a complete entry (every listed file there, right size)."""
    try:
        m = json.loads((folder / MANIFEST).read_text("utf-8"))
        files = m["files"]
        if not isinstance(files, dict):
            return None
        for rel, size in files.items():
            pure = PurePosixPath(rel)
            if pure.is_absolute() or ".." in pure.parts or not isinstance(size, int):
                return None
            st = (folder / pure).stat()
            if not stat.S_ISREG(st.st_mode) or st.st_size != size:
                return None
        if not isinstance(m.get("completed_ns", 0), int):
            return None
        return m
    except (OSError, ValueError, TypeError, KeyError, AttributeError):
        return None


class StageCache:
    """``cache/<stage>/<key>/`` folders that exist only when complete.

    Usage in a stage::

        key = cache.key("sfm", params, [video])
        if (hit := cache.lookup("sfm", key)) is None:
            with cache.write("sfm", key) as tmp:
                run_sfm(..., out_dir=tmp, progress=progress)   # may raise Cancelled
            hit = cache.lookup("sfm", key)
    """

    def __init__(self, cache_dir: str | os.PathLike):
        self.root = Path(os.path.abspath(cache_dir))

    def stage_dir(self, stage: str) -> Path:
        return self.root / _check_name(stage, "stage")

    def entry_path(self, stage: str, key: str) -> Path:
        """Where a complete entry lives (it may not exist: use :meth:`lookup`)."""
        return self.stage_dir(stage) / _check_name(key, "key")

    def fingerprint(self, path: str | os.PathLike, progress: Progress | None = None) -> str:
        return fingerprint_file(path, self.root, progress)

    def key(self, stage: str, params: Mapping[str, Any],
            input_files: Iterable[str | os.PathLike] = (), upstream: Iterable[str] = (),
            progress: Progress | None = None) -> str:
        """:func:`cache_key` with this cache's fingerprint memo."""
        return cache_key(stage, params, input_files, upstream, self.root, progress)

    def lookup(self, stage: str, key: str) -> Path | None:
        """The entry's folder if it is complete; an incomplete one is removed and None returned."""
        folder = self.entry_path(stage, key)
        if not folder.is_dir():
            return None
        if _read_manifest(folder) is None:
            _rmtree(folder)
            return None
        return folder

    @contextlib.contextmanager
    def write(self, stage: str, key: str) -> Iterator[Path]:
        """Yield an empty temp folder; on success it becomes the entry, on any error it is removed.

        Cancelled, KeyboardInterrupt and every other exception leave neither an entry nor a temp
        folder, and an existing entry for the key stays as it was.
        """
        final = self.entry_path(stage, key)
        sdir = final.parent
        sdir.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=TMP_PREFIX, dir=sdir))
        try:
            yield tmp
            self._seal(tmp, stage, key)
            self._install(tmp, final)
        except BaseException:
            _rmtree(tmp)
            raise

    def _seal(self, tmp: Path, stage: str, key: str) -> None:
        files = _list_files(tmp)
        if MANIFEST in files:
            raise ValueError(f"stage {stage!r} wrote a file named {MANIFEST} (reserved)")
        for rel in files:
            _fsync_file(tmp / rel)
        now = time.time_ns()
        manifest = {"schema_version": 1, "stage": stage, "key": key,
                    "completed": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(now / 1e9)),
                    "completed_ns": now, "files": files}
        atomic_write_text(tmp / MANIFEST, json.dumps(manifest, indent=1) + "\n")

    def _install(self, tmp: Path, final: Path) -> None:
        """Rename ``tmp`` to ``final``; an existing entry is moved aside first, then deleted."""
        old = None
        if final.exists():
            old = final.with_name(f"{OLD_PREFIX}{final.name}-{secrets.token_hex(4)}")
            try:
                os.replace(final, old)
            except FileNotFoundError:
                old = None  # another process removed it meanwhile
        try:
            os.replace(tmp, final)
        except OSError:
            if final.is_dir() and _read_manifest(final) is not None:
                _rmtree(tmp)  # another writer installed the same key first: same inputs, keep it
            else:
                if old is not None and not final.exists():
                    os.replace(old, final)
                    old = None
                raise
        finally:
            if old is not None:
                _rmtree(old)
        _fsync_dir(final.parent)

    def entries(self, stage: str) -> list[tuple[str, Path]]:
        """Complete entries, most recently completed first."""
        sdir = self.stage_dir(stage)
        found: list[tuple[int, str, Path]] = []
        try:
            children = list(sdir.iterdir())
        except OSError:
            return []
        for child in children:
            if not _NAME.match(child.name) or not child.is_dir():
                continue
            m = _read_manifest(child)
            if m is not None:
                found.append((int(m.get("completed_ns", 0)), child.name, child))
        found.sort(reverse=True)
        return [(k, p) for _, k, p in found]

    def latest(self, stage: str) -> tuple[str, Path] | None:
        """The most recently completed entry (what the editor shows before keys are known)."""
        e = self.entries(stage)
        return e[0] if e else None

    def prune(self, stage: str, keep: int = 3, protect: Iterable[str] = ()) -> list[str]:
        """Keep the ``keep`` newest complete entries (and those in ``protect``); remove the rest.

        Also removes incomplete entries, leftovers of replaced entries, and temp folders of
        writers that crashed (untouched for ``STALE_TMP_S``). Returns the removed keys.
        """
        if keep < 0:
            raise ValueError("prune: keep must be ≥ 0")
        protected = set(protect)
        sdir = self.stage_dir(stage)
        complete = self.entries(stage)
        complete_names = {k for k, _ in complete}
        removed = [k for k, _ in complete[keep:] if k not in protected]
        for k in removed:
            _rmtree(sdir / k)
        try:
            children = list(sdir.iterdir())
        except OSError:
            return removed
        now = time.time()
        for child in children:
            if not child.is_dir():
                continue
            name = child.name
            if name.startswith(OLD_PREFIX):
                _rmtree(child)
            elif name.startswith(TMP_PREFIX):
                if now - _newest_mtime(child) > STALE_TMP_S:
                    _rmtree(child)
            elif _NAME.match(name) and name not in complete_names:
                _rmtree(child)  # incomplete: never a writer's folder (those are .tmp-)
        return removed

    def clear(self, stage: str | None = None) -> None:
        """Remove one stage's entries, or every stage and the fingerprint memo.

        Not while a stage is writing into this cache: its result would fail to install.
        """
        if stage is not None:
            _rmtree(self.stage_dir(stage))
            return
        try:
            children = list(self.root.iterdir())
        except OSError:
            return
        for child in children:
            if child.is_dir() and _NAME.match(child.name):
                _rmtree(child)
        with contextlib.suppress(OSError):
            (self.root / INDEX_FILE).unlink()


def _newest_mtime(folder: Path) -> float:
    newest = 0.0
    for dirpath, _dirs, names in os.walk(folder):
        for p in [dirpath, *(os.path.join(dirpath, n) for n in names)]:
            with contextlib.suppress(OSError):
                newest = max(newest, os.stat(p).st_mtime)
    return newest
