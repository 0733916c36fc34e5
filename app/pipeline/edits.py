"""The edits a user makes to a scene, as undoable values: each one knows how to do and undo itself
on a :class:`~.document.SceneDocument`. The editor wraps them in QUndoCommands (one per undo
step; ``merge_key`` lets a whole drag merge into one step), the CLI applies them once and saves.

The builders below (``transform``, ``insert_keyframe`` …) turn what a user did into an edit,
checking it first: an edit that reaches the document is valid (pydantic revalidates every new
object), so do/undo never fail halfway.

Animated channels. A transform channel that has keyframes is animated: editing it at the play
head keys it there (auto-key, as in Unity's record mode), since setting its rest value would do
nothing visible. A channel without keyframes is edited in place.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

from panocomp.engine.project import Keyframe, SceneObject
from panocomp.engine.project.model import Settings
from panocomp.engine.schema import validated

CHANNELS = ("position", "rotation", "scale")


@dataclass
class AddObjects:
    """Objects put into the scene (add, drop, duplicate, paste); undo takes them out."""

    objects: list[SceneObject]
    text: str = ""
    merge_key: str | None = None

    def do(self, doc) -> None:
        for obj in self.objects:
            doc.insert(obj)
        doc.select(o.id for o in self.objects)

    def undo(self, doc) -> None:
        for obj in reversed(self.objects):
            doc.remove(obj.id)


@dataclass
class RemoveObjects:
    """Objects taken out of the scene; undo puts each one back where it was."""

    ids: list[str]
    text: str = ""
    merge_key: str | None = None
    _removed: list[tuple[SceneObject, int]] = field(default_factory=list, repr=False)

    def do(self, doc) -> None:
        self._removed = [doc.remove(i) for i in self.ids]

    def undo(self, doc) -> None:
        for obj, index in reversed(self._removed):
            doc.insert(obj, index)
        doc.select(self.ids)


@dataclass
class ReplaceObject:
    """One object's new state (transform, keyframes, material, name …) for its old one."""

    before: SceneObject
    after: SceneObject
    text: str = ""
    merge_key: str | None = None

    def do(self, doc) -> None:
        doc.replace(self.after)

    def undo(self, doc) -> None:
        doc.replace(self.before)

    def merge(self, other: "ReplaceObject") -> bool:
        """Take in a later edit of the same drag: this one now goes from our before to its after."""
        if other.merge_key is None or other.merge_key != self.merge_key or other.after.id != self.after.id:
            return False
        self.after = other.after
        return True


@dataclass
class ChangeSettings:
    """The project's settings, before and after (lights, probe count, export …)."""

    before: Settings
    after: Settings
    text: str = ""
    merge_key: str | None = None

    def do(self, doc) -> None:
        doc.replace_settings(self.after)

    def undo(self, doc) -> None:
        doc.replace_settings(self.before)

    def merge(self, other: "ChangeSettings") -> bool:
        """Take in a later change of the same drag (a light's handle, a spin box held down)."""
        if other.merge_key is None or other.merge_key != self.merge_key:
            return False
        self.after = other.after
        return True


# --------------------------------------------------------------------------------------------
# builders


def _revalidated(doc, obj: SceneObject, **changes: Any) -> SceneObject:
    """A copy of ``obj`` with ``changes``, checked as if read from project.json."""
    data = obj.model_dump(warnings=False)
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    return validated(SceneObject, data, doc.project.json_path, ("objects", doc.index_of(obj.id)))


def _floats(v) -> list[float]:
    return [float(x) for x in v]


def keyframes_with(obj: SceneObject, time: float, half_frame: float, channels: dict[str, list[float] | None]) -> list:
    """``obj``'s keyframes with ``channels`` keyed at ``time``; a keyframe within half a frame
    of it is that keyframe (its other channels kept)."""
    keys = [k for k in obj.keyframes if abs(k.time - time) >= half_frame]
    old = next((k for k in obj.keyframes if abs(k.time - time) < half_frame), None)
    if old is not None:
        channels = {c: v if v is not None else getattr(old, c) for c, v in channels.items()}
        time = old.time
    merged = Keyframe(time=time, **channels)
    return [k.model_dump(warnings=False) for k in sorted(keys + [merged], key=lambda k: k.time)]


