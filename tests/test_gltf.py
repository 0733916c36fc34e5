"""engine.gltf on the shared sample models and on small files built here with known answers."""
from __future__ import annotations

import math
from pathlib import Path

import DracoPy
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gltf_builder import GltfBuilder
from panocomp.engine.geometry import decompose_matrix, quat_to_matrix, trs_matrix
from panocomp.engine.gltf import default_material, load_gltf, triangulate, uv_transform_matrix

SHARED = Path(__file__).resolve().parents[2] / "shared" / "assets" / "gltf"
MODELS = ["Box.glb", "BoxTextured.glb", "DamagedHelmet.glb", "Duck.glb", "Fox.glb", "suzi.glb"]


def _check_primitives(asset):
    for mesh in asset.meshes:
        for p in mesh.primitives:
            n = len(p.positions)
            assert p.positions.dtype == np.float32 and p.positions.shape == (n, 3)
            assert p.indices.dtype == np.uint32 and p.indices.shape[1] == 3 and p.indices.max() < n
            assert np.allclose(np.linalg.norm(p.normals, axis=1), 1, atol=1e-3)
            for a in (p.uv0, p.uv1, p.colours, p.weights, p.tangents):
                assert a is None or (len(a) == n and np.all(np.isfinite(a)))


@pytest.mark.shared
@pytest.mark.parametrize("name", MODELS)
def test_shared_model_loads(name):
    if not (SHARED / name).exists():
        pytest.skip(f"{SHARED} is absent")
    asset = load_gltf(SHARED / name)
    _check_primitives(asset)
    lo, hi = asset.bounds()
    assert np.all(hi > lo) and np.all(np.abs(np.r_[lo, hi]) < 1000)
    n_tris = sum(len(p.indices) for m in asset.meshes for p in m.primitives)
    expected = {"Box.glb": (12, 0), "BoxTextured.glb": (12, 1), "DamagedHelmet.glb": (15452, 5),
                "Duck.glb": (4212, 1), "Fox.glb": (576, 1), "suzi.glb": (15744, 0)}[name]
    assert (n_tris, len(asset.images)) == expected
    if name.startswith("Box"):
        assert np.allclose(lo, -0.5, atol=1e-3) and np.allclose(hi, 0.5, atol=1e-3)
    for image in asset.images:
        assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 4
    if name == "DamagedHelmet.glb":   # a normal map and no TANGENT: generated, unit, ±1 in w
        prim = asset.meshes[0].primitives[0]
        assert prim.tangents is not None
        assert np.allclose(np.linalg.norm(prim.tangents[:, :3], axis=1), 1, atol=1e-3)
        assert set(np.unique(prim.tangents[:, 3])) <= {-1.0, 1.0}
        assert np.abs(np.sum(prim.tangents[:, :3] * prim.normals, axis=1)).max() < 1e-3
        assert all(t is not None for t in (asset.materials[0].normal_texture,
                                           asset.materials[0].occlusion_texture,
                                           asset.materials[0].emissive_texture))
    if name == "Fox.glb":
        assert len(asset.skins) == 1 and len(asset.skins[0].joints) == 24
        assert [a.name for a in asset.animations] == ["Survey", "Walk", "Run"]
        items = asset.draw_list(asset.world_matrices())
        assert len(items) == 1 and items[0].skin == 0
        walk = asset.bounds(1, 0.3)
        assert not np.allclose(walk[0], lo) or not np.allclose(walk[1], hi)
        assert lo[1] > -1 and hi[1] > 50        # the fox stands on y = 0, about 80 units tall


def test_non_indexed_triangles_get_identity_indices_and_flat_normals(tmp_path):
    b = GltfBuilder()
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 0], [0, 0, 1], [1, 0, 0]], np.float32)
    b.node(mesh=b.mesh(b.primitive(pos)))
    b.scene([0])
    prim = load_gltf(b.write_glb(tmp_path / "m.glb")).meshes[0].primitives[0]
    assert prim.indices.tolist() == [[0, 1, 2], [3, 4, 5]]
    assert np.allclose(prim.normals[:3], [0, 0, 1]) and np.allclose(prim.normals[3:], [0, 1, 0])
    assert prim.uv0 is None and prim.tangents is None and prim.colours is None


