"""The objects' pass: every primitive drawn with the metallic-roughness shader (``render_pbr.frag``)
compiled for what it uses (its material's textures and alpha mode, its probes, the frame's key lights
and shadows: ``gl_program.ProgramVariants``), and the casters' depth for the shadow maps."""
from __future__ import annotations

import numpy as np

from .gl_program import ProgramVariants, gl_matrix
from .gl_program import set_uniform as _uniform
from .gpu_asset import GL_NEAREST, SRGB_SLOTS, TEXTURE_SLOTS, texture_for

UNITS = {"tex_base": 0, "tex_mr": 1, "tex_normal": 2, "tex_occlusion": 3, "tex_emissive": 4, "ggx_a": 5,
         "ggx_b": 6, "brdf_lut": 7, "joint_tex": 8, "shadow_atlas": 9}
PBR_SHADERS = ("render_brdf.glsl", "render_material.glsl", "render_ibl.glsl", "render_lights.glsl",
               "render_shadow.glsl", "render_punctual.glsl", "render_pbr.frag")
_SLOT_DEFINES = ("USE_TEX_BASE", "USE_TEX_MR", "USE_NORMAL_MAP", "USE_TEX_OCCLUSION", "USE_TEX_EMISSIVE")


class Draw:
    """One primitive of one object, ready to draw this frame."""

    __slots__ = ("handle", "prim", "model", "skin_tex", "style", "probe", "centroid")

    def __init__(self, handle, prim, model, skin_tex, style, probe, centroid):
        self.handle, self.prim, self.model, self.skin_tex = handle, prim, model, skin_tex
        self.style, self.probe, self.centroid = style, probe, centroid


def material_defines(prim) -> frozenset:
    """The shader features a primitive's material uses."""
    mat = prim.material
    out = {"ALPHA_MASK"} if mat.alpha_mode == "MASK" else ({"ALPHA_BLEND"} if mat.alpha_mode == "BLEND" else set())
    for slot, name in zip(TEXTURE_SLOTS, _SLOT_DEFINES):
        if getattr(mat, slot) is not None and (slot != "normal_texture" or prim.has_tangents):
            out.add(name)
    return frozenset(out)


def light_defines(kinds: list[tuple[bool, bool, int]], sun_patch: bool = False) -> frozenset:
    """The defines of a frame's key lights (render_lights.glsl): per light (a lamp, drawn with its
    highlight, its shadow map: 0 none, 1 a tile, 2 a cube); ``sun_patch``: a sun lights only what
    its sunlit patch casts."""
    codes = [4 * bool(lamp) + 8 * bool(specular) + int(shadow) for lamp, specular, shadow in kinds]
    out = {f"N_LIGHTS {len(codes)}"} | {f"LIGHT_KIND_{i} {c}" for i, c in enumerate(codes)}
    return frozenset(out | ({"SUN_PATCH"} if sun_patch else set()))


