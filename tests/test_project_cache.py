"""Stage cache: content-based keys, the fingerprint memo, and entries that exist only complete."""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from panocomp.engine.errors import Cancelled, InputError
from panocomp.engine.progress import Progress
from panocomp.engine.project import StageCache, cache_key, fingerprint_file

OLD_NS = 1_600_000_000 * 10**9  # 2020: far outside the "recently modified" window


def make_file(path: Path, data: bytes, mtime_ns: int = OLD_NS) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    os.utime(path, ns=(mtime_ns, mtime_ns))
    return path


class Hashes:
    """The files read for their fingerprint, told by the progress hashing reports (it reports
    ``done == total`` once per file, at its last chunk)."""

    def __init__(self):
        self.done: list[str] = []
        self.progress = Progress(self._report)

    def _report(self, stage: str, done: float, total: float, text: str) -> None:
        if done == total:
            self.done.append(text)

    def __len__(self) -> int:
        return len(self.done)


@pytest.fixture
def hashes():
    return Hashes()


# -------------------------------------------------------------------------------- fingerprints


def test_fingerprint_is_blake2b_of_content(tmp_path):
    f = make_file(tmp_path / "v.mp4", b"abc" * 1000)
    assert fingerprint_file(f) == hashlib.blake2b(b"abc" * 1000, digest_size=32).hexdigest()


def test_memo_skips_rehash_until_file_changes(tmp_path, hashes):
    cdir = tmp_path / "cache"
    f = make_file(tmp_path / "v.mp4", b"frame data")
    h1 = fingerprint_file(f, cdir, hashes.progress)
    assert len(hashes) == 1 and (cdir / "_fingerprints.json").is_file()
    assert fingerprint_file(f, cdir, hashes.progress) == h1 and len(hashes) == 1  # memo hit
    os.utime(f, ns=(OLD_NS + 10**9, OLD_NS + 10**9))  # touched: same content
    assert fingerprint_file(f, cdir, hashes.progress) == h1 and len(hashes) == 2
    make_file(f, b"frame DATA", OLD_NS + 5 * 10**9)  # new content, new mtime
    assert fingerprint_file(f, cdir, hashes.progress) != h1


def test_recently_modified_files_are_not_memoised(tmp_path, hashes):
    cdir = tmp_path / "cache"
    f = tmp_path / "fresh.bin"
    f.write_bytes(b"just written")
    fingerprint_file(f, cdir, hashes.progress)
    fingerprint_file(f, cdir, hashes.progress)
    assert len(hashes) == 2


@pytest.mark.parametrize("junk", [b"", b"{not json", b"[1, 2]", b'{"schema_version": 1, '
                                  b'"entries": {"x": 5}}', b'{"schema_version": 99}'])
def test_corrupt_index_is_ignored_and_rebuilt(tmp_path, junk):
    cdir = tmp_path / "cache"
    cdir.mkdir()
    (cdir / "_fingerprints.json").write_bytes(junk)
    f = make_file(tmp_path / "v.mp4", b"xyz")
    assert fingerprint_file(f, cdir) == fingerprint_file(f)
    index = json.loads((cdir / "_fingerprints.json").read_text())
    assert index["entries"][str(f)]["blake2b"] == fingerprint_file(f)


def test_missing_input_file(tmp_path):
    with pytest.raises(InputError) as info:
        fingerprint_file(tmp_path / "gone.mp4", tmp_path / "cache")
    assert info.value.path == str(tmp_path / "gone.mp4")


def test_hashing_can_be_cancelled(tmp_path):
    f = make_file(tmp_path / "v.bin", b"x" * 10)
    progress = Progress()
    progress.cancel()
    with pytest.raises(Cancelled):
        fingerprint_file(f, progress=progress)


# -------------------------------------------------------------------------------- keys


def test_key_changes_with_params_content_and_upstream(tmp_path):
    cdir = tmp_path / "cache"
    f = make_file(tmp_path / "v.mp4", b"video-1")
    base = cache_key("sfm", {"a": 1, "b": [1.5, "x"]}, [f], ["up1"], cdir)
    assert cache_key("sfm", {"b": [1.5, "x"], "a": 1}, [f], ["up1"], cdir) == base
    assert cache_key("sfm", {"a": 2, "b": [1.5, "x"]}, [f], ["up1"], cdir) != base
    assert cache_key("sfm", {"a": 1.0, "b": [1.5, "x"]}, [f], ["up1"], cdir) != base
    assert cache_key("lighting", {"a": 1, "b": [1.5, "x"]}, [f], ["up1"], cdir) != base
    assert cache_key("sfm", {"a": 1, "b": [1.5, "x"]}, [f], ["up2"], cdir) != base
    assert cache_key("sfm", {"a": 1, "b": [1.5, "x"]}, [f], [], cdir) != base
    assert cache_key("sfm", {"a": 1, "b": [1.5, "x"]}, [], ["up1"], cdir) != base
    make_file(f, b"video-2", OLD_NS + 10**9)
    assert cache_key("sfm", {"a": 1, "b": [1.5, "x"]}, [f], ["up1"], cdir) != base
    make_file(f, b"video-1", OLD_NS + 2 * 10**9)
    assert cache_key("sfm", {"a": 1, "b": [1.5, "x"]}, [f], ["up1"], cdir) == base


