"""The project model and its ``project.json``: strict loading, atomic saving with a ``.bak``.

A project is a folder: ``project.json`` (this module), ``project.json.bak`` (the previous good
save) and ``cache/`` (stage outputs, :mod:`engine.project.cache`). Paths inside the file are
stored relative to the folder where that keeps working when the folder is moved together with its
media, so ``root`` itself is never written: it is wherever the file was found.

Loading checks every field and names it in the error (``objects[2].keyframes[0].rotation: expected
4 numbers, got 3``) because users hand-edit these files. Unknown keys are kept in ``extra`` dicts and
written back, so a file touched by a newer panocomp of the same schema loses nothing.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path, PurePath
from typing import Any, NoReturn

from ..atomic import atomic_write_bytes, atomic_write_text
from ..errors import InputError
from ..geometry.rotations import quat_canonical

SCHEMA_VERSION = 1
PROJECT_FILE = "project.json"
BACKUP_SUFFIX = ".bak"
CACHE_DIR = "cache"
NEW_PROJECT_HINT = "run `panocomp new PROJECT_DIR VIDEO` to create a project"
ASSET_SUFFIXES = (".glb", ".gltf")
# A media path is stored relative when it is inside the project folder or at most this many
# folders above it (the video next to the project folder: "../clip.mp4", "../media/clip.mp4").
# Farther away it is stored absolute: a "../../../mnt/media/clip.mp4" breaks as soon as either
# side moves, an absolute path only when the media moves.
MAX_RELATIVE_UP = 1


# --------------------------------------------------------------------------------------------
# validation helpers: each takes the file (for the error) and the field path (``where``)


class _NewerSchema(InputError):
    """project.json was written by a newer panocomp (its backup is no fix for that)."""


class _DuplicateKey(ValueError):
    pass


def _fail(path: Path, where: str, message: str) -> NoReturn:
    raise InputError(f"{where}: {message}" if where else message, path)


def _join(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def _describe(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f"a string {v[:40]!r}" + ("…" if len(v) > 40 else "")
    if isinstance(v, (list, tuple)):
        return f"a list of {len(v)}"
    if isinstance(v, dict):
        return "an object"
    if isinstance(v, float) and not math.isfinite(v):
        return "NaN" if math.isnan(v) else ("Infinity" if v > 0 else "-Infinity")
    return repr(v)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _number(v: Any, path: Path, where: str) -> float:
    if not _is_number(v):
        _fail(path, where, f"expected a number, got {_describe(v)}")
    try:
        f = float(v)
    except OverflowError:
        _fail(path, where, "number is too large")
    if not math.isfinite(f):
        _fail(path, where, f"must be finite, got {_describe(f)}")
    return f


def _integer(v: Any, path: Path, where: str, minimum: int) -> int:
    if isinstance(v, float) and v.is_integer():
        v = int(v)
    if not isinstance(v, int) or isinstance(v, bool):
        _fail(path, where, f"expected a whole number, got {_describe(v)}")
    if v < minimum:
        _fail(path, where, f"must be at least {minimum}, got {v}")
    return v


def _string(v: Any, path: Path, where: str, nonempty: bool = True) -> str:
    if not isinstance(v, str):
        _fail(path, where, f"expected a string, got {_describe(v)}")
    if nonempty and not v.strip():
        _fail(path, where, "must not be empty")
    return v


def _boolean(v: Any, path: Path, where: str) -> bool:
    if not isinstance(v, bool):
        _fail(path, where, f"expected true or false, got {_describe(v)}")
    return v


def _mapping(v: Any, path: Path, where: str) -> dict:
    if not isinstance(v, dict):
        _fail(path, where or "top level", f"expected an object, got {_describe(v)}")
    return v


def _vector(v: Any, n: int, path: Path, where: str) -> list[float]:
    if not isinstance(v, (list, tuple)):
        _fail(path, where, f"expected {n} numbers, got {_describe(v)}")
    if len(v) != n:
        _fail(path, where, f"expected {n} numbers, got {len(v)}")
    return [_number(x, path, f"{where}[{i}]") for i, x in enumerate(v)]


def _quaternion(v: Any, path: Path, where: str) -> list[float]:
    q = _vector(v, 4, path, where)
    try:
        return _canonical_quat(q)
    except ValueError:
        _fail(path, where, "the zero quaternion is not a rotation "
                           "(x, y, z, w; [0, 0, 0, 1] is no rotation)")


def _scale(v: Any, path: Path, where: str) -> list[float]:
    s = _vector(v, 3, path, where)
    for i, x in enumerate(s):
        if x == 0.0:
            _fail(path, f"{where}[{i}]", "a scale of 0 makes the object vanish; use visible: false")
    return s


def _json_value(v: Any, path: Path, where: str) -> Any:
    """A free-form JSON value (video_info, export, unknown keys), checked for NaN/inf."""
    if v is None or isinstance(v, (bool, str)):
        return v
    if _is_number(v):
        if isinstance(v, float):
            return _number(v, path, where)
        return v
    if isinstance(v, (list, tuple)):
        return [_json_value(x, path, f"{where}[{i}]") for i, x in enumerate(v)]
    if isinstance(v, dict):
        out = {}
        for k, x in v.items():
            if not isinstance(k, str):
                _fail(path, where, f"object keys must be strings, got {_describe(k)}")
            out[k] = _json_value(x, path, _join(where, k))
        return out
    _fail(path, where, f"not a JSON value ({type(v).__name__})")


def _extra(d: dict, known: frozenset[str], path: Path, where: str) -> dict[str, Any]:
    return {k: _json_value(v, path, _join(where, k)) for k, v in d.items() if k not in known}


def _sorted_json(v: Any) -> Any:
    """Free-form dicts with sorted keys, so the file's bytes depend only on its content."""
    if isinstance(v, dict):
        return {k: _sorted_json(v[k]) for k in sorted(v)}
    if isinstance(v, (list, tuple)):
        return [_sorted_json(x) for x in v]
    return v