def test_strip_and_fan_become_triangles_in_spec_order(tmp_path):
    b = GltfBuilder()
    pos = np.array([[0, 0, 0], [0, 1, 0], [1, 0, 0], [1, 1, 0]], np.float32)
    nrm = np.tile(np.float32([0, 0, 1]), (4, 1))
    b.node(mesh=b.mesh(b.primitive(pos, indices=[0, 1, 2, 3], mode=5, NORMAL=nrm),
                       b.primitive(pos, indices=[0, 1, 2, 3], mode=6, NORMAL=nrm),
                       b.primitive(pos, mode=5)))
    b.scene([0])
    strip, fan, flat = load_gltf(b.write_glb(tmp_path / "m.glb")).meshes[0].primitives
    assert strip.indices.tolist() == [[0, 1, 2], [1, 3, 2]]
    assert fan.indices.tolist() == [[1, 2, 0], [2, 3, 0]]
    # non-indexed strip without normals: unwelded so that each triangle is flat
    assert flat.indices.tolist() == [[0, 1, 2], [3, 4, 5]] and len(flat.positions) == 6
    assert np.allclose(flat.normals, [0, 0, -1])


def _reference_strip(idx):
    return [[idx[i], idx[i + (1 + i % 2)], idx[i + (2 - i % 2)]] for i in range(len(idx) - 2)]


@given(st.lists(st.integers(0, 1000), min_size=0, max_size=40))
def test_random_strips_match_the_spec_formula(idx):
    tris = triangulate(np.array(idx, np.int64), 5)
    assert tris.reshape(-1, 3).tolist() == _reference_strip(idx)


@given(st.integers(3, 60))
def test_zigzag_strip_keeps_one_winding(n):
    pos = np.array([[i // 2, i % 2, 0.0] for i in range(n)])
    tris = triangulate(np.arange(n), 5)
    z = np.cross(pos[tris[:, 1]] - pos[tris[:, 0]], pos[tris[:, 2]] - pos[tris[:, 0]])[:, 2]
    assert np.all(z < 0) or np.all(z > 0)


def test_indexed_without_normals_gets_smooth_normals(tmp_path):
    """A regular octahedron: each smooth vertex normal points along its vertex, by symmetry."""
    pos = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float32)
    tris = []
    for x in (0, 1):
        for y in (2, 3):
            for z in (4, 5):
                t = [x, y, z]
                n = np.cross(pos[y] - pos[x], pos[z] - pos[x])
                tris.append(t if n @ (pos[x] + pos[y] + pos[z]) > 0 else [x, z, y])
    b = GltfBuilder()
    b.node(mesh=b.mesh(b.primitive(pos, indices=np.array(tris).reshape(-1))))
    b.scene([0])
    prim = load_gltf(b.write_glb(tmp_path / "m.glb")).meshes[0].primitives[0]
    assert np.allclose(prim.normals, pos, atol=1e-6)


def test_smooth_normals_are_area_weighted(tmp_path):
    """Two triangles at a shared edge, one 3× the other's area: the shared vertices' normal is
    the area-weighted mean, computed here by hand."""
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 3]], np.float32)
    b = GltfBuilder()
    b.node(mesh=b.mesh(b.primitive(pos, indices=[0, 1, 2, 0, 3, 1])))
    b.scene([0])
    prim = load_gltf(b.write_glb(tmp_path / "m.glb")).meshes[0].primitives[0]
    n = np.array([0, 0, 1]) * 0.5 + np.array([0, 1, 0]) * 1.5      # area × unit normal
    assert np.allclose(prim.normals[0], n / np.linalg.norm(n), atol=1e-6)
    assert np.allclose(prim.normals[2], [0, 0, 1]) and np.allclose(prim.normals[3], [0, 1, 0])