def test_touch_keeps_key_and_path_is_not_part_of_it(tmp_path):
    cdir = tmp_path / "cache"
    f = make_file(tmp_path / "v.mp4", b"content")
    k = cache_key("sfm", {}, [f], cache_dir=cdir)
    os.utime(f)  # now: a fresh mtime
    assert cache_key("sfm", {}, [f], cache_dir=cdir) == k
    moved = tmp_path / "moved" / "renamed.mp4"
    moved.parent.mkdir()
    shutil.copy(f, moved)
    assert cache_key("sfm", {}, [moved], cache_dir=cdir) == k


def test_input_order_matters(tmp_path):
    a = make_file(tmp_path / "a", b"A")
    b = make_file(tmp_path / "b", b"B")
    assert cache_key("s", {}, [a, b]) != cache_key("s", {}, [b, a])


def test_float_precision_is_exact():
    assert cache_key("s", {"x": 0.1}) != cache_key("s", {"x": 0.1 + 2**-56})
    assert cache_key("s", {"x": 0.0}) != cache_key("s", {"x": -0.0})
    assert cache_key("s", {"x": True}) != cache_key("s", {"x": 1})


def test_tuples_paths_and_numpy_are_canonical(tmp_path):
    np = pytest.importorskip("numpy")
    assert cache_key("s", {"x": (1, 2)}) == cache_key("s", {"x": [1, 2]})
    assert cache_key("s", {"x": np.float64(0.25), "y": np.arange(3)}) == \
        cache_key("s", {"x": 0.25, "y": [0, 1, 2]})
    assert cache_key("s", {"p": Path("a") / "b"}) == cache_key("s", {"p": os.path.join("a", "b")})


@pytest.mark.parametrize("params, exc", [
    ({"x": float("nan")}, ValueError),
    ({"x": [1, float("inf")]}, ValueError),
    ({1: "a"}, TypeError),
    ({"x": object()}, TypeError),
    ([1, 2], TypeError),
])
def test_bad_params_are_rejected(params, exc):
    with pytest.raises(exc):
        cache_key("s", params)


@pytest.mark.parametrize("stage", ["", "../x", ".tmp-a", "_complete.json", "a/b", 3])
def test_bad_stage_names(stage):
    with pytest.raises(ValueError):
        cache_key(stage, {})


leaves = (st.none() | st.booleans() | st.integers(-10**6, 10**6)
          | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=6))
values = st.recursive(leaves, lambda c: st.lists(c, max_size=3)
                      | st.dictionaries(st.text(max_size=4), c, max_size=3), max_leaves=10)
param_dicts = st.dictionaries(st.text(max_size=6), values, min_size=1, max_size=5)


def _reorder(v, rnd):
    if isinstance(v, dict):
        items = [(k, _reorder(x, rnd)) for k, x in v.items()]
        rnd.shuffle(items)
        return dict(items)
    if isinstance(v, list):
        return [_reorder(x, rnd) for x in v]
    return v


def _positions(v, prefix=()):
    """Every value position below the root, as a path of keys/indices."""
    children = v.items() if isinstance(v, dict) else enumerate(v) if isinstance(v, list) else ()
    for k, x in children:
        yield prefix + (k,)
        yield from _positions(x, prefix + (k,))


def _get(v, path):
    for p in path:
        v = v[p]
    return v


def _normal_form(v):
    """Value identity independent of the implementation: type matters, float by repr."""
    if isinstance(v, dict):
        return ("d", tuple(sorted((k, _normal_form(x)) for k, x in v.items())))
    if isinstance(v, list):
        return ("l", tuple(_normal_form(x) for x in v))
    if isinstance(v, float):
        return ("f", repr(v))
    return (type(v).__name__, v)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(params=param_dicts, data=st.data())