class ObjectPass:
    """The shader variants, the default textures and the frame's light features."""

    def __init__(self, ctx, anisotropy: float):
        import moderngl

        self.ctx, self.anisotropy = ctx, float(anisotropy)
        self.pbr = ProgramVariants(ctx, ("render_mesh.vert",), PBR_SHADERS)
        self.depth = ProgramVariants(ctx, ("render_mesh.vert",), ("render_depth.frag",))
        for name, unit in UNITS.items():
            self.pbr.set(name, unit)
            self.depth.set(name, unit)
        self.white = ctx.texture((1, 1), 4, bytes([255, 255, 255, 255]))
        self.black_env = ctx.texture((1, 1), 3, np.zeros(3, np.float32).tobytes(), dtype="f4")
        self.no_joints = ctx.texture((4, 1), 4, np.zeros(16, np.float32).tobytes(), dtype="f4")
        self.no_joints.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self.set_lights(frozenset({"N_LIGHTS 0"}))

    @property
    def base_program(self):
        """A variant to make the primitives' first vertex arrays for (every variant takes the same inputs)."""
        return self.pbr.get(self.frame_defines)

    def set_lights(self, defines: frozenset) -> None:
        """The frame's key lights as compiled in (:func:`light_defines`)."""
        self.frame_defines = frozenset(defines)

    def _defines(self, d: Draw) -> frozenset:
        out = set(self.frame_defines | material_defines(d.prim))
        if d.skin_tex is not None:
            out.add("SKINNED")
        if d.probe is not None:
            out.add("PROBE")
            if len(d.probe[1]) > 1 and d.probe[1][1][2] > 0.0:
                out.add("PROBE_B")
        return frozenset(out)

    def draw_depth(self, draws: list[Draw], view_proj: np.ndarray) -> None:
        """The casters' depth through ``view_proj`` (the shadow pass; every caster taken as opaque)."""
        import moderngl

        self.depth.set("view_proj", gl_matrix(view_proj))
        for d in draws:
            if not d.style.cast_shadows:
                continue
            prog = self.depth.get({"SKINNED"} if d.skin_tex is not None else ())
            _uniform(prog, "model", gl_matrix(d.model))
            (d.skin_tex or self.no_joints).use(UNITS["joint_tex"])
            d.prim.vao_for(self.ctx, prog).render(moderngl.TRIANGLES)

    def _draw_uniforms(self, prog, d: Draw) -> None:
        mat, style = d.prim.material, d.style
        _uniform(prog, "model", gl_matrix(d.model))
        (d.skin_tex or self.no_joints).use(UNITS["joint_tex"])
        _uniform(prog, "has_colours", int(d.prim.has_colours))
        _uniform(prog, "base_colour_factor", tuple(float(v) for v in mat.base_color_factor))
        _uniform(prog, "metallic_factor", float(mat.metallic_factor))
        _uniform(prog, "roughness_factor", float(mat.roughness_factor))
        _uniform(prog, "emissive_factor", tuple(float(v) for v in mat.emissive_factor))
        _uniform(prog, "alpha_cutoff", float(mat.alpha_cutoff))
        _uniform(prog, "normal_scale", float(mat.normal_scale))
        _uniform(prog, "occlusion_strength", float(mat.occlusion_strength))
        _uniform(prog, "tint", tuple(float(v) for v in (style.tint or (1.0, 1.0, 1.0))))
        _uniform(prog, "override_roughness", -1.0 if style.roughness is None else float(style.roughness))
        _uniform(prog, "override_metallic", -1.0 if style.metallic is None else float(style.metallic))
        coord = np.zeros(5, np.int32)
        uv = np.tile(np.eye(3, dtype=np.float32), (5, 1, 1))
        wrap = np.full((5, 2), 10497, np.int32)
        for k, slot in enumerate(TEXTURE_SLOTS):
            ref = getattr(mat, slot)
            tex = self.white
            if ref is not None:
                tex = texture_for(self.ctx, d.handle, ref.image, slot in SRGB_SLOTS, ref.mag_filter == GL_NEAREST,
                                  self.anisotropy)
                coord[k] = int(ref.texcoord)
                uv[k] = np.asarray(ref.uv_transform, np.float32)
                wrap[k] = (int(ref.wrap_s), int(ref.wrap_t))
            tex.use(k)
        _uniform(prog, "tex_coord", coord.tobytes())
        _uniform(prog, "tex_uv", gl_matrix(uv))
        _uniform(prog, "tex_wrap", wrap.tobytes())
        self._bind_probe(prog, d.probe)

    def _bind_probe(self, prog, probe) -> None:
        if probe is None:
            self.black_env.use(UNITS["ggx_a"])
            self.black_env.use(UNITS["ggx_b"])
            return
        sh, texs = probe
        _uniform(prog, "sh9", np.asarray(sh, np.float32).tobytes())
        tex_a, top_a, _ = texs[0]
        tex_b, top_b, w_b = texs[1] if len(texs) > 1 else (tex_a, top_a, 0.0)
        tex_a.use(UNITS["ggx_a"])
        tex_b.use(UNITS["ggx_b"])
        _uniform(prog, "ggx_top_a", top_a)
        _uniform(prog, "ggx_top_b", top_b)
        _uniform(prog, "probe_b_weight", float(w_b))

    def draw(self, draws: list[Draw], view_proj: np.ndarray, centre: np.ndarray, fbo) -> None:
        """Every primitive into ``fbo`` (cleared first, inside its scissor): opaque and masked ones
        first, blended ones back to front."""
        import moderngl

        ctx = self.ctx
        fbo.use()
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        ctx.enable(moderngl.DEPTH_TEST | moderngl.BLEND)
        ctx.blend_func = moderngl.ONE, moderngl.ONE_MINUS_SRC_ALPHA
        self.pbr.set("view_proj", gl_matrix(view_proj))
        solid = [d for d in draws if not d.prim.blend]
        blended = sorted((d for d in draws if d.prim.blend),
                         key=lambda d: -float(np.linalg.norm(d.centroid - centre)))
        for group, depth_write in ((solid, True), (blended, False)):
            fbo.depth_mask = depth_write
            for d in group:
                if d.prim.double_sided:
                    ctx.disable(moderngl.CULL_FACE)
                else:
                    ctx.enable(moderngl.CULL_FACE)
                    ctx.cull_face = "back"
                ctx.front_face = "cw" if np.linalg.det(d.model[:3, :3]) < 0 else "ccw"
                prog = self.pbr.get(self._defines(d))
                self._draw_uniforms(prog, d)
                d.prim.vao_for(ctx, prog).render(moderngl.TRIANGLES)
        fbo.depth_mask = True
        ctx.disable(moderngl.CULL_FACE)
        ctx.front_face = "ccw"

    def release(self) -> None:
        self.pbr.release()
        self.depth.release()
        for o in (self.white, self.black_env, self.no_joints):
            o.release()


__all__ = ["ObjectPass", "Draw", "UNITS", "PBR_SHADERS", "material_defines"]