@pytest.mark.parametrize("mirrored", [False, True])
def test_generated_tangents_follow_the_uv_layout(tmp_path, mirrored):
    """A quad facing +z with the image upright (u along +x, v down the image = −y): tangent +x
    and w = +1 (bitangent cross(n, t)·w = +y, up the image). Mirrored in u: tangent −x, w = −1."""
    pos = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float32)
    uv = np.stack([pos[:, 0], 1 - pos[:, 1]], axis=1)
    if mirrored:
        uv[:, 0] = 1 - uv[:, 0]
    b = GltfBuilder()
    mat = b.material(normalTexture={"index": b.png_texture()})
    b.node(mesh=b.mesh(b.primitive(pos, indices=[0, 1, 2, 0, 2, 3], material=mat, TEXCOORD_0=uv)))
    b.scene([0])
    prim = load_gltf(b.write_glb(tmp_path / "m.glb")).meshes[0].primitives[0]
    sign = -1 if mirrored else 1
    assert np.allclose(prim.tangents, [[sign, 0, 0, sign]] * 4, atol=1e-6)
    bitangent = np.cross(prim.normals, prim.tangents[:, :3]) * prim.tangents[:, 3:]
    assert np.allclose(bitangent, [0, 1, 0])


def test_a_mirror_seam_splits_the_vertices_so_each_side_keeps_its_tangent(tmp_path):
    """Two quads facing +z share the edge x = 0 and one texture, mirrored (u = |x|), as the two
    halves of a symmetric model do: the seam's two vertices become two copies each, and every
    triangle's corners carry its own side's tangent (+x, w = +1 on the right; −x, w = −1 on the
    left) instead of the two sides' cancelling mean."""
    pos = np.array([[-1, 0, 0], [0, 0, 0], [1, 0, 0], [-1, 1, 0], [0, 1, 0], [1, 1, 0]], np.float32)
    uv = np.stack([np.abs(pos[:, 0]), 1 - pos[:, 1]], axis=1)
    b = GltfBuilder()
    mat = b.material(normalTexture={"index": b.png_texture()})
    b.node(mesh=b.mesh(b.primitive(pos, indices=[0, 1, 4, 0, 4, 3, 1, 2, 5, 1, 5, 4], material=mat,
                                   TEXCOORD_0=uv)))
    b.scene([0])
    prim = load_gltf(b.write_glb(tmp_path / "m.glb")).meshes[0].primitives[0]
    assert len(prim.positions) == 8                                  # the seam's two vertices, twice
    corners = prim.indices.reshape(-1)
    side = np.sign(prim.positions[prim.indices].mean(axis=1)[:, 0]).repeat(3)   # each triangle's side
    assert np.allclose(prim.tangents[corners], np.c_[side, 0 * side, 0 * side, side], atol=1e-6)
    assert np.allclose(prim.positions[corners[side > 0]][:, 0].min(), 0.0)     # both sides reach the seam
    assert np.allclose(prim.positions[corners[side < 0]][:, 0].max(), 0.0)
    assert np.allclose(prim.uv0[corners], np.stack([np.abs(prim.positions[corners, 0]),
                                                    1 - prim.positions[corners, 1]], axis=1))