def test_key_is_order_invariant_and_sensitive_to_every_value(params, data):
    key = cache_key("stage", params)
    assert cache_key("stage", _reorder(params, data.draw(st.randoms()))) == key
    path = data.draw(st.sampled_from(list(_positions(params))))
    new = data.draw(values)
    assume(_normal_form(new) != _normal_form(_get(params, path)))
    changed = json.loads(json.dumps(params))
    _get(changed, path[:-1])[path[-1]] = new
    assert cache_key("stage", changed) != key


# -------------------------------------------------------------------------------- StageCache


def fill(folder: Path, text: str = "result") -> None:
    (folder / "poses.tum").write_text(text)
    (folder / "sub").mkdir()
    (folder / "sub" / "points.ply").write_bytes(b"\0" * 100)


def stage_children(cache: StageCache, stage: str) -> list[str]:
    d = cache.stage_dir(stage)
    return sorted(os.listdir(d)) if d.exists() else []


def test_write_then_lookup(tmp_path):
    c = StageCache(tmp_path / "cache")
    assert c.lookup("sfm", "k1") is None
    with c.write("sfm", "k1") as tmp:
        assert tmp.parent == c.stage_dir("sfm") and tmp.name.startswith(".tmp-")
        fill(tmp)
        assert c.lookup("sfm", "k1") is None  # not visible until complete
    hit = c.lookup("sfm", "k1")
    assert hit == tmp_path / "cache" / "sfm" / "k1"
    assert (hit / "poses.tum").read_text() == "result"
    manifest = json.loads((hit / "_complete.json").read_text())
    assert manifest["files"] == {"poses.tum": 6, "sub/points.ply": 100}
    assert stage_children(c, "sfm") == ["k1"]


@pytest.mark.parametrize("exc", [RuntimeError("stage crashed"), Cancelled(), KeyboardInterrupt()])
def test_interrupted_write_leaves_nothing(tmp_path, exc):
    c = StageCache(tmp_path / "cache")
    with pytest.raises(type(exc)):
        with c.write("sfm", "k1") as tmp:
            fill(tmp)
            raise exc
    assert c.lookup("sfm", "k1") is None
    assert stage_children(c, "sfm") == []


def test_interrupted_rewrite_keeps_previous_entry(tmp_path):
    c = StageCache(tmp_path / "cache")
    with c.write("sfm", "k1") as tmp:
        fill(tmp, "old")
    with pytest.raises(Cancelled):
        with c.write("sfm", "k1") as tmp:
            fill(tmp, "new")
            progress = Progress()
            progress.cancel()
            progress.update(1, 2)  # raises Cancelled, as a stage's next step would
    assert (c.lookup("sfm", "k1") / "poses.tum").read_text() == "old"
    assert stage_children(c, "sfm") == ["k1"]


def test_rewrite_replaces_entry(tmp_path):
    c = StageCache(tmp_path / "cache")
    with c.write("sfm", "k1") as tmp:
        fill(tmp, "old")
        (tmp / "stale.txt").write_text("only in old")
    with c.write("sfm", "k1") as tmp:
        fill(tmp, "newer")
    hit = c.lookup("sfm", "k1")
    assert (hit / "poses.tum").read_text() == "newer" and not (hit / "stale.txt").exists()
    assert stage_children(c, "sfm") == ["k1"]


def test_failure_while_installing_keeps_cache_clean(tmp_path, monkeypatch):
    c = StageCache(tmp_path / "cache")
    with c.write("sfm", "k1") as tmp:
        fill(tmp, "old")
    real = os.replace

    def fail_install(src, dst):
        if Path(src).name.startswith(".tmp-"):
            raise OSError(5, "I/O error")
        return real(src, dst)

    monkeypatch.setattr(os, "replace", fail_install)
    with pytest.raises(OSError):
        with c.write("sfm", "k1") as tmp:
            fill(tmp, "new")
    monkeypatch.undo()
    assert (c.lookup("sfm", "k1") / "poses.tum").read_text() == "old"
    assert stage_children(c, "sfm") == ["k1"]


def test_entry_without_manifest_is_absent_and_cleaned(tmp_path):
    c = StageCache(tmp_path / "cache")
    half = c.entry_path("sfm", "k1")
    half.mkdir(parents=True)
    fill(half)
    assert c.lookup("sfm", "k1") is None
    assert not half.exists()


@pytest.mark.parametrize("damage", ["grow", "truncate", "delete", "manifest_garbage",
                                    "manifest_escape"])