def _canonical_quat(q: list[float]) -> list[float]:
    """Unit, w ≥ 0 (engine.geometry's rule), and unchanged bit for bit if it already is.

    Keeping an already-canonical quaternion exactly makes save → load → save a fixed point.
    """
    c = [float(x) for x in quat_canonical(q)]
    sign = 1.0 if sum(a * b for a, b in zip(q, c)) >= 0 else -1.0
    flipped = [sign * float(x) for x in q]
    if max(abs(a - b) for a, b in zip(flipped, c)) <= 1e-12:
        return flipped
    return c


def _timestamp(v: Any, path: Path, where: str) -> str:
    s = _string(v, path, where, nonempty=False)
    if s:
        try:
            datetime.fromisoformat(s)
        except ValueError:
            _fail(path, where, f"not an ISO 8601 timestamp: {s!r}")
    return s


def now_iso() -> str:
    """UTC now, to the second (``created``/``modified``)."""
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


# --------------------------------------------------------------------------------------------
# the model


def _floats(v, n: int, name: str) -> list[float]:
    out = [float(x) for x in v]
    if len(out) != n:
        raise ValueError(f"{name}: expected {n} numbers, got {len(out)}")
    return out


@dataclass
class Keyframe:
    """An object's transform at a video time (seconds); the editor interpolates between them."""

    time: float
    position: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    rotation: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 1.0])  # x, y, z, w
    scale: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])
    extra: dict[str, Any] = field(default_factory=dict)

    _KNOWN = frozenset({"time", "position", "rotation", "scale"})

    def __post_init__(self) -> None:
        self.time = float(self.time)
        self.position = _floats(self.position, 3, "position")
        self.rotation = _canonical_quat(_floats(self.rotation, 4, "rotation"))
        self.scale = _floats(self.scale, 3, "scale")

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"time": self.time, "position": list(self.position),
                             "rotation": list(self.rotation), "scale": list(self.scale)}
        d.update(_sorted_json({k: v for k, v in self.extra.items() if k not in d}))
        return d

    @classmethod
    def from_dict(cls, d: Any, path: str | os.PathLike, where: str = "keyframe") -> "Keyframe":
        path = Path(path)
        d = _mapping(d, path, where)
        if "time" not in d:
            _fail(path, _join(where, "time"), "missing")
        t = _number(d["time"], path, _join(where, "time"))
        if t < 0:
            _fail(path, _join(where, "time"), f"must be ≥ 0 seconds, got {t!r}")
        return cls(
            time=t,
            position=_vector(d.get("position", [0, 0, 0]), 3, path, _join(where, "position")),
            rotation=_quaternion(d.get("rotation", [0, 0, 0, 1]), path, _join(where, "rotation")),
            scale=_scale(d.get("scale", [1, 1, 1]), path, _join(where, "scale")),
            extra=_extra(d, cls._KNOWN, path, where),
        )


