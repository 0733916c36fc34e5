"""The Qt-free scene model the editor and the CLI share: events, undoable edits, saving."""
from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from panocomp.app.pipeline import edits, scene_edit
from panocomp.app.pipeline.document import SceneDocument, autosave_path, recovery_available
from panocomp.engine.errors import InputError
from panocomp.engine.project import load_project
from panocomp.engine.scene import channel_at, quat_from_yaw_pitch_roll

from scene_inputs import FPS, make_project, write_box_gltf, write_entries


@pytest.fixture()
def doc(tmp_path):
    project = make_project(tmp_path)
    write_entries(project)
    box = write_box_gltf(project.root / "models" / "box.gltf")
    d = SceneDocument(project)
    scene_edit.add_object(d, box, at=[0.0, 0.0, -2.0], name="a")
    scene_edit.add_object(d, box, at=[1.0, 0.0, -2.0], name="b")
    d.save()
    return d


def recorder(doc):
    events = []
    for name in ("object_added", "object_removed", "object_changed", "selection_changed", "frame_changed",
                 "dirty_changed", "settings_changed"):
        getattr(doc, name).connect(lambda *a, _n=name: events.append((_n, *a)))
    return events


def snapshot(doc):
    return json.dumps(doc.project.model_dump(warnings=False), sort_keys=True)


def test_each_change_emits_one_event_naming_what_changed(doc):
    events = recorder(doc)
    edit = edits.transform(doc, "a", position=[0.5, 0.0, -2.0])
    doc.apply(edit)
    assert events == [("dirty_changed", True), ("object_changed", "a", ("position",))]
    doc.set_frame(3)
    doc.set_frame(10 ** 6)                           # clamped to the last frame
    assert events[-2:] == [("frame_changed", 3), ("frame_changed", doc.frame_count - 1)]
    doc.select(["a", "b", "ghost"])
    assert events[-1] == ("selection_changed", ("a", "b"))
    doc.apply(edits.remove(doc, ["b"]))
    assert ("selection_changed", ("a",)) in events and events[-1] == ("object_removed", "b")


def test_undo_of_every_edit_restores_the_document_exactly(doc):
    start = snapshot(doc)
    doc.set_frame(4)
    steps = [edits.transform(doc, "a", rotation=list(quat_from_yaw_pitch_roll(0.3, 0.1, 0.0)))]
    doc.apply(steps[-1])
    steps.append(edits.insert_keyframe(doc, "a"))
    doc.apply(steps[-1])
    steps.append(edits.duplicate(doc, ["a", "b"]))
    doc.apply(steps[-1])
    assert [o.id for o in doc.objects] == ["a", "b", "a_2", "b_2"] and doc.selection == ("a_2", "b_2")
    steps.append(edits.set_fields(doc, "b", "Material", material={"roughness": 0.2}, visible=False))
    doc.apply(steps[-1])
    steps.append(edits.remove(doc, ["a"]))
    doc.apply(steps[-1])
    steps.append(edits.change_settings(doc, "Probes", probe_segments=5))
    doc.apply(steps[-1])
    for edit in reversed(steps):
        doc.revert(edit)
    assert snapshot(doc) == start
    for edit in steps:                                 # redo gives the same end state again
        doc.apply(edit)
    assert [o.id for o in doc.objects] == ["b", "a_2", "b_2"] and doc.project.settings.probe_segments == 5


def test_an_animated_channel_is_keyed_at_the_play_head(doc):
    doc.set_frame(0)
    doc.apply(edits.insert_keyframe(doc, "a", ["position"]))
    doc.set_frame(8)
    doc.apply(edits.transform(doc, "a", position=[3.0, 0.0, -2.0], scale=[2.0, 2.0, 2.0]))
    a = doc.object("a")
    assert [round(k.time * FPS) for k in a.keyframes] == [0, 8]
    assert a.keyframes[1].position == [3.0, 0.0, -2.0] and a.keyframes[1].scale is None
    assert a.scale == [2.0, 2.0, 2.0]                   # not animated: edited in place
    assert np.allclose(channel_at(a, "position", 4 / FPS), [1.5, 0.0, -2.0])


