"""Untrusted glTF files: each malformed or unsafe one is a single GltfError line naming it."""
from __future__ import annotations

import json
import os
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gltf_builder import GltfBuilder, triangle_model
from panocomp.engine.errors import InputError
from panocomp.engine.gltf import GltfError, GltfLimits, load_gltf


def _fails(path, match: str, limits: GltfLimits | None = None) -> str:
    with pytest.raises(GltfError) as info:
        load_gltf(path, limits)
    error = info.value
    text = str(error)
    assert isinstance(error, InputError)
    assert error.path == os.fspath(path) and text.startswith(os.fspath(path))
    assert "\n" not in text
    assert match in text, text
    return text


def _glb(tmp_path, data: bytes, name="m.glb"):
    path = tmp_path / name
    path.write_bytes(data)
    return path


def _json_edit(tmp_path, edit, b: GltfBuilder | None = None, name="m.gltf"):
    """A .gltf (buffer as a data URI) whose JSON ``edit`` changes in place."""
    b = b or triangle_model()
    path = b.write_gltf(tmp_path / name)
    doc = json.loads(path.read_text())
    edit(doc)
    path.write_text(json.dumps(doc))
    return path


def test_truncated_glb(tmp_path):
    data = triangle_model().glb_bytes()
    _fails(_glb(tmp_path, data[:len(data) - 10]), "truncated GLB")
    _fails(_glb(tmp_path, data[:9]), "truncated GLB")


def test_wrong_magic(tmp_path):
    _fails(_glb(tmp_path, b"gLTF" + triangle_model().glb_bytes()[4:]), "not a GLB file")


def test_bad_version(tmp_path):
    data = bytearray(triangle_model().glb_bytes())
    data[4:8] = struct.pack("<I", 1)
    _fails(_glb(tmp_path, bytes(data)), "GLB version 1")


def test_chunk_length_past_the_end(tmp_path):
    data = bytearray(triangle_model().glb_bytes())
    data[12:16] = struct.pack("<I", len(data))
    _fails(_glb(tmp_path, bytes(data)), "runs past the end")


def test_json_that_is_not_json(tmp_path):
    path = tmp_path / "m.gltf"
    path.write_text("{ not json")
    _fails(path, "invalid JSON")
    path.write_text("[" * 100000)
    _fails(path, "invalid JSON")


def test_not_gltf_2(tmp_path):
    _fails(_json_edit(tmp_path, lambda d: d["asset"].update(version="1.0")), "only glTF 2")


def test_accessor_past_its_buffer_view(tmp_path):
    _fails(_json_edit(tmp_path, lambda d: d["accessors"][0].update(count=100)),
           "past the end of bufferViews")
    _fails(_json_edit(tmp_path, lambda d: d["accessors"][0].update(byteOffset=8)),
           "past the end of bufferViews")


def test_buffer_view_past_its_buffer(tmp_path):
    _fails(_json_edit(tmp_path, lambda d: d["bufferViews"][0].update(byteLength=10 ** 6)),
           "past the end of its buffer")


def test_buffer_shorter_than_declared(tmp_path):
    _fails(_json_edit(tmp_path, lambda d: d["buffers"][0].update(byteLength=10 ** 6)),
           "only")


def test_bad_component_type_and_type(tmp_path):
    _fails(_json_edit(tmp_path, lambda d: d["accessors"][0].update(componentType=5130)),
           "componentType")
    _fails(_json_edit(tmp_path, lambda d: d["accessors"][0].update(type="VEC5")), "type")
    _fails(_json_edit(tmp_path, lambda d: d["accessors"][0].update(count=-1)), "count")
    _fails(_json_edit(tmp_path, lambda d: d["accessors"][1].update(type="VEC3")), "SCALAR")


def test_index_not_below_the_vertex_count(tmp_path):
    b = GltfBuilder()
    b.node(mesh=b.mesh(b.primitive(np.eye(3, dtype=np.float32), indices=[0, 1, 3])))
    _fails(b.write_glb(tmp_path / "m.glb"), "index 3 ≥ the vertex count 3")


def test_sparse_index_out_of_range(tmp_path):
    b = GltfBuilder()
    sparse = b.sparse([5], np.ones((1, 3), np.float32))
    b.node(mesh=b.mesh(b.primitive(b.accessor(np.eye(3, dtype=np.float32), sparse=sparse))))
    _fails(b.write_glb(tmp_path / "m.glb"), "sparse.indices")


def test_bad_object_references(tmp_path):
    _fails(_json_edit(tmp_path, lambda d: d["nodes"][0].update(mesh=7)), "nodes[0].mesh")
    _fails(_json_edit(tmp_path, lambda d: d["meshes"][0]["primitives"][0].update(material=0)),
           "not an index into materials")
    _fails(_json_edit(tmp_path, lambda d: d["nodes"][0].update(translation=[0, "x", 0])),
           "translation")
    _fails(_json_edit(tmp_path, lambda d: d["nodes"][0].update(rotation=[0, 0, 0, 0])),
           "zero quaternion")