@dataclass
class SceneObject:
    """A glTF asset placed in the world frame (y up, metres), optionally animated by keyframes."""

    id: str
    name: str
    asset: str  # .glb/.gltf, relative to the project folder where possible (Project.store_path)
    position: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    rotation: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 1.0])  # x, y, z, w
    scale: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])
    visible: bool = True
    cast_shadows: bool = True
    keyframes: list[Keyframe] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)

    _KNOWN = frozenset({"id", "name", "asset", "position", "rotation", "scale", "visible",
                        "cast_shadows", "keyframes"})

    def __post_init__(self) -> None:
        self.position = _floats(self.position, 3, "position")
        self.rotation = _canonical_quat(_floats(self.rotation, 4, "rotation"))
        self.scale = _floats(self.scale, 3, "scale")
        self.keyframes = list(self.keyframes)

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "id": self.id, "name": self.name, "asset": self.asset,
            "position": list(self.position), "rotation": list(self.rotation),
            "scale": list(self.scale), "visible": bool(self.visible),
            "cast_shadows": bool(self.cast_shadows),
            "keyframes": [k.to_dict() for k in self.keyframes],
        }
        d.update(_sorted_json({k: v for k, v in self.extra.items() if k not in d}))
        return d

    @classmethod
    def from_dict(cls, d: Any, path: str | os.PathLike, where: str = "object") -> "SceneObject":
        path = Path(path)
        d = _mapping(d, path, where)
        for required in ("id", "asset"):
            if required not in d:
                _fail(path, _join(where, required), "missing")
        asset = _string(d["asset"], path, _join(where, "asset"))
        if not asset.lower().endswith(ASSET_SUFFIXES):
            _fail(path, _join(where, "asset"), f"expected a .glb or .gltf file, got {asset!r}")
        kfs_raw = d.get("keyframes", [])
        if not isinstance(kfs_raw, list):
            _fail(path, _join(where, "keyframes"), f"expected a list, got {_describe(kfs_raw)}")
        kfs = [Keyframe.from_dict(k, path, f"{_join(where, 'keyframes')}[{i}]")
               for i, k in enumerate(kfs_raw)]
        for i in range(1, len(kfs)):
            if kfs[i].time <= kfs[i - 1].time:
                _fail(path, f"{_join(where, 'keyframes')}[{i}].time",
                      f"{kfs[i].time!r} s is not after keyframes[{i - 1}].time "
                      f"{kfs[i - 1].time!r} s (keyframes must be in increasing time order)")
        return cls(
            id=_string(d["id"], path, _join(where, "id")),
            name=_string(d.get("name", ""), path, _join(where, "name"), nonempty=False),
            asset=asset,
            position=_vector(d.get("position", [0, 0, 0]), 3, path, _join(where, "position")),
            rotation=_quaternion(d.get("rotation", [0, 0, 0, 1]), path, _join(where, "rotation")),
            scale=_scale(d.get("scale", [1, 1, 1]), path, _join(where, "scale")),
            visible=_boolean(d.get("visible", True), path, _join(where, "visible")),
            cast_shadows=_boolean(d.get("cast_shadows", True), path, _join(where, "cast_shadows")),
            keyframes=kfs,
            extra=_extra(d, cls._KNOWN, path, where),
        )


