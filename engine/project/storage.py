"""A project on disk: its folder, ``project.json`` read strictly and written atomically with a ``.bak``.

A project is a folder: ``project.json`` (the :mod:`.model` document), ``project.json.bak`` (the
previous good save) and ``cache/`` (stage outputs, :mod:`.cache`). Paths inside the file are stored
relative to the folder where that keeps working when the folder is moved together with its media,
so ``root`` itself is never written: it is wherever the file was found.
"""
from __future__ import annotations

import json
import os
from datetime import datetime, timezone
from pathlib import Path, PurePath
from typing import Any

from pydantic import PrivateAttr

from ..atomic import atomic_write_bytes, atomic_write_text
from ..errors import InputError
from ..schema import validated
from .model import SCHEMA_VERSION, ProjectDocument, SceneObject

PROJECT_FILE = "project.json"
BACKUP_SUFFIX = ".bak"
CACHE_DIR = "cache"
NEW_PROJECT_HINT = "run `panocomp new PROJECT_DIR VIDEO` to create a project"
# A media path is stored relative when it is inside the project folder or at most this many
# folders above it (the video next to the project folder: "../clip.mp4", "../media/clip.mp4").
# Farther away it is stored absolute: a "../../../mnt/media/clip.mp4" breaks as soon as either
# side moves, an absolute path only when the media moves.
MAX_RELATIVE_UP = 1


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


class Project(ProjectDocument):
    """A project folder's document. ``root`` is not stored: it is where project.json was found."""

    _root: Path = PrivateAttr()

    def __init__(self, root: str | os.PathLike | None = None, /, **fields: Any) -> None:
        # root is positional-only: pydantic validates through __init__, and a "root" key in the
        # file is one more unknown key to keep, never the folder
        super().__init__(**fields)
        if root is not None:
            self._root = Path(os.path.abspath(root))

    @classmethod
    def from_document(cls, document: Any, json_path: Path) -> "Project":
        """Validate a parsed project.json (less ``schema_version``) found at ``json_path``."""
        project = validated(cls, document, json_path)
        project._root = json_path.parent
        return project

    @property
    def root(self) -> Path:
        return self._root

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


# --------------------------------------------------------------------------------------------
# reading


class _NewerSchema(InputError):
    """project.json was written by a newer panocomp (its backup is no fix for that)."""


class _DuplicateKey(ValueError):
    pass


def _reject_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    d: dict[str, Any] = {}
    for k, v in pairs:
        if k in d:
            raise _DuplicateKey(k)
        d[k] = v
    return d


def _check_version(raw: Any, path: Path) -> None:
    """Refuse a file this panocomp cannot read before its fields are checked."""
    if not isinstance(raw, dict):
        return  # the model names it
    if "schema_version" not in raw:
        raise InputError("schema_version: missing (is this a panocomp project.json?)", path)
    version = raw["schema_version"]
    if not isinstance(version, int) or isinstance(version, bool):
        raise InputError(f"schema_version: expected a whole number, got {version!r}", path)
    if version > SCHEMA_VERSION:
        raise _NewerSchema(f"schema_version {version}: made by a newer panocomp (this one reads "
                           f"up to {SCHEMA_VERSION}); update panocomp to open it", path)
    if version < 1:
        raise InputError(f"schema_version: unsupported version {version}", path)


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
    _check_version(raw, path)
    if isinstance(raw, dict):
        raw = {k: v for k, v in raw.items() if k != "schema_version"}
    return Project.from_document(raw, path)


def _read(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"not found; {NEW_PROJECT_HINT}", path) from None
    except OSError as exc:
        raise InputError(f"cannot read ({exc.strerror or exc})", path) from None


def _json_file(project_dir_or_json: str | os.PathLike) -> Path:
    p = Path(os.path.abspath(project_dir_or_json))
    if p.is_dir() or (not p.exists() and p.suffix.lower() != ".json"):
        return p / PROJECT_FILE
    return p


def load_project(project_dir_or_json: str | os.PathLike) -> Project:
    """Read and validate a project (its folder or its project.json).

    A broken project.json is never silently replaced by its backup: the error says the backup is
    valid and how to restore it (or call :func:`restore_backup`), so the user decides.
    """
    path = _json_file(project_dir_or_json)
    try:
        return _parse(_read(path), path)
    except _NewerSchema:
        raise
    except InputError as exc:
        backup = path.with_name(path.name + BACKUP_SUFFIX)
        try:
            good = _parse(_read(backup), backup)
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
    return _parse(_read(path), path)


# --------------------------------------------------------------------------------------------
# writing


def now_iso() -> str:
    """UTC now, to the second (``created``/``modified``)."""
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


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
    # in-memory edits are checked by the read-back below, not by the serializer
    data = {"schema_version": SCHEMA_VERSION, **project.model_dump(warnings=False)}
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
    project = Project.from_document({"video": _portable_path(video, root),
                                     "video_info": dict(video_info or {})}, json_path)
    try:
        (root / CACHE_DIR).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create the project folder ({exc.strerror or exc})",
                         root) from None
    save_project(project)
    return project