@pytest.mark.parametrize("kind", ["parent", "absolute", "symlink", "scheme"])
def test_uri_leaving_the_folder(tmp_path, kind):
    folder = tmp_path / "model"
    folder.mkdir()
    b = triangle_model()
    outside = tmp_path / "x.bin"
    outside.write_bytes(bytes(b.bin))
    uri = {"parent": "../x.bin", "absolute": str(outside), "symlink": "link.bin",
           "scheme": "file:///" + str(outside)}[kind]
    if kind == "symlink":
        (folder / "link.bin").symlink_to(outside)
    path = b.write_gltf(folder / "m.gltf", bin_uri="placeholder.bin")
    doc = json.loads(path.read_text())
    doc["buffers"][0]["uri"] = uri
    path.write_text(json.dumps(doc))
    text = _fails(path, "buffers[0]")
    assert "folder" in text


def test_image_uri_leaving_the_folder(tmp_path):
    def edit(d):
        d["images"] = [{"uri": "..%2F..%2Fetc%2Fpasswd"}]
    _fails(_json_edit(tmp_path, edit), "leaves the model's folder")


def test_uri_to_a_missing_or_special_file(tmp_path):
    def edit(d):
        d["buffers"][0]["uri"] = "missing.bin"
    _fails(_json_edit(tmp_path, edit), "not found")
    os.mkfifo(tmp_path / "pipe.bin")

    def edit_fifo(d):
        d["buffers"][0]["uri"] = "pipe.bin"
    _fails(_json_edit(tmp_path, edit_fifo, name="f.gltf"), "not a regular file")


def test_oversized_data_uri_and_buffer(tmp_path):
    b = GltfBuilder()
    b.node(mesh=b.mesh(b.primitive(np.zeros((200, 3), np.float32))))
    path = b.write_gltf(tmp_path / "m.gltf")
    small = GltfLimits(max_buffer_bytes=1000, max_total_bytes=10 ** 6)
    _fails(path, "over the limit", small)
    ext = b.write_gltf(tmp_path / "e.gltf", bin_uri="e.bin")
    _fails(ext, "over the limit", small)
    _fails(ext, "in total", GltfLimits(max_buffer_bytes=10 ** 6, max_total_bytes=2000))


def test_oversized_image(tmp_path):
    b = triangle_model()
    tex = b.png_texture(np.zeros((8, 40, 4), np.uint8))
    b.material(pbrMetallicRoughness={"baseColorTexture": {"index": tex}})
    b.json["meshes"][0]["primitives"][0]["material"] = 0
    _fails(b.write_glb(tmp_path / "m.glb"), "40×8 pixels", GltfLimits(max_image_side=16))


def test_corrupt_image_a_texture_uses(tmp_path):
    b = triangle_model()
    view = b.view(b"\x89PNG\r\n\x1a\n" + b"\0" * 40)
    b.json["images"] = [{"bufferView": view, "mimeType": "image/png"}]
    b.json["textures"] = [{"source": 0}]
    b.material(pbrMetallicRoughness={"baseColorTexture": {"index": 0}})
    b.json["meshes"][0]["primitives"][0]["material"] = 0
    _fails(b.write_glb(tmp_path / "m.glb"), "images[0]")


def test_node_cycle(tmp_path):
    b = triangle_model()
    b.node(children=[2])
    b.node(children=[1])
    _fails(b.write_glb(tmp_path / "m.glb"), "cycle")
    b2 = triangle_model()
    b2.json["nodes"][0]["children"] = [0]
    _fails(b2.write_glb(tmp_path / "self.glb"), "own child")


def test_node_with_two_parents(tmp_path):
    b = triangle_model()
    b.node(children=[0])
    b.node(children=[0])
    _fails(b.write_glb(tmp_path / "m.glb"), "two parents")


def test_scene_root_with_a_parent(tmp_path):
    b = triangle_model()
    b.node(children=[0])
    _fails(b.write_glb(tmp_path / "m.glb"), "is not a root")


def test_unsupported_required_extension(tmp_path):
    b = triangle_model()
    b.use_extension("KHR_materials_pbrSpecularGlossiness", required=True)
    _fails(b.write_glb(tmp_path / "m.glb"), "KHR_materials_pbrSpecularGlossiness")