ITM_METHODS = ("auto", "blend", "learned", "classical", "gamma")
LEVEL_MODES = ("auto", "ground", "vertical_lines", "camera")   # lighting/levelling.py
"""HDR recovery of the probe frames (lighting.itm): auto = the benchmark's winner."""
MAX_LIGHTS = 8


@dataclass
class Settings:
    """Per-project choices; ``None`` means "let the stage decide" (from the video, by default)."""

    working_width: int | None = None      # equirect width the stages work at, pixels
    camera_height_m: float | None = None  # camera above the floor: fixes the metric scale
    probe_segments: int | None = None     # light-probe segments along the trajectory
    mask: str | None = None               # mask image (white = usable), camera frame, as stored
    track_nadir_mask_deg: float = 0.0     # tracking ignores features this close to the nadir
    nadir_mask_deg: float | None = None   # probes: the operator/tripod cap that is filled (20°)
    ground_selection: list[int] | None = None  # indices into points.ply: the floor, user-picked
    lights: list[dict[str, Any]] | None = None  # user-placed lights (levelled world): none estimated
    max_lights: int = 1                   # how many dominant lights to estimate
    probe_width: int | None = None        # probe equirect width (1024)
    itm_method: str = "auto"              # one of ITM_METHODS
    level: str = "auto"                   # horizon from: one of LEVEL_MODES
    export: dict[str, Any] = field(default_factory=dict)  # codec, bitrate, … (free-form)
    extra: dict[str, Any] = field(default_factory=dict)

    _KNOWN = frozenset({"working_width", "camera_height_m", "probe_segments", "mask",
                        "track_nadir_mask_deg", "nadir_mask_deg", "ground_selection", "lights",
                        "max_lights", "probe_width", "itm_method", "level", "export"})

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"working_width": self.working_width,
                             "camera_height_m": self.camera_height_m,
                             "probe_segments": self.probe_segments,
                             "mask": self.mask,
                             "track_nadir_mask_deg": self.track_nadir_mask_deg,
                             "nadir_mask_deg": self.nadir_mask_deg,
                             "ground_selection": None if self.ground_selection is None
                             else list(self.ground_selection),
                             "lights": None if self.lights is None else _sorted_json(self.lights),
                             "max_lights": self.max_lights,
                             "probe_width": self.probe_width,
                             "itm_method": self.itm_method,
                             "level": self.level,
                             "export": _sorted_json(self.export)}
        d.update(_sorted_json({k: v for k, v in self.extra.items() if k not in d}))
        return d

    @classmethod
    def from_dict(cls, d: Any, path: str | os.PathLike, where: str = "settings") -> "Settings":
        path = Path(path)
        d = _mapping(d, path, where)

        def opt(name: str, check):
            v = d.get(name)
            return None if v is None else check(v, path, _join(where, name))

        def angle(v, p, w):
            a = _number(v, p, w)
            if not 0.0 <= a < 90.0:
                _fail(p, w, f"must be in [0, 90) degrees, got {a!r}")
            return a

        def indices(v, p, w):
            if not isinstance(v, list):
                _fail(p, w, f"expected a list of point indices, got {_describe(v)}")
            return [_integer(x, p, f"{w}[{i}]", 0) for i, x in enumerate(v)]

        def lights(v, p, w):
            if not isinstance(v, list):
                _fail(p, w, f"expected a list of lights, got {_describe(v)}")
            out = [_json_value(_mapping(x, p, f"{w}[{i}]"), p, f"{w}[{i}]") for i, x in enumerate(v)]
            for i, x in enumerate(out):
                if "direction" not in x:
                    _fail(p, f"{w}[{i}].direction", "missing (a light needs a direction [x, y, z])")
                _vector(x["direction"], 3, p, f"{w}[{i}].direction")
            return out

        def one_of(choices):
            def check(v, p, w):
                m = _string(v, p, w)
                if m not in choices:
                    _fail(p, w, f"unknown value {m!r}; valid: {', '.join(choices)}")
                return m
            return check

        height = opt("camera_height_m", _number)
        if height is not None and height <= 0:
            _fail(path, _join(where, "camera_height_m"), f"must be > 0 metres, got {height!r}")
        max_lights = opt("max_lights", lambda v, p, w: _integer(v, p, w, 1))
        if max_lights is not None and max_lights > MAX_LIGHTS:
            _fail(path, _join(where, "max_lights"), f"at most {MAX_LIGHTS}, got {max_lights}")
        export = d.get("export", {})
        _mapping(export, path, _join(where, "export"))
        return cls(
            working_width=opt("working_width", lambda v, p, w: _integer(v, p, w, 1)),
            camera_height_m=height,
            probe_segments=opt("probe_segments", lambda v, p, w: _integer(v, p, w, 1)),
            mask=opt("mask", _string),
            track_nadir_mask_deg=opt("track_nadir_mask_deg", angle) or 0.0,
            nadir_mask_deg=opt("nadir_mask_deg", angle),
            ground_selection=opt("ground_selection", indices),
            lights=opt("lights", lights),
            max_lights=1 if max_lights is None else max_lights,
            probe_width=opt("probe_width", lambda v, p, w: _integer(v, p, w, 64)),
            itm_method=opt("itm_method", one_of(ITM_METHODS)) or "auto",
            level=opt("level", one_of(LEVEL_MODES)) or "auto",
            export=_json_value(export, path, _join(where, "export")),
            extra=_extra(d, cls._KNOWN, path, where),
        )


