"""A project open for editing: the scene a user edits, with change events (psygnal, as napari's
layers have), the play head, the selection, and saving — Qt-free, so the CLI, the tests and the
editor share it. The editor's panels and viewport observe the events; its undo stack applies
:mod:`.edits` through :meth:`SceneDocument.apply` / :meth:`SceneDocument.revert`.

Every change to the scene goes through the three mutators (``insert``, ``remove``, ``replace``)
or ``replace_settings``; each emits one event, so an observer never misses an edit and never has
to poll. Objects are pydantic models: an edit swaps a whole object for a new one (``replace``),
never mutates one in place, so a before/after pair is all an undo needs.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Iterable

from psygnal import Signal

from panocomp.engine.atomic import atomic_write_text
from panocomp.engine.errors import InputError
from panocomp.engine.project import Project, SceneObject, load_project, save_project
from panocomp.engine.project.model import Settings

AUTOSAVE_FILE = "project.autosave.json"   # next to project.json; newer than it after a crash
_OBJECT_FIELDS = tuple(SceneObject.model_fields)


def autosave_path(root: str | os.PathLike) -> Path:
    return Path(root) / AUTOSAVE_FILE


def recovery_available(root: str | os.PathLike) -> bool:
    """Whether an autosave newer than project.json is waiting (the editor offers to recover it)."""
    side, main = autosave_path(root), Path(root) / "project.json"
    return side.is_file() and (not main.is_file() or side.stat().st_mtime > main.stat().st_mtime)


class SceneDocument:
    """The project being edited and what the editor shows of it. ``frame`` is the play head
    (video frame), ``selection`` the ids of the selected objects, ``dirty`` unsaved edits."""

    object_added = Signal(str)               # id
    object_removed = Signal(str)             # id
    object_changed = Signal(str, tuple)      # id, the names of the fields that changed
    settings_changed = Signal(tuple)         # the names of the settings that changed
    selection_changed = Signal(tuple)        # ids
    frame_changed = Signal(int)
    dirty_changed = Signal(bool)
    saved = Signal(object)                   # the project.json path
    results_changed = Signal()               # stage outputs appeared or went stale (notify_results)

    def __init__(self, project: Project):
        self.project = project
        self._frame = 0
        self._selection: tuple[str, ...] = ()
        self._dirty = False

    @classmethod
    def open(cls, path: str | os.PathLike, recover: bool = False) -> "SceneDocument":
        """The project at ``path`` (folder or project.json); ``recover``: its autosave instead,
        which leaves the document dirty until saved over project.json."""
        project = load_project(path)
        if not recover:
            return cls(project)
        side = autosave_path(project.root)
        recovered = load_project(side)
        doc = cls(Project.from_document(recovered.model_dump(warnings=False), project.json_path))
        doc._set_dirty(True)
        return doc

    # -- the video and the play head ------------------------------------------------------------

    @property
    def fps(self) -> float:
        return float((self.project.video_info or {}).get("fps") or 30.0)

    @property
    def frame_count(self) -> int:
        return max(1, int((self.project.video_info or {}).get("frame_count") or 1))

    @property
    def frame(self) -> int:
        return self._frame

    @property
    def time(self) -> float:
        """The play head in video seconds (keyframes and glTF animations run on this clock)."""
        return self._frame / self.fps

    def set_frame(self, frame: int) -> None:
        frame = min(max(int(frame), 0), self.frame_count - 1)
        if frame != self._frame:
            self._frame = frame
            self.frame_changed.emit(frame)

    # -- the scene ------------------------------------------------------------------------------

    @property
    def objects(self) -> list[SceneObject]:
        return self.project.objects

    def object(self, object_id: str) -> SceneObject:
        for obj in self.project.objects:
            if obj.id == object_id:
                return obj
        raise KeyError(object_id)

    def index_of(self, object_id: str) -> int:
        return next(i for i, o in enumerate(self.project.objects) if o.id == object_id)

    def insert(self, obj: SceneObject, index: int | None = None) -> None:
        if any(o.id == obj.id for o in self.project.objects):
            raise ValueError(f"an object with id {obj.id!r} is already in the scene")
        objects = list(self.project.objects)
        objects.insert(len(objects) if index is None else index, obj)
        self.project.objects = objects
        self._set_dirty(True)
        self.object_added.emit(obj.id)

    def remove(self, object_id: str) -> tuple[SceneObject, int]:
        """Take an object out; returns it and where it was (for undo)."""
        index = self.index_of(object_id)
        objects = list(self.project.objects)
        obj = objects.pop(index)
        self.project.objects = objects
        if object_id in self._selection:
            self.select(i for i in self._selection if i != object_id)
        self._set_dirty(True)
        self.object_removed.emit(object_id)
        return obj, index

    def replace(self, obj: SceneObject) -> None:
        """Put ``obj`` in the place of the object with its id (which keeps its place)."""
        index = self.index_of(obj.id)
        old = self.project.objects[index]
        changed = tuple(f for f in _OBJECT_FIELDS if getattr(old, f) != getattr(obj, f))
        if not changed:
            return
        objects = list(self.project.objects)
        objects[index] = obj
        self.project.objects = objects
        self._set_dirty(True)
        self.object_changed.emit(obj.id, changed)

    def replace_settings(self, settings: Settings) -> None:
        old = self.project.settings
        changed = tuple(f for f in type(old).model_fields if getattr(old, f) != getattr(settings, f))
        if not changed:
            return
        self.project.settings = settings
        self._set_dirty(True)
        self.settings_changed.emit(changed)

    def free_name(self, wanted: str) -> str:
        """``wanted``, or ``wanted_2``, ``wanted_3`` … whichever no object uses as id or name."""
        from .scene_edit import free_name

        return free_name(self.project, wanted)

    # -- selection and edits --------------------------------------------------------------------

    @property
    def selection(self) -> tuple[str, ...]:
        return self._selection

    def select(self, ids: Iterable[str]) -> None:
        known = {o.id for o in self.objects}
        ids = tuple(dict.fromkeys(i for i in ids if i in known))
        if ids != self._selection:
            self._selection = ids
            self.selection_changed.emit(ids)

    def apply(self, edit) -> None:
        """Do an :mod:`.edits` edit (the editor's QUndoCommand.redo calls this)."""
        edit.do(self)

    def revert(self, edit) -> None:
        edit.undo(self)

    def notify_results(self) -> None:
        """Say that the stages' outputs changed (a background stage finished)."""
        self.results_changed.emit()

    # -- saving ---------------------------------------------------------------------------------

    @property
    def dirty(self) -> bool:
        return self._dirty

    def _set_dirty(self, dirty: bool) -> None:
        if dirty != self._dirty:
            self._dirty = dirty
            self.dirty_changed.emit(dirty)

    def save(self) -> Path:
        """project.json, atomically (with its .bak); the autosave is no longer needed."""
        save_project(self.project)
        autosave_path(self.project.root).unlink(missing_ok=True)
        self._set_dirty(False)
        self.saved.emit(self.project.json_path)
        return self.project.json_path

    def save_as(self, folder: str | os.PathLike) -> Path:
        """The project in another folder: its paths re-stored relative to it, its stage cache
        carried over (hard links where the file system allows, else copies), so nothing re-runs."""
        folder = Path(os.path.abspath(folder))
        if (folder / "project.json").exists() and folder != self.project.root:
            raise InputError("a project already exists in this folder; choose another", folder)
        old = self.project
        data = old.model_dump(warnings=False)
        project = Project.from_document(data, folder / "project.json")
        project.video = project.store_path(old.video_path)
        project.objects = [o.model_copy(update={"asset": project.store_path(old.root / o.asset)})
                           for o in old.objects]
        if old.settings.mask:
            project.settings.mask = project.store_path(old.root / old.settings.mask)
        folder.mkdir(parents=True, exist_ok=True)
        if old.cache_dir.is_dir() and not project.cache_dir.exists():
            _link_tree(old.cache_dir, project.cache_dir)
        project.cache_dir.mkdir(parents=True, exist_ok=True)
        self.project = project
        return self.save()

    def autosave(self) -> Path | None:
        """Unsaved edits to the side file (project.json untouched); None when there are none."""
        if not self._dirty:
            return None
        import json

        from panocomp.engine.project.model import SCHEMA_VERSION

        path = autosave_path(self.project.root)
        data = {"schema_version": SCHEMA_VERSION, **self.project.model_dump(warnings=False)}
        atomic_write_text(path, json.dumps(data, indent=2, ensure_ascii=False) + "\n")
        return path

    def discard_autosave(self) -> None:
        autosave_path(self.project.root).unlink(missing_ok=True)


def as_document(target) -> SceneDocument:
    """``target`` if it is a SceneDocument, else a new one on ``target`` (a Project): the CLI's
    one-shot edits go through the same model as the editor's."""
    return target if isinstance(target, SceneDocument) else SceneDocument(target)


def _link_tree(src: Path, dst: Path) -> None:
    def link(a, b):
        try:
            os.link(a, b)
        except OSError:
            shutil.copy2(a, b)

    shutil.copytree(src, dst, copy_function=link)


__all__ = ["SceneDocument", "as_document", "AUTOSAVE_FILE", "autosave_path", "recovery_available"]