def test_damaged_entry_is_absent_and_cleaned(tmp_path, damage):
    c = StageCache(tmp_path / "cache")
    with c.write("sfm", "k1") as tmp:
        fill(tmp)
    hit = c.lookup("sfm", "k1")
    f = hit / "sub" / "points.ply"
    if damage == "grow":
        f.write_bytes(b"\0" * 101)
    elif damage == "truncate":
        f.write_bytes(b"")
    elif damage == "delete":
        f.unlink()
    elif damage == "manifest_garbage":
        (hit / "_complete.json").write_text("{")
    else:
        (hit / "_complete.json").write_text(json.dumps({"files": {"../../x": 1}}))
    assert c.latest("sfm") is None
    assert c.lookup("sfm", "k1") is None
    assert not hit.exists()


def test_reserved_manifest_name(tmp_path):
    c = StageCache(tmp_path / "cache")
    with pytest.raises(ValueError, match="_complete.json"):
        with c.write("sfm", "k1") as tmp:
            (tmp / "_complete.json").write_text("{}")
    assert stage_children(c, "sfm") == []


def test_latest_prune_and_clear(tmp_path):
    c = StageCache(tmp_path / "cache")
    assert c.latest("sfm") is None
    for k in ["k1", "k2", "k3", "k4", "k5"]:
        with c.write("sfm", k) as tmp:
            fill(tmp, k)
        time.sleep(0.002)
    with c.write("lighting", "L1") as tmp:
        fill(tmp)
    key, path = c.latest("sfm")
    assert key == "k5" and (path / "poses.tum").read_text() == "k5"
    assert [k for k, _ in c.entries("sfm")] == ["k5", "k4", "k3", "k2", "k1"]

    stale = c.stage_dir("sfm") / ".tmp-crashed"
    stale.mkdir()
    make_file(stale / "part.bin", b"x")
    os.utime(stale, ns=(OLD_NS, OLD_NS))
    running = c.stage_dir("sfm") / ".tmp-running"
    running.mkdir()
    (c.stage_dir("sfm") / "half").mkdir()

    removed = c.prune("sfm", keep=2, protect=["k1"])
    assert sorted(removed) == ["k2", "k3"]
    assert stage_children(c, "sfm") == [".tmp-running", "k1", "k4", "k5"]
    assert c.lookup("lighting", "L1") is not None

    c.clear("sfm")
    assert c.latest("sfm") is None and c.lookup("lighting", "L1") is not None
    f = make_file(tmp_path / "v.mp4", b"v")
    c.fingerprint(f)
    assert (c.root / "_fingerprints.json").exists()
    c.clear()
    assert c.lookup("lighting", "L1") is None and not (c.root / "_fingerprints.json").exists()


def test_stage_cache_key_uses_memo(tmp_path, hashes):
    c = StageCache(tmp_path / "cache")
    f = make_file(tmp_path / "v.mp4", b"v" * 100)
    k = c.key("sfm", {"w": 1024}, [f], progress=hashes.progress)
    assert c.key("sfm", {"w": 1024}, [f], progress=hashes.progress) == k == \
        cache_key("sfm", {"w": 1024}, [f], progress=hashes.progress)
    assert len(hashes) == 2  # two c.key calls hashed once; the plain cache_key once


def test_upstream_chain_invalidates_downstream(tmp_path):
    c = StageCache(tmp_path / "cache")
    f = make_file(tmp_path / "v.mp4", b"video")
    sfm1 = c.key("sfm", {"w": 1024}, [f])
    sfm2 = c.key("sfm", {"w": 2048}, [f])
    assert c.key("lighting", {"n": 4}, [f], [sfm1]) != c.key("lighting", {"n": 4}, [f], [sfm2])


def test_invalid_names_in_stage_cache(tmp_path):
    c = StageCache(tmp_path / "cache")
    for bad in ["../evil", ".tmp-x", "", "a/b"]:
        with pytest.raises(ValueError):
            c.lookup("sfm", bad)
        with pytest.raises(ValueError):
            c.lookup(bad, "k")


def test_atomic_writes_give_ordinary_file_modes(tmp_path):
    """mkstemp's temp files are 0600; what lands must be readable like any file the user makes
    (0666 less the umask), and a rewrite keeps the mode the file already had."""
    import os

    from panocomp.engine.atomic import atomic_write_text

    mask = os.umask(0o022)
    os.umask(mask)
    new = tmp_path / "new.json"
    atomic_write_text(new, "{}")
    assert new.stat().st_mode & 0o777 == 0o666 & ~mask
    os.chmod(new, 0o640)
    atomic_write_text(new, "[]")
    assert new.stat().st_mode & 0o777 == 0o640 and new.read_text() == "[]"