def test_quantized_and_normalized_attributes_are_dequantised(tmp_path):
    b = GltfBuilder()
    b.use_extension("KHR_mesh_quantization", required=True)
    pos = np.array([[0, 0, 0], [100, 0, 0], [0, -200, 0]], np.int16)
    nrm = np.array([[0, 0, 127], [0, 0, 127], [0, -128, 0]], np.int8)
    uv0 = np.array([[0, 0], [65535, 0], [0, 32768]], np.uint16)
    uv1 = np.array([[0, 0], [3, 0], [0, 7]], np.uint8)
    col = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 51]], np.uint8)
    w = np.array([[255, 0, 0, 0], [128, 127, 0, 0], [0, 0, 0, 255]], np.uint8)
    prim = b.primitive(b.accessor(pos), indices=[0, 1, 2],
                       NORMAL=b.accessor(nrm, normalized=True),
                       TEXCOORD_0=b.accessor(uv0, normalized=True), TEXCOORD_1=b.accessor(uv1),
                       COLOR_0=b.accessor(col, normalized=True),
                       JOINTS_0=b.accessor(np.array([[0, 1, 0, 0]] * 3, np.uint8)),
                       WEIGHTS_0=b.accessor(w, normalized=True))
    b.node(mesh=b.mesh(prim), scale=[0.01, 0.01, 0.01])
    b.scene([0])
    asset = load_gltf(b.write_glb(tmp_path / "m.glb"))
    p = asset.meshes[0].primitives[0]
    assert np.allclose(p.positions, pos) and p.positions.dtype == np.float32
    assert np.allclose(p.normals, [[0, 0, 1], [0, 0, 1], [0, -1, 0]])     # −128 clamps to −1
    assert np.allclose(p.uv0, [[0, 0], [1, 0], [0, 32768 / 65535]])
    assert np.allclose(p.uv1, uv1)
    assert np.allclose(p.colours, [[1, 0, 0, 1], [0, 1, 0, 1], [0, 0, 0.2, 1]])
    assert np.allclose(p.weights[1], [128 / 255, 127 / 255, 0, 0])
    assert p.joints.dtype == np.uint16
    lo, hi = asset.bounds()
    assert np.allclose(lo, [0, -2, 0]) and np.allclose(hi, [1, 0, 0])


def test_strided_and_sparse_accessors(tmp_path):
    b = GltfBuilder()
    base = np.arange(12, dtype=np.float32).reshape(4, 3)
    sparse = b.sparse([1, 3], np.array([[9, 9, 9], [7, 7, 7]], np.float32))
    pos = b.accessor(base, stride=16, sparse=sparse)
    zeros = b.accessor(np.zeros((4, 3), np.float32), with_view=False,
                       sparse=b.sparse([2], np.array([[0, 0, 1]], np.float32)))
    b.node(mesh=b.mesh(b.primitive(pos, indices=[0, 1, 2, 0, 2, 3], NORMAL=zeros)))
    b.scene([0])
    p = load_gltf(b.write_glb(tmp_path / "m.glb")).meshes[0].primitives[0]
    assert p.positions.tolist() == [[0, 1, 2], [9, 9, 9], [6, 7, 8], [7, 7, 7]]
    assert np.allclose(p.normals[2], [0, 0, 1])


def test_texture_transform_matrix_and_emissive_strength(tmp_path):
    b = GltfBuilder()
    b.use_extension("KHR_texture_transform")
    b.use_extension("KHR_materials_emissive_strength")
    tex = b.png_texture(np.full((2, 3, 4), 200, np.uint8))
    tt = {"offset": [0.5, 0.0], "rotation": math.pi / 2, "scale": [2.0, 3.0], "texCoord": 1}
    mat = b.material(pbrMetallicRoughness={"baseColorTexture": {
                         "index": tex, "extensions": {"KHR_texture_transform": tt}}},
                     emissiveFactor=[1.0, 0.5, 0.0],
                     extensions={"KHR_materials_emissive_strength": {"emissiveStrength": 4.0}})
    b.node(mesh=b.mesh(b.primitive(np.eye(3, dtype=np.float32), material=mat)))
    b.scene([0])
    asset = load_gltf(b.write_glb(tmp_path / "m.glb"))
    m = asset.materials[0]
    ref = m.base_color_texture
    assert ref.texcoord == 1 and ref.wrap_s == 10497 and ref.mag_filter is None
    # (1, 0): scaled to (2, 0), rotated 90° counter-clockwise to (0, 2), offset to (0.5, 2)
    assert np.allclose(ref.uv_transform @ [1, 0, 1], [0.5, 2, 1])
    assert np.allclose(ref.uv_transform, uv_transform_matrix((0.5, 0), math.pi / 2, (2, 3)))
    assert np.allclose(m.emissive_factor, [4, 2, 0])
    assert asset.images[ref.image].shape == (2, 3, 4) and asset.images[0][0, 0, 0] == 200
    assert m.normal_texture is None and np.allclose(m.base_color_factor, 1)
    d = default_material()
    assert d.alpha_mode == "OPAQUE" and d.metallic_factor == 1.0 and np.allclose(d.emissive_factor, 0)


