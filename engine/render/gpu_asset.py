"""A glTF asset on the GPU: vertex and index buffers per primitive, textures per image (sRGB or linear
as the material slot says), the materials as the shader's uniforms. Built from the plain numpy
``engine.gltf`` records (``GltfAsset``), so the reader never touches GL."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

GL_SRGB8_ALPHA8 = 0x8C43
GL_NEAREST = 9728
TEXTURE_SLOTS = ("base_color_texture", "metallic_roughness_texture", "normal_texture", "occlusion_texture",
                 "emissive_texture")
SRGB_SLOTS = frozenset({"base_color_texture", "emissive_texture"})
ALPHA_MODES = {"OPAQUE": 0, "MASK": 1, "BLEND": 2}
# (attribute, GL format, shader input); joints go up as floats (exact below 2^24)
ATTRIBUTES = (("positions", "3f", "in_position"), ("normals", "3f", "in_normal"), ("tangents", "4f", "in_tangent"),
              ("uv0", "2f", "in_uv0"), ("uv1", "2f", "in_uv1"), ("colours", "4f", "in_colour"),
              ("joints", "4f", "in_joints"), ("weights", "4f", "in_weights"))


@dataclass
class GpuPrimitive:
    vao: Any
    buffers: list
    material: Any                # an engine.gltf Material
    has_tangents: bool
    has_colours: bool
    centroid: np.ndarray         # model space, for sorting blended primitives
    double_sided: bool
    blend: bool
    content: list = field(default_factory=list)      # (buffer, format, attribute) of the vertex buffers
    index_buffer: Any = None
    other_vaos: dict = field(default_factory=dict)   # program glo → vertex array (the shadow pass)

    def vao_for(self, ctx, program):
        """A vertex array of this primitive's buffers for another program (the shadow pass)."""
        vao = self.other_vaos.get(program.glo)
        if vao is None:
            vao = ctx.vertex_array(program, self.content, index_buffer=self.index_buffer,
                                   index_element_size=4, skip_errors=True)
            self.other_vaos[program.glo] = vao
        return vao


@dataclass
class AssetHandle:
    """What ``Renderer.load_asset`` returns: the asset and its GPU objects (release with the renderer)."""

    asset: Any
    primitives: dict[tuple[int, int], GpuPrimitive] = field(default_factory=dict)
    textures: dict[tuple[int, bool, bool], Any] = field(default_factory=dict)

    def release(self) -> None:
        for prim in self.primitives.values():
            prim.vao.release()
            for vao in prim.other_vaos.values():
                vao.release()
            for b in prim.buffers:
                b.release()
        for tex in self.textures.values():
            tex.release()
        self.primitives.clear()
        self.textures.clear()


def _material(asset, index: int | None):
    if index is None:
        from panocomp.engine.gltf import default_material
        return default_material()
    return asset.materials[index]


def upload_asset(ctx, program, asset) -> AssetHandle:
    """GPU buffers of every primitive of ``asset`` for ``program`` (the mesh shader)."""
    handle = AssetHandle(asset)
    for mi, mesh in enumerate(asset.meshes):
        for pi, prim in enumerate(mesh.primitives):
            buffers, content = [], []
            for attr, fmt, name in ATTRIBUTES:
                data = getattr(prim, attr, None)
                if data is None:
                    continue
                buf = ctx.buffer(np.ascontiguousarray(data, np.float32).tobytes())
                buffers.append(buf)
                content.append((buf, fmt, name))
            ibo = ctx.buffer(np.ascontiguousarray(prim.indices, np.uint32).tobytes())
            buffers.append(ibo)
            vao = ctx.vertex_array(program, content, index_buffer=ibo, index_element_size=4, skip_errors=True)
            mat = _material(asset, prim.material)
            handle.primitives[(mi, pi)] = GpuPrimitive(
                vao=vao, buffers=buffers, material=mat, has_tangents=prim.tangents is not None,
                has_colours=prim.colours is not None,
                centroid=np.asarray(prim.positions, np.float64).mean(axis=0),
                double_sided=bool(mat.double_sided), blend=mat.alpha_mode == "BLEND", content=content,
                index_buffer=ibo)
    return handle


def texture_for(ctx, handle: AssetHandle, image: int, srgb: bool, nearest: bool, anisotropy: float = 8.0):
    """The GL texture of ``asset.images[image]`` (mipmapped, ``anisotropy``), decoded as sRGB or not."""
    key = (int(image), bool(srgb), bool(nearest))
    tex = handle.textures.get(key)
    if tex is None:
        img = np.ascontiguousarray(handle.asset.images[image], np.uint8)
        h, w = img.shape[:2]
        # image row 0 goes to t = 0: glTF's UV origin is the image's top-left corner
        tex = ctx.texture((w, h), 4, img.tobytes(), internal_format=GL_SRGB8_ALPHA8 if srgb else None)
        tex.build_mipmaps()
        tex.filter = (ctx.LINEAR_MIPMAP_LINEAR, ctx.NEAREST if nearest else ctx.LINEAR)
        tex.anisotropy = float(anisotropy)
        handle.textures[key] = tex
    return tex


__all__ = ["AssetHandle", "GpuPrimitive", "upload_asset", "texture_for", "TEXTURE_SLOTS", "SRGB_SLOTS",
           "ALPHA_MODES", "GL_NEAREST"]


def joint_texture(ctx, joints):
    """A skin's (J, 4, 4) joint matrices as a 4 × J RGBA32F texture (one texel per matrix column,
    fetched by the vertex shader), nearest-sampled."""
    data = np.ascontiguousarray(np.swapaxes(np.asarray(joints, np.float32), 1, 2))
    tex = ctx.texture((4, len(data)), 4, data.tobytes(), dtype="f4")
    tex.filter = (ctx.NEAREST, ctx.NEAREST)
    return tex


def primitive_draws(ctx, asset, handle: "AssetHandle", world, model: np.ndarray, temps: list):
    """(uploaded primitive, model matrix, joint texture or None) of each primitive ``asset`` draws
    at node matrices ``world`` under ``model``; a skin's joint texture is built once per call and
    appended to ``temps`` (released after the frame). A skinned primitive's matrix is ``model``
    alone: its joints carry the node transforms."""
    skins: dict[int, object] = {}
    for item in asset.draw_list(world):
        prim = handle.primitives.get((item.mesh, item.primitive))
        if prim is None:
            continue
        tex = None
        if item.skin is not None:
            if item.skin not in skins:
                skins[item.skin] = joint_texture(ctx, asset.joint_matrices(item.skin, world))
                temps.append(skins[item.skin])
            tex = skins[item.skin]
        m = model if item.skin is not None else model @ np.asarray(item.model_matrix, np.float64)
        yield prim, m, tex