def _animated(obj: SceneObject, channel: str) -> bool:
    return any(getattr(k, channel) is not None for k in obj.keyframes)


def transform(doc, object_id: str, *, position: Sequence[float] | None = None,
              rotation: Sequence[float] | None = None, scale: Sequence[float] | None = None,
              text: str = "Transform", merge_key: str | None = None) -> ReplaceObject:
    """Move / rotate / scale an object (scene units; rotation x,y,z,w) at the play head;
    animated channels are keyed there (see the module docstring)."""
    obj = doc.object(object_id)
    given = {"position": position, "rotation": rotation, "scale": scale}
    changes: dict[str, Any] = {c: _floats(v) for c, v in given.items() if v is not None and not _animated(obj, c)}
    keyed = {c: _floats(v) for c, v in given.items() if v is not None and _animated(obj, c)}
    if keyed:
        changes["keyframes"] = keyframes_with(obj, doc.time, 0.5 / doc.fps,
                                         {c: keyed.get(c) for c in CHANNELS})
    return ReplaceObject(obj, _revalidated(doc, obj, **changes), text, merge_key)


def insert_keyframe(doc, object_id: str, channels: Sequence[str] = CHANNELS) -> ReplaceObject:
    """Key ``channels`` of an object at the play head at their current values (Blender's I)."""
    from panocomp.engine.scene import channel_at

    obj = doc.object(object_id)
    values = {c: (_floats(channel_at(obj, c, doc.time)) if c in channels else None) for c in CHANNELS}
    after = _revalidated(doc, obj, keyframes=keyframes_with(obj, doc.time, 0.5 / doc.fps, values))
    return ReplaceObject(obj, after, f"Insert keyframe ({obj.name or obj.id}, frame {doc.frame})")


def delete_keyframe(doc, object_id: str) -> ReplaceObject | None:
    """Take out the object's keyframe at the play head; None when it has none there."""
    obj = doc.object(object_id)
    half = 0.5 / doc.fps
    keys = [k for k in obj.keyframes if abs(k.time - doc.time) >= half]
    if len(keys) == len(obj.keyframes):
        return None
    after = _revalidated(doc, obj, keyframes=[k.model_dump(warnings=False) for k in keys])
    return ReplaceObject(obj, after, f"Delete keyframe ({obj.name or obj.id}, frame {doc.frame})")


def set_fields(doc, object_id: str, text: str, **changes: Any) -> ReplaceObject:
    """Any other field of an object: ``name``, ``visible``, ``cast_shadows``, ``material={…}``,
    ``animation={…}`` (sub-fields merged). A name another object has is refused."""
    obj = doc.object(object_id)
    name = changes.get("name")
    if name and name != obj.name and doc.free_name(name) != name:
        from panocomp.engine.errors import InputError

        raise InputError(f"another object is called {name!r}", doc.project.json_path)
    return ReplaceObject(obj, _revalidated(doc, obj, **changes), text)


def duplicate(doc, ids: Sequence[str]) -> AddObjects:
    """Copies of the objects (new ids and names), in place: the editor grabs them next."""
    copies, taken = [], []
    for i in ids:
        obj = doc.object(i)
        name = doc.free_name(obj.name or obj.id)
        while name in taken:
            name = doc.free_name(f"{name}_2")
        taken.append(name)
        copies.append(obj.model_copy(update={"id": name, "name": name}, deep=True))
    return AddObjects(copies, f"Duplicate {', '.join(ids)}")


def remove(doc, ids: Sequence[str]) -> RemoveObjects:
    for i in ids:
        doc.object(i)
    return RemoveObjects(list(ids), f"Delete {', '.join(ids)}")


def change_settings(doc, text: str, merge_key: str | None = None, **changes: Any) -> ChangeSettings:
    """New values of project settings (validated as project.json's ``settings`` block)."""
    before = doc.project.settings
    data = {**before.model_dump(warnings=False), **changes}
    return ChangeSettings(before, validated(Settings, data, doc.project.json_path, ("settings",)), text,
                          merge_key)


__all__ = ["keyframes_with", "AddObjects", "RemoveObjects", "ReplaceObject", "ChangeSettings", "transform",
           "insert_keyframe", "delete_keyframe", "set_fields", "duplicate", "remove",
           "change_settings", "CHANNELS"]