def test_draco_primitive_is_decoded(tmp_path):
    rng = np.random.default_rng(1)
    pos = rng.uniform(-1, 1, (30, 3))
    uv = rng.uniform(0, 1, (30, 2))
    faces = rng.integers(0, 30, (20, 3)).astype(np.uint32)
    data = DracoPy.encode(pos, faces, quantization_bits=16, tex_coord=uv,
                          tex_coord_quantization_bits=16, preserve_order=True)
    decoded = DracoPy.decode(data)
    ids = {a["attribute_type"]: a["unique_id"] for a in decoded.attributes}   # 0 position, 3 uv
    b = GltfBuilder()
    b.use_extension("KHR_draco_mesh_compression", required=True)
    view = b.view(data)
    attrs = {"POSITION": b.accessor(np.zeros((30, 3), np.float32), with_view=False),
             "TEXCOORD_0": b.accessor(np.zeros((30, 2), np.float32), with_view=False)}
    prim = {"attributes": attrs,
            "indices": b.accessor(np.zeros((60, 1), np.uint32), with_view=False),
            "extensions": {"KHR_draco_mesh_compression": {
                "bufferView": view, "attributes": {"POSITION": ids[0], "TEXCOORD_0": ids[3]}}}}
    b.node(mesh=b.mesh(prim))
    b.scene([0])
    p = load_gltf(b.write_glb(tmp_path / "m.glb")).meshes[0].primitives[0]
    assert p.indices.tolist() == faces.tolist()
    assert np.allclose(p.positions, pos, atol=1e-4) and np.allclose(p.uv0, uv, atol=1e-4)


def _animated_model(tmp_path, interpolation, times, values, path="translation"):
    b = GltfBuilder()
    b.node(mesh=b.mesh(b.primitive(np.eye(3, dtype=np.float32))))
    b.scene([0])
    b.animation([(0, path, times, values, interpolation)])
    return load_gltf(b.write_glb(tmp_path / f"{interpolation}.glb"))


def test_linear_and_step_translation(tmp_path):
    values = np.array([[0, 0, 0], [2, 0, 0], [2, 4, 0]])
    lin = _animated_model(tmp_path, "LINEAR", [0, 1, 3], values)
    assert lin.animations[0].duration == pytest.approx(3)
    at = lambda a, t: a.local_transforms(0, t)[0][:3, 3]
    assert np.allclose(at(lin, 0.5), [1, 0, 0]) and np.allclose(at(lin, 2), [2, 2, 0])
    assert np.allclose(at(lin, 10), [2, 4, 0]) and np.allclose(at(lin, -1), [0, 0, 0])
    step = _animated_model(tmp_path, "STEP", [0, 1, 3], values)
    assert np.allclose(at(step, 0.99), [0, 0, 0]) and np.allclose(at(step, 2.9), [2, 0, 0])
    assert np.allclose(at(step, 3), [2, 4, 0])
    assert np.allclose(lin.local_transforms()[0], np.eye(4))        # no animation: rest pose


def test_linear_rotation_slerps(tmp_path):
    q90 = [0, math.sin(math.pi / 4), 0, math.cos(math.pi / 4)]       # 90° about y
    a = _animated_model(tmp_path, "LINEAR", [0, 2], [[0, 0, 0, 1], q90], path="rotation")
    r = a.local_transforms(0, 0.5)[0][:3, :3]
    c, s = math.cos(math.pi / 8), math.sin(math.pi / 8)              # a quarter of the way: 22.5°
    assert np.allclose(r, [[c, 0, s], [0, 1, 0], [-s, 0, c]])