def _portable_path(target: str | os.PathLike, base: Path) -> str:
    """Relative (POSIX slashes) when ``target`` is inside or next to ``base``, else absolute."""
    target = os.path.abspath(target)
    try:
        rel = os.path.relpath(target, base)
    except ValueError:  # another drive (Windows)
        return target
    parts = PurePath(rel).parts
    ups = 0
    while ups < len(parts) and parts[ups] == os.pardir:
        ups += 1
    if ups > MAX_RELATIVE_UP or ups == len(parts):
        return target
    return PurePath(rel).as_posix()


@dataclass
class Project:
    """A project folder's state. ``root`` is not stored: it is where project.json was found."""

    root: Path
    video: str  # as stored: relative to root where possible, else absolute
    settings: Settings = field(default_factory=Settings)
    objects: list[SceneObject] = field(default_factory=list)
    video_info: dict[str, Any] = field(default_factory=dict)  # cached probe result
    created: str = ""   # ISO 8601, UTC
    modified: str = ""  # ISO 8601, UTC; set by save_project
    extra: dict[str, Any] = field(default_factory=dict)

    _KNOWN = frozenset({"schema_version", "video", "video_info", "settings", "objects",
                        "created", "modified"})

    def __post_init__(self) -> None:
        self.root = Path(os.path.abspath(self.root))

    @property
    def json_path(self) -> Path:
        return self.root / PROJECT_FILE

    @property
    def backup_path(self) -> Path:
        return self.root / (PROJECT_FILE + BACKUP_SUFFIX)

    @property
    def cache_dir(self) -> Path:
        return self.root / CACHE_DIR

    @property
    def video_path(self) -> Path:
        return self.resolve(self.video)

    def resolve(self, stored: str) -> Path:
        """A path as stored in the file (relative to root, or absolute) as an absolute Path."""
        return Path(os.path.normpath(self.root / stored))

    def store_path(self, path: str | os.PathLike) -> str:
        """How a media path is written: relative when inside/next to the folder, else absolute."""
        return _portable_path(path, self.root)

    def set_video(self, path: str | os.PathLike) -> None:
        """Relink the video (e.g. after it was moved), stored by :meth:`store_path`'s rule."""
        self.video = self.store_path(path)

    def get_object(self, object_id: str) -> SceneObject | None:
        return next((o for o in self.objects if o.id == object_id), None)

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "schema_version": SCHEMA_VERSION,
            "video": self.video,
            "video_info": _sorted_json(self.video_info),
            "settings": self.settings.to_dict(),
            "objects": [o.to_dict() for o in self.objects],
            "created": self.created,
            "modified": self.modified,
        }
        d.update(_sorted_json({k: v for k, v in self.extra.items() if k not in d}))
        return d

    @classmethod
    def from_dict(cls, d: Any, path: str | os.PathLike) -> "Project":
        """Validate a parsed project.json; ``path`` is the file (its folder becomes ``root``)."""
        path = Path(os.path.abspath(path))
        d = _mapping(d, path, "")
        if "schema_version" not in d:
            _fail(path, "schema_version", "missing (is this a panocomp project.json?)")
        version = d["schema_version"]
        if not isinstance(version, int) or isinstance(version, bool):
            _fail(path, "schema_version", f"expected a whole number, got {_describe(version)}")
        if version > SCHEMA_VERSION:
            raise _NewerSchema(f"schema_version {version}: made by a newer panocomp (this one "
                               f"reads up to {SCHEMA_VERSION}); update panocomp to open it", path)
        if version < 1:
            _fail(path, "schema_version", f"unsupported version {version}")
        if "video" not in d:
            _fail(path, "video", "missing (the path of the 360° video)")
        objects_raw = d.get("objects", [])
        if not isinstance(objects_raw, list):
            _fail(path, "objects", f"expected a list, got {_describe(objects_raw)}")
        objects = [SceneObject.from_dict(o, path, f"objects[{i}]")
                   for i, o in enumerate(objects_raw)]
        seen: dict[str, int] = {}
        for i, o in enumerate(objects):
            if o.id in seen:
                _fail(path, f"objects[{i}].id",
                      f"duplicate id {o.id!r} (objects[{seen[o.id]}] has it too)")
            seen[o.id] = i
        video_info = d.get("video_info", {})
        _mapping(video_info, path, "video_info")
        return cls(
            root=path.parent,
            video=_string(d["video"], path, "video"),
            settings=Settings.from_dict(d.get("settings", {}), path, "settings"),
            objects=objects,
            video_info=_json_value(video_info, path, "video_info"),
            created=_timestamp(d.get("created", ""), path, "created"),
            modified=_timestamp(d.get("modified", ""), path, "modified"),
            extra=_extra(d, cls._KNOWN, path, ""),
        )