def test_a_drag_merges_into_one_step(doc):
    first = edits.transform(doc, "a", position=[0.1, 0, -2], merge_key="drag-1")
    doc.apply(first)
    for x in (0.2, 0.3):
        later = edits.transform(doc, "a", position=[x, 0, -2], merge_key="drag-1")
        doc.apply(later)
        assert first.merge(later)
    assert not first.merge(edits.transform(doc, "a", position=[9, 0, -2], merge_key="drag-2"))
    doc.revert(first)
    assert doc.object("a").position == [0.0, 0.0, -2.0]


def test_invalid_edits_are_refused_before_they_reach_the_document(doc):
    with pytest.raises(InputError, match=r"objects\[0\]\.scale"):
        edits.transform(doc, "a", scale=[0.0, 1.0, 1.0])
    with pytest.raises(InputError, match="another object is called 'b'"):
        edits.set_fields(doc, "a", "Rename", name="b")
    with pytest.raises(InputError, match="settings.probe_segments"):
        edits.change_settings(doc, "Probes", probe_segments=0)
    assert not doc.dirty


@settings(max_examples=25, deadline=None)
@given(st.lists(st.sampled_from(["move", "dup", "del", "key"]), min_size=1, max_size=8))
def test_any_sequence_of_edits_undoes_to_the_start(tmp_path_factory, ops):
    project = make_project(tmp_path_factory.mktemp("doc"))
    box = write_box_gltf(project.root / "models" / "box.gltf")
    doc = SceneDocument(project)
    scene_edit.add_object(doc, box, at=[0.0, 0.0, -2.0], name="a")
    start, done = snapshot(doc), []
    for i, op in enumerate(ops):
        target = doc.objects[-1].id if doc.objects else None
        if target is None:
            break
        edit = {"move": lambda: edits.transform(doc, target, position=[i, 0.0, -2.0]),
                "dup": lambda: edits.duplicate(doc, [target]),
                "del": lambda: edits.remove(doc, [target]),
                "key": lambda: edits.insert_keyframe(doc, target)}[op]()
        doc.apply(edit)
        done.append(edit)
        doc.set_frame(i + 1)
    for edit in reversed(done):
        doc.revert(edit)
    assert snapshot(doc) == start


def test_autosave_and_recovery(doc):
    root = doc.project.root
    doc.apply(edits.transform(doc, "a", position=[5.0, 0.0, -2.0]))
    assert doc.autosave() == autosave_path(root) and recovery_available(root)
    assert load_project(root).get_object("a").position == [0.0, 0.0, -2.0]   # project.json untouched
    recovered = SceneDocument.open(root, recover=True)
    assert recovered.dirty and recovered.object("a").position == [5.0, 0.0, -2.0]
    recovered.save()
    assert not recovery_available(root) and load_project(root).get_object("a").position == [5.0, 0.0, -2.0]


def test_save_as_keeps_paths_working_and_carries_the_cache(doc, tmp_path):
    old_root = doc.project.root
    cached = sorted(p.relative_to(old_root / "cache") for p in (old_root / "cache").rglob("*") if p.is_file())
    doc.save_as(tmp_path / "elsewhere" / "copy")
    moved = load_project(tmp_path / "elsewhere" / "copy")
    assert moved.video_path.resolve() == (old_root / load_project(old_root).video).resolve()
    from panocomp.engine.scene import asset_path

    assert all(asset_path(moved, o).is_file() for o in moved.objects)
    assert sorted(p.relative_to(moved.cache_dir) for p in moved.cache_dir.rglob("*") if p.is_file()) == cached
    assert scene_edit.scene_world(moved) is not None            # the light stage result is still found