def test_cubic_spline_is_the_spec_hermite(tmp_path):
    # keys at t = 0 and 2: value 0 → 1 in x, out-tangent 1 at the first, in-tangent 0 at the last
    values = np.array([[0, 0, 0], [0, 0, 0], [1, 0, 0],        # in, value, out of key 0
                       [0, 0, 0], [1, 0, 0], [0, 0, 0]])       # in, value, out of key 1
    a = _animated_model(tmp_path, "CUBICSPLINE", [0, 2], values)
    assert a.animations[0].channels[0].values.shape == (2, 3, 3)
    # u = 0.5, dt = 2: h00·0 + h10·dt·1 + h01·1 + h11·dt·0 = 0.125·2 + 0.5 = 0.75
    assert a.local_transforms(0, 1.0)[0][0, 3] == pytest.approx(0.75)
    assert a.local_transforms(0, 2.0)[0][0, 3] == pytest.approx(1.0)


def test_cubic_spline_rotation_is_normalised(tmp_path):
    q = [[0, 0, 0, 0], [0, 0, 0, 1], [0, 0, 0, 0],
         [0, 0, 0, 0], [0, 0, math.sin(0.5), math.cos(0.5)], [0, 0, 0, 0]]
    a = _animated_model(tmp_path, "CUBICSPLINE", [0, 1], q, path="rotation")
    r = a.local_transforms(0, 0.5)[0][:3, :3]
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-9)


def test_hierarchy_world_matrices_and_draw_list(tmp_path):
    b = GltfBuilder()
    mesh = b.mesh(b.primitive(np.eye(3, dtype=np.float32)))
    q90 = [0, math.sin(math.pi / 4), 0, math.cos(math.pi / 4)]
    b.node(translation=[1, 0, 0], rotation=q90, scale=[2, 2, 2], children=[1])
    b.node(translation=[0, 0, 1], mesh=mesh, children=[2])
    b.node(matrix=[1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 5, 0, 1], mesh=mesh)  # column-major
    b.node(mesh=mesh)                                  # not in the scene: not drawn
    b.scene([0])
    asset = load_gltf(b.write_glb(tmp_path / "m.glb"))
    world = asset.world_matrices()
    # child origin: scaled to (0, 0, 2), turned 90° about y to (2, 0, 0), moved to (3, 0, 0)
    assert np.allclose(world[1][:3, 3], [3, 0, 0])
    assert np.allclose(world[2][:3, 3], [3, 10, 0])    # the parent's scale 2 applies to (0, 5, 0)
    assert np.allclose(world[1][:3, :3], 2 * quat_to_matrix(q90))
    items = asset.draw_list(world)
    assert [(i.node, i.skin) for i in items] == [(1, None), (2, None)]
    assert np.allclose(items[1].model_matrix, world[2])
    assert asset.scene_roots == [0]