# --------------------------------------------------------------------------------------------
# files


def _json_file(project_dir_or_json: str | os.PathLike) -> Path:
    p = Path(os.path.abspath(project_dir_or_json))
    if p.is_dir() or (not p.exists() and p.suffix.lower() != ".json"):
        return p / PROJECT_FILE
    return p


def _reject_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    d: dict[str, Any] = {}
    for k, v in pairs:
        if k in d:
            raise _DuplicateKey(k)
        d[k] = v
    return d


def _parse(data: bytes, path: Path) -> Project:
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text (byte {exc.start}); was it overwritten?", path) from None
    try:
        raw = json.loads(text, object_pairs_hook=_reject_duplicate_keys)
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}",
                         path) from None
    except _DuplicateKey as exc:
        raise InputError(f"invalid JSON: key {exc.args[0]!r} appears twice in one object",
                         path) from None
    except (ValueError, RecursionError) as exc:
        raise InputError(f"invalid JSON ({exc})", path) from None
    return Project.from_dict(raw, path)


def _read(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"not found; {NEW_PROJECT_HINT}", path) from None
    except OSError as exc:
        raise InputError(f"cannot read ({exc.strerror or exc})", path) from None


def _load_file(path: Path) -> Project:
    return _parse(_read(path), path)


def load_project(project_dir_or_json: str | os.PathLike) -> Project:
    """Read and validate a project (its folder or its project.json).

    A broken project.json is never silently replaced by its backup: the error says the backup is
    valid and how to restore it (or call :func:`restore_backup`), so the user decides.
    """
    path = _json_file(project_dir_or_json)
    try:
        return _load_file(path)
    except _NewerSchema:
        raise
    except InputError as exc:
        backup = path.with_name(path.name + BACKUP_SUFFIX)
        try:
            good = _load_file(backup)
        except InputError:
            raise exc from None
        saved = f", saved {good.modified}" if good.modified else ""
        err = InputError(f"{exc.message}. The backup {backup.name} is valid{saved}: to restore "
                         f"it, copy {backup.name} over {path.name} (in {path.parent})", path)
        err.backup = backup  # type: ignore[attr-defined]  # lets the editor offer "Restore"
        raise err from None