def test_bad_animation_and_skin(tmp_path):
    b = triangle_model()
    b.animation([(0, "translation", [0, 1], np.zeros((3, 3)), "LINEAR")])
    _fails(b.write_glb(tmp_path / "a.glb"), "2 key times")
    b = triangle_model()
    b.animation([(0, "translation", [1, 0], np.zeros((2, 3)), "LINEAR")])
    _fails(b.write_glb(tmp_path / "t.glb"), "increasing")
    b = triangle_model()
    b.animation([(9, "translation", [0, 1], np.zeros((2, 3)), "LINEAR")])
    _fails(b.write_glb(tmp_path / "n.glb"), "target.node")
    b = GltfBuilder()
    joints = np.array([[0, 0, 0, 0], [0, 0, 0, 0], [5, 0, 0, 0]], np.uint16)
    mesh = b.mesh(b.primitive(np.eye(3, dtype=np.float32), JOINTS_0=joints,
                              WEIGHTS_0=np.tile(np.float32([1, 0, 0, 0]), (3, 1))))
    b.node()
    b.node(mesh=mesh, skin=b.skin([0], np.eye(4)[None]))
    _fails(b.write_glb(tmp_path / "s.glb"), "joint 5")


def test_draco_garbage(tmp_path):
    b = GltfBuilder()
    b.use_extension("KHR_draco_mesh_compression", required=True)
    view = b.view(b"DRACO" + b"\x07" * 60)
    prim = {"attributes": {"POSITION": b.accessor(np.zeros((3, 3), np.float32), with_view=False)},
            "extensions": {"KHR_draco_mesh_compression": {"bufferView": view,
                                                          "attributes": {"POSITION": 0}}}}
    b.node(mesh=b.mesh(prim))
    _fails(b.write_glb(tmp_path / "m.glb"), "Draco")


def _draco_model(tmp_path, declared_vertices: int):
    import DracoPy

    rng = np.random.default_rng(0)
    pos = rng.uniform(-1, 1, (3000, 3))
    data = DracoPy.encode(pos, rng.integers(0, 3000, (3000, 3)).astype(np.uint32), quantization_bits=8)
    b = GltfBuilder()
    b.use_extension("KHR_draco_mesh_compression", required=True)
    view = b.view(data)
    accessor = b.accessor(np.zeros((3, 3), np.float32), with_view=False)
    b.json["accessors"][accessor]["count"] = declared_vertices
    prim = {"attributes": {"POSITION": accessor},
            "extensions": {"KHR_draco_mesh_compression": {"bufferView": view, "attributes": {"POSITION": 0}}}}
    b.node(mesh=b.mesh(prim))
    return b.write_glb(tmp_path / f"d{declared_vertices}.glb"), len(data)


def test_draco_cannot_unpack_past_the_buffer_limit(tmp_path):
    """A compressed stream under the limit that decodes to more than it, whether its accessors
    say so (refused before decoding) or understate it (refused once decoded)."""
    honest, size = _draco_model(tmp_path, 3000)
    limits = GltfLimits(max_buffer_bytes=max(size + 1, 20_000))
    _fails(honest, "accessors declare 36000 decoded bytes", limits)
    lying, _ = _draco_model(tmp_path, 3)
    _fails(lying, "the Draco data decodes to", limits)
    assert len(load_gltf(honest).meshes[0].primitives[0].indices) == 2997    # under the default limit


def test_model_that_is_not_a_file(tmp_path):
    _fails(tmp_path / "absent.glb", "cannot read")
    _fails(tmp_path, "not a regular file")


_VALID = None


def _valid_glb() -> bytes:
    global _VALID
    if _VALID is None:
        b = GltfBuilder()
        pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], np.float32)
        mat = b.material(normalTexture={"index": b.png_texture()})
        b.node(mesh=b.mesh(b.primitive(pos, indices=[0, 1, 2, 1, 3, 2], mode=5, material=mat,
                                       TEXCOORD_0=pos[:, :2])), children=[1])
        b.node(translation=[0, 1, 0])
        b.scene([0])
        b.animation([(1, "rotation", [0, 1], [[0, 0, 0, 1], [0, 1, 0, 0]], "LINEAR")])
        _VALID = b.glb_bytes()
    return _VALID


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.integers(0, 10 ** 6), st.integers(0, 255)), min_size=1, max_size=6),
       st.integers(0, 10 ** 6))
def test_corrupted_files_load_or_fail_cleanly(tmp_path, flips, cut):
    """Random byte changes and truncations: a model or a GltfError, never another exception."""
    data = bytearray(_valid_glb())
    for pos, value in flips:
        data[pos % len(data)] = value
    data = data[:len(data) - cut % 40]
    path = tmp_path / "fuzz.glb"
    path.write_bytes(bytes(data))
    try:
        asset = load_gltf(path)
    except GltfError as error:
        assert "\n" not in str(error)
        return
    asset.world_matrices(0 if asset.animations else None, 0.5)
    asset.draw_list(asset.world_matrices())