def test_skin_joint_matrices_and_skinned_bounds(tmp_path):
    """Two joints stacked on y; the bind pose gives identity joint matrices; bending the upper
    joint 90° about z swings a vertex bound to it around the joint."""
    b = GltfBuilder()
    pos = np.array([[0, 0, 0], [0.1, 0, 0], [0, 3, 0]], np.float32)
    joints = np.array([[0, 0, 0, 0], [0, 0, 0, 0], [1, 0, 0, 0]], np.uint16)
    weights = np.array([[1, 0, 0, 0], [1, 0, 0, 0], [1, 0, 0, 0]], np.float32)
    mesh = b.mesh(b.primitive(pos, indices=[0, 1, 2], JOINTS_0=joints, WEIGHTS_0=weights))
    b.node(translation=[0, 1, 0], children=[1])        # joint 0, world y = 1
    b.node(translation=[0, 1, 0])                      # joint 1, world y = 2
    ibm = np.stack([np.linalg.inv(trs_matrix([0, 1, 0], [0, 0, 0, 1], [1, 1, 1])),
                    np.linalg.inv(trs_matrix([0, 2, 0], [0, 0, 0, 1], [1, 1, 1]))])
    skin = b.skin([0, 1], ibm)
    b.node(mesh=mesh, skin=skin, translation=[100, 0, 0])   # ignored for a skinned mesh
    b.scene([0, 2])
    qz = [0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)]
    b.animation([(1, "rotation", [0, 1], [[0, 0, 0, 1], qz], "LINEAR")])
    asset = load_gltf(b.write_glb(tmp_path / "m.glb"))
    rest = asset.world_matrices()
    assert np.allclose(asset.joint_matrices(0, rest), np.eye(4))
    item = asset.draw_list(rest)[0]
    assert item.skin == 0 and np.allclose(item.model_matrix, np.eye(4))
    lo, hi = asset.bounds()
    assert np.allclose(lo, [0, 0, 0]) and np.allclose(hi, [0.1, 3, 0])
    bent = asset.world_matrices(0, 1.0)
    j = asset.joint_matrices(0, bent)
    assert np.allclose(j[1] @ [0, 3, 0, 1], [-1, 2, 0, 1])     # (0, 1) above the joint → (−1, 0)
    lo, hi = asset.bounds(0, 1.0)
    assert np.allclose(lo, [-1, 0, 0]) and np.allclose(hi, [0.1, 2, 0])


def test_external_buffer_and_image_files_and_data_uri(tmp_path):
    import cv2
    b = GltfBuilder()
    cv2.imwrite(str(tmp_path / "tex ture.png"), np.full((3, 5, 3), (10, 20, 30), np.uint8))
    b.json["images"] = [{"uri": "tex%20ture.png"}]
    b.json["textures"] = [{"source": 0}]
    mat = b.material(pbrMetallicRoughness={"baseColorTexture": {"index": 0}})
    b.node(mesh=b.mesh(b.primitive(np.eye(3, dtype=np.float32), material=mat)))
    b.scene([0])
    for name, uri in (("ext.gltf", "ext.bin"), ("data.gltf", None)):
        asset = load_gltf(b.write_gltf(tmp_path / name, bin_uri=uri))
        assert asset.images[0].shape == (3, 5, 4)
        assert asset.images[0][0, 0].tolist() == [30, 20, 10, 255]      # BGR on disk → RGBA
        assert np.allclose(asset.meshes[0].primitives[0].positions, np.eye(3))


def test_warnings_for_ignored_features(tmp_path):
    b = GltfBuilder()
    b.use_extension("KHR_materials_sheen")
    prim = b.primitive(np.eye(3, dtype=np.float32))
    prim["targets"] = [{"POSITION": b.accessor(np.zeros((3, 3), np.float32))}]
    b.node(mesh=b.mesh(prim, b.primitive(np.eye(3, dtype=np.float32), mode=1)))
    b.scene([0])
    b.animation([(0, "weights", [0, 1], [[0], [1]], "LINEAR")])
    asset = load_gltf(b.write_glb(tmp_path / "m.glb"))
    text = " ".join(asset.warnings)
    assert "KHR_materials_sheen" in text and "morph" in text and "lines" in text
    assert len(asset.meshes[0].primitives) == 1 and asset.animations[0].channels == []


_unit = st.floats(-10, 10, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(st.tuples(_unit, _unit, _unit), st.tuples(_unit, _unit, _unit, _unit),
       st.tuples(*[st.floats(0.05, 20)] * 3))
def test_trs_round_trip_through_matrices(t, q, s):
    q = np.array(q)
    if np.linalg.norm(q) < 1e-3:
        q = np.array([0, 0, 0, 1.0])
    q = q / np.linalg.norm(q)
    m = trs_matrix(t, q, s)
    t2, q2, s2 = decompose_matrix(m)
    assert np.allclose(t2, t) and np.allclose(s2, s, rtol=1e-9, atol=1e-9)
    assert min(np.abs(q2 - q).max(), np.abs(q2 + q).max()) < 1e-7
    assert np.allclose(trs_matrix(t2, q2, s2), m, atol=1e-9)