def restore_backup(project_dir_or_json: str | os.PathLike) -> Project:
    """Make the valid ``.bak`` the project.json again (the editor's "Restore backup" button).

    The file being replaced is kept as ``project.json.broken`` so nothing is lost.
    """
    path = _json_file(project_dir_or_json)
    backup = path.with_name(path.name + BACKUP_SUFFIX)
    if not backup.is_file():
        raise InputError("no backup to restore (it is made when a project is saved again)",
                         backup)
    data = _read(backup)
    _parse(data, backup)  # refuse to restore a broken backup
    if path.exists():
        atomic_write_bytes(path.with_name(path.name + ".broken"), path.read_bytes())
    atomic_write_bytes(path, data)
    return _load_file(path)


def _is_good(path: Path) -> bytes | None:
    """The bytes of the current file if it is worth keeping as the backup, else None."""
    try:
        data = path.read_bytes()
    except OSError:
        return None
    try:
        _parse(data, path)
    except _NewerSchema:
        return data  # a newer panocomp's file is good data we cannot read: keep it
    except InputError:
        return None  # never replace a good backup by a broken file
    return data


def save_project(project: Project) -> None:
    """Write project.json atomically; the previous good file becomes ``project.json.bak``.

    The text is validated by reading it back before anything is touched, so a save never writes
    a file that load_project would refuse. ``modified`` (and ``created`` if empty) are updated only
    once the file is in place.
    """
    path = project.json_path
    now = now_iso()
    data = project.to_dict()
    data["created"] = project.created or now
    data["modified"] = now
    text = json.dumps(data, indent=2, ensure_ascii=False) + "\n"
    _parse(text.encode("utf-8"), path)
    project.root.mkdir(parents=True, exist_ok=True)
    old = _is_good(path)
    if old is not None:
        atomic_write_bytes(project.backup_path, old)
    atomic_write_text(path, text)
    project.created, project.modified = data["created"], now


def create_project(project_dir: str | os.PathLike, video_path: str | os.PathLike,
                   video_info: dict | None = None, force: bool = False) -> Project:
    """Make a project folder (with ``cache/``) for a video and save its first project.json.

    The video is stored relative to the folder when it is inside it or next to it (see
    ``MAX_RELATIVE_UP``), else absolute. ``video_info`` is the caller's probe result (the CLI
    passes ``engine.video.probe_video(path).to_dict()``); this module never imports engine.video.
    With ``force`` an existing project.json is replaced (the old one is kept as the .bak).
    """
    root = Path(os.path.abspath(project_dir))
    video = Path(os.path.abspath(video_path))
    if not video.is_file():
        raise InputError("video not found" if not video.exists() else "video is not a file",
                         video)
    if root.exists() and not root.is_dir():
        raise InputError("exists and is not a folder; choose another project folder", root)
    json_path = root / PROJECT_FILE
    if json_path.exists() and not force:
        raise InputError("a project already exists here; open it, choose another folder, or "
                         "pass --force to replace it (the old file is kept as project.json.bak)",
                         json_path)
    if video_info is not None and not isinstance(video_info, dict):
        raise TypeError("create_project: video_info must be a dict or None")
    project = Project(root=root, video=_portable_path(video, root),
                      video_info=dict(video_info or {}))
    try:
        (root / CACHE_DIR).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create the project folder ({exc.strerror or exc})",
                         root) from None
    save_project(project)
    return project
