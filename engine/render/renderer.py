"""The compositing renderer: glTF objects lit by the shot's probes and key lights, drawn around the
camera centre into an equirect image (six MSAA cube faces resampled per pixel) or a perspective view.

Output is linear premultiplied RGBA float32, alpha = coverage, of the objects alone;
``camera_response.composite_over`` puts it over the footage. One OpenGL 3.3 context (headless EGL
by default) serves every frame; assets are uploaded once (``load_asset``). A view renders only
what it needs: no GL work without an object, and only the cube faces an object's bounds reach.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from panocomp.engine.geometry import pixel_grid_bearings, view_rotation
from panocomp.engine.gl_context import create_context

from .brdf_lut import load_split_sum_lut
from .frame_scene import DirectionalLight, FrameScene, ObjectStyle, Probe
from .gl_program import gl_matrix as _mat
from .gl_program import set_uniform as _uniform
from .gl_program import shader_source
from .gpu_asset import ALPHA_MODES, GL_NEAREST, SRGB_SLOTS, TEXTURE_SLOTS, AssetHandle, texture_for, upload_asset
from .local_scene import Caster, PlanePatch, plane_patch
from .plane_pass import PlanePass
from .shadows import ShadowAtlas
from .views import (CUBE_FACES, FACE_GUARD_PX, depth_range, face_size_for, polygon_in_view, projection_matrix,
                    view_matrix)

MAX_LIGHTS = 4
SHADOW_TILE = 1024
_UNIT = {"tex_base": 0, "tex_mr": 1, "tex_normal": 2, "tex_occlusion": 3, "tex_emissive": 4, "ggx_a": 5,
         "ggx_b": 6, "brdf_lut": 7, "joint_tex": 8, "shadow_atlas": 9}
_PBR_SHADERS = ("render_brdf.glsl", "render_material.glsl", "render_ibl.glsl", "render_lights.glsl",
                "render_shadow.glsl", "render_punctual.glsl", "render_pbr.frag")


@dataclass
class PassCounters:
    """What the renderer drew and what it skipped, since it was made (the skip rules, observable).
    A view is a cube face of an equirect frame or a perspective frame."""

    shadow_maps_drawn: int = 0
    shadow_maps_reused: int = 0
    object_views: int = 0          # views the objects were drawn into
    plane_views: int = 0           # views the local scene's plane was drawn into
    views_skipped: int = 0         # views with neither: the frame is copied through there


@dataclass
class FrameLayers:
    """A view's layers for ``camera_response.composite_over``: the objects (H, W, 4) premultiplied
    linear RGBA, and the relative change (H, W, 3) they make to the ground plane's light (its
    shadows and occlusion; None: no plane pass), 0 where they change nothing."""

    objects: np.ndarray
    plane_change: np.ndarray | None = None


def sphere_in_view(centre_eye: np.ndarray, radius: float, tan_x: float, tan_y: float) -> bool:
    """Whether a sphere (eye-space centre) reaches the view frustum |x| ≤ −z·tan_x, |y| ≤ −z·tan_y."""
    x, y, z = centre_eye
    if -z < -radius:
        return False
    for t, a in ((tan_x, x), (tan_y, y)):
        norm = math.sqrt(1.0 + t * t)
        if (-t * z - a) / norm < -radius or (-t * z + a) / norm < -radius:
            return False
    return True


def _read(fbo, width: int, height: int) -> np.ndarray:
    """(height, width, 4) float32 of a framebuffer, rows as GL stores them (bottom first)."""
    return np.frombuffer(fbo.read(components=4, dtype="f4"), np.float32).reshape(height, width, 4)


class _Draw:
    """One primitive of one object, ready to draw this frame."""

    __slots__ = ("handle", "prim", "model", "skin_tex", "style", "probe", "centroid")

    def __init__(self, handle, prim, model, skin_tex, style, probe, centroid):
        self.handle, self.prim, self.model, self.skin_tex = handle, prim, model, skin_tex
        self.style, self.probe, self.centroid = style, probe, centroid


@dataclass
class _Prepared:
    """A frame's per-view-independent work: what to draw, bounding spheres, casters, GL temporaries."""

    draws: list[_Draw]
    spheres: list[tuple[np.ndarray, float]]
    casters: list[Caster]
    casters_key: tuple
    temps: list


class Renderer:
    """Renders :class:`FrameScene` s; ``ctx``: an OpenGL 3.3 context to share (default: its own,
    headless). ``samples``: MSAA samples (clamped to what the driver offers); ``shadow_size``: texels
    of a light's shadow map. ``counters``: the passes drawn and skipped."""

    def __init__(self, ctx=None, samples: int = 4, lut_cache_dir=None, shadow_size: int = SHADOW_TILE):
        import moderngl

        self._own_ctx = ctx is None
        self.ctx = create_context() if ctx is None else ctx
        self.samples = max(0, min(int(samples), int(self.ctx.max_samples)))
        self.prog = self.ctx.program(vertex_shader=shader_source("render_mesh.vert"),
                                     fragment_shader=shader_source(*_PBR_SHADERS))
        self.depth_prog = self.ctx.program(vertex_shader=shader_source("render_mesh.vert"),
                                           fragment_shader=shader_source("render_depth.frag"))
        self.plane = PlanePass(self.ctx)
        for prog in (self.prog, self.depth_prog, self.plane.prog):
            for name, unit in _UNIT.items():
                _uniform(prog, name, unit)
        self.shadow_size = int(shadow_size)
        self._atlas: ShadowAtlas | None = None
        self.no_shadow = self.ctx.depth_texture((1, 1))
        self.no_shadow.compare_func = "<="
        self.counters = PassCounters()
        self.resample = self.ctx.program(vertex_shader=shader_source("synth_fullscreen.vert"),
                                         fragment_shader=shader_source("render_cube_to_equirect.frag"))
        self.resample_vao = self.ctx.vertex_array(self.resample, [])
        _uniform(self.resample, "bearings", 0)
        for k in range(6):
            _uniform(self.resample, f"face{k}", 1 + k)
        lut = load_split_sum_lut(lut_cache_dir)
        self.lut = self.ctx.texture(lut.shape[1::-1], 2, np.ascontiguousarray(lut).tobytes(), dtype="f4")
        self.lut.repeat_x = self.lut.repeat_y = False
        self.white = self.ctx.texture((1, 1), 4, bytes([255, 255, 255, 255]))
        self.black_env = self.ctx.texture((1, 1), 3, np.zeros(3, np.float32).tobytes(), dtype="f4")
        self.no_joints = self.ctx.texture((4, 1), 4, np.zeros(16, np.float32).tobytes(), dtype="f4")
        self.clear_face = self.ctx.texture((1, 1), 4, np.zeros(4, np.float32).tobytes(), dtype="f4")
        for t in (self.no_joints, self.clear_face):
            t.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self._targets: dict[tuple[int, int], tuple] = {}
        self._bearings: dict[tuple[int, int], object] = {}
        self._probe_tex: dict[int, tuple[Probe, object, float]] = {}
        self._handles: list[AssetHandle] = []

    # -- assets and probes -------------------------------------------------------------------
    def load_asset(self, asset) -> AssetHandle:
        """Upload an ``engine.gltf`` asset once; the handle goes into :class:`FrameScene` objects."""
        handle = upload_asset(self.ctx, self.prog, asset)
        self._handles.append(handle)
        return handle

    def unload_asset(self, handle: AssetHandle) -> None:
        """Release an uploaded asset before the renderer (a model file that changed on disk)."""
        if any(h is handle for h in self._handles):
            self._handles = [h for h in self._handles if h is not handle]
            handle.release()

    def _probe_texture(self, probe: Probe):
        """(texture, top mip level) of a probe's GGX chain, uploaded on first use."""
        hit = self._probe_tex.get(id(probe))
        if hit is not None and hit[0] is probe:
            return hit[1], hit[2]
        import cv2

        levels = len(probe.mips)
        rough = np.asarray(probe.roughness, np.float64)
        if levels > 1 and not np.allclose(rough, np.linspace(0.0, 1.0, levels), atol=1e-6):
            raise ValueError("the GGX chain's roughness must be linear from 0 to 1 (lighting.prefilter)")
        h0, w0 = probe.mips[0].shape[:2]
        tex = self.ctx.texture((w0, h0), 3, np.ascontiguousarray(probe.mips[0], np.float32).tobytes(), dtype="f4")
        if levels > 1:
            tex.build_mipmaps(0, levels - 1)
            for k in range(1, levels):
                size = (max(1, w0 >> k), max(1, h0 >> k))
                m = np.ascontiguousarray(probe.mips[k], np.float32)
                if m.shape[1::-1] != size:
                    m = cv2.resize(m, size, interpolation=cv2.INTER_AREA)
                tex.write(np.ascontiguousarray(m, np.float32).tobytes(), level=k)
        tex.filter = (self.ctx.LINEAR_MIPMAP_LINEAR, self.ctx.LINEAR)
        tex.repeat_y = False
        self._probe_tex[id(probe)] = (probe, tex, float(levels - 1))
        return tex, float(levels - 1)

    # -- one frame ---------------------------------------------------------------------------
    def _object_time(self, asset, style: ObjectStyle, time: float) -> tuple[int | None, float]:
        anim = style.animation
        if anim is None or not getattr(asset, "animations", None):
            return None, 0.0
        t = float(time) * float(style.speed)
        duration = float(asset.animations[anim].duration)
        return anim, (t % duration) if duration > 0 else 0.0

    def _prepare(self, scene: FrameScene) -> _Prepared:
        """Per-frame work shared by every view: node and joint matrices, probe choice, bounds, casters."""
        draws, spheres, casters, key, temps = [], [], [], [], []
        for handle, model, *rest in scene.objects:
            style = rest[0] if rest else ObjectStyle()
            asset = handle.asset
            model = np.asarray(model, np.float64).reshape(4, 4)
            anim, t = self._object_time(asset, style, scene.time)
            world = asset.world_matrices(anim, t)
            lo, hi = (np.asarray(b, np.float64) for b in asset.bounds(anim, t))
            centre = (model @ np.append(0.5 * (lo + hi), 1.0))[:3]
            radius = 0.5 * float(np.linalg.norm(hi - lo)) * float(np.max(np.linalg.norm(model[:3, :3], axis=0)))
            spheres.append((centre, max(radius, 1e-6)))
            if style.cast_shadows:
                corners = np.stack(np.meshgrid(*zip(lo, hi), indexing="ij"), axis=-1).reshape(-1, 3)
                corners = corners @ model[:3, :3].T + model[:3, 3]
                casters.append(Caster(centre, max(radius, 1e-6), corners.min(axis=0), corners.max(axis=0)))
                key.append((id(handle), model.tobytes(), anim, t))
            probe = self._probe_binding(scene, centre)
            skins: dict[int, object] = {}
            for item in asset.draw_list(world):
                prim = handle.primitives[(item.mesh, item.primitive)]
                skin_tex = None
                if item.skin is not None:
                    if item.skin not in skins:
                        joints = np.asarray(asset.joint_matrices(item.skin, world), np.float32)
                        tex = self.ctx.texture((4, len(joints)), 4, np.ascontiguousarray(
                            np.swapaxes(joints, 1, 2)).tobytes(), dtype="f4")
                        tex.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
                        skins[item.skin] = tex
                        temps.append(tex)
                    skin_tex = skins[item.skin]
                m = model if item.skin is not None else model @ np.asarray(item.model_matrix, np.float64)
                draws.append(_Draw(handle, prim, m, skin_tex, style, probe, (m @ np.append(prim.centroid, 1.0))[:3]))
        return _Prepared(draws, spheres, casters, tuple(key), temps)

    def _probe_binding(self, scene: FrameScene, position: np.ndarray):
        """(sh9 blended, [(texture, top level, weight)]) of the probes lighting ``position``."""
        if scene.probes is None or not scene.probes.probes:
            return None
        ws = scene.probes.weights(position)
        sh = sum(w * np.asarray(scene.probes.probes[k].sh9, np.float64) for k, w in ws)
        return sh, [(*self._probe_texture(scene.probes.probes[k]), w) for k, w in ws]

    def _begin_frame(self, scene: FrameScene, prep: _Prepared, plane: bool) -> PlanePatch | None:
        """The shadow maps (drawn or kept) and the lights of the frame on every program; the local
        scene's patch when the plane pass has something to draw (``plane``: wanted at all)."""
        lights = list(scene.lights)[:MAX_LIGHTS]
        frusta = [None] * len(lights)
        if lights and prep.casters:
            if self._atlas is None:
                self._atlas = ShadowAtlas(self.ctx, self.shadow_size)
            frusta = self._atlas.update(lights, [(c.centre, c.radius) for c in prep.casters], prep.casters_key,
                                        lambda vp: self._draw_depth(prep.draws, vp), self.counters)
        where = np.zeros((MAX_LIGHTS, 4), np.float32)
        power = np.zeros((MAX_LIGHTS, 3), np.float32)
        spec, on = np.zeros(MAX_LIGHTS, np.int32), np.zeros(MAX_LIGHTS, np.int32)
        mats = np.tile(np.eye(4, dtype=np.float32), (MAX_LIGHTS, 1, 1))
        tiles, spans = np.zeros((MAX_LIGHTS, 4), np.float32), np.ones(MAX_LIGHTS, np.float32)
        for i, (lt, fr) in enumerate(zip(lights, frusta)):
            if isinstance(lt, DirectionalLight):
                d = np.asarray(lt.direction, np.float64)
                where[i] = [*(d / np.linalg.norm(d)), 0.0]
                power[i] = lt.irradiance
            else:
                where[i] = [*np.asarray(lt.position, np.float64), 1.0]
                power[i] = lt.intensity
            spec[i] = int(lt.specular)
            if fr is not None:
                on[i], mats[i], tiles[i], spans[i] = 1, fr.matrix, self._atlas.tile_rect(i), fr.span
        for prog in (self.prog, self.plane.prog):
            _uniform(prog, "n_lights", len(lights))
            _uniform(prog, "light_where", where.tobytes())
            _uniform(prog, "light_power", power.tobytes())
            _uniform(prog, "light_specular", spec.tobytes())
            _uniform(prog, "shadow_on", on.tobytes())
            _uniform(prog, "shadow_matrix", _mat(mats))
            _uniform(prog, "shadow_tile", tiles.tobytes())
            _uniform(prog, "shadow_span", spans.tobytes())
            _uniform(prog, "shadow_texel", 1.0 / self.shadow_size)
        _uniform(self.prog, "cam_pos", tuple(float(v) for v in np.asarray(scene.centre, np.float64).reshape(3)))
        self.lut.use(_UNIT["brdf_lut"])
        (self._atlas.texture if self._atlas is not None else self.no_shadow).use(_UNIT["shadow_atlas"])
        if not plane or scene.ground_y is None or float(np.asarray(scene.centre).reshape(3)[1]) <= scene.ground_y:
            return None
        patch = plane_patch(scene.ground_y, prep.casters, [lt for lt, fr in zip(lights, frusta) if fr is not None])
        if patch is not None:
            x0, z0, x1, z1 = patch.rect
            probe = self._probe_binding(scene, np.array([0.5 * (x0 + x1), patch.y, 0.5 * (z0 + z1)]))
            self.plane.set_patch(patch, None if probe is None else probe[0])
        return patch

    def _draw_depth(self, draws: list[_Draw], view_proj: np.ndarray) -> None:
        """The casters' depth through ``view_proj`` (the shadow pass; every caster taken as opaque)."""
        import moderngl

        prog = self.depth_prog
        _uniform(prog, "view_proj", _mat(view_proj))
        for d in draws:
            if not d.style.cast_shadows:
                continue
            _uniform(prog, "model", _mat(d.model))
            _uniform(prog, "skinned", int(d.skin_tex is not None))
            (d.skin_tex or self.no_joints).use(_UNIT["joint_tex"])
            d.prim.vao_for(self.ctx, prog).render(moderngl.TRIANGLES)

    def _draw_uniforms(self, d: _Draw) -> None:
        prog, mat, style = self.prog, d.prim.material, d.style
        _uniform(prog, "model", _mat(d.model))
        _uniform(prog, "skinned", int(d.skin_tex is not None))
        (d.skin_tex or self.no_joints).use(_UNIT["joint_tex"])
        _uniform(prog, "has_colours", int(d.prim.has_colours))
        _uniform(prog, "has_tangents", int(d.prim.has_tangents))
        _uniform(prog, "base_colour_factor", tuple(float(v) for v in mat.base_color_factor))
        _uniform(prog, "metallic_factor", float(mat.metallic_factor))
        _uniform(prog, "roughness_factor", float(mat.roughness_factor))
        _uniform(prog, "emissive_factor", tuple(float(v) for v in mat.emissive_factor))
        _uniform(prog, "alpha_mode", ALPHA_MODES[mat.alpha_mode])
        _uniform(prog, "alpha_cutoff", float(mat.alpha_cutoff))
        _uniform(prog, "normal_scale", float(mat.normal_scale))
        _uniform(prog, "occlusion_strength", float(mat.occlusion_strength))
        _uniform(prog, "tint", tuple(float(v) for v in (style.tint or (1.0, 1.0, 1.0))))
        _uniform(prog, "override_roughness", -1.0 if style.roughness is None else float(style.roughness))
        _uniform(prog, "override_metallic", -1.0 if style.metallic is None else float(style.metallic))
        on, coord = np.zeros(5, np.int32), np.zeros(5, np.int32)
        uv = np.tile(np.eye(3, dtype=np.float32), (5, 1, 1))
        wrap = np.full((5, 2), 10497, np.int32)
        for k, slot in enumerate(TEXTURE_SLOTS):
            ref = getattr(mat, slot)
            tex = self.white
            if ref is not None:
                tex = texture_for(self.ctx, d.handle, ref.image, slot in SRGB_SLOTS, ref.mag_filter == GL_NEAREST)
                on[k], coord[k] = 1, int(ref.texcoord)
                uv[k] = np.asarray(ref.uv_transform, np.float32)
                wrap[k] = (int(ref.wrap_s), int(ref.wrap_t))
            tex.use(k)
        _uniform(prog, "tex_on", on.tobytes())
        _uniform(prog, "tex_coord", coord.tobytes())
        _uniform(prog, "tex_uv", _mat(uv))
        _uniform(prog, "tex_wrap", wrap.tobytes())
        self._bind_probe(d.probe)

    def _bind_probe(self, probe) -> None:
        prog = self.prog
        if probe is None:
            _uniform(prog, "has_probe", 0)
            self.black_env.use(_UNIT["ggx_a"])
            self.black_env.use(_UNIT["ggx_b"])
            return
        sh, texs = probe
        _uniform(prog, "has_probe", 1)
        _uniform(prog, "sh9", np.asarray(sh, np.float32).tobytes())
        tex_a, top_a, _ = texs[0]
        tex_b, top_b, w_b = texs[1] if len(texs) > 1 else (tex_a, top_a, 0.0)
        tex_a.use(_UNIT["ggx_a"])
        tex_b.use(_UNIT["ggx_b"])
        _uniform(prog, "ggx_top_a", top_a)
        _uniform(prog, "ggx_top_b", top_b)
        _uniform(prog, "probe_b_weight", float(w_b))

    def _draw(self, draws: list[_Draw], view: np.ndarray, proj: np.ndarray, centre: np.ndarray, fbo) -> None:
        """Every primitive into ``fbo``: opaque and masked ones first, blended ones back to front."""
        import moderngl

        ctx = self.ctx
        fbo.use()
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        ctx.enable(moderngl.DEPTH_TEST | moderngl.BLEND)
        ctx.blend_func = moderngl.ONE, moderngl.ONE_MINUS_SRC_ALPHA
        _uniform(self.prog, "view_proj", _mat(proj @ view))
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
                self._draw_uniforms(d)
                d.prim.vao.render(moderngl.TRIANGLES)
        fbo.depth_mask = True
        ctx.disable(moderngl.CULL_FACE)
        ctx.front_face = "ccw"

    def _msaa(self, width: int, height: int):
        """The multisampled framebuffer of a size, kept for reuse."""
        key = ("msaa", int(width), int(height))
        if key not in self._targets:
            colour = self.ctx.renderbuffer(key[1:], 4, samples=self.samples, dtype="f4")
            depth = self.ctx.depth_renderbuffer(key[1:], samples=self.samples)
            self._targets[key] = (self.ctx.framebuffer(color_attachments=[colour], depth_attachment=depth),
                                  colour, depth)
        return self._targets[key][0]

    def _resolved(self, width: int, height: int, slot: int = 0):
        """(texture, framebuffer) ``slot`` of a size that the MSAA image resolves into, kept for reuse."""
        key = ("resolved", int(width), int(height), slot)
        if key not in self._targets:
            tex = self.ctx.texture(key[1:3], 4, dtype="f4")
            tex.repeat_x = tex.repeat_y = False
            self._targets[key] = (tex, self.ctx.framebuffer(color_attachments=[tex]))
        return self._targets[key]

    def _render_view(self, prep: _Prepared, rotation, centre, tan_x, width, height, slot=0):
        """Draw the objects through eye-to-world ``rotation`` into the resolved target ``slot`` of
        (width, height); (texture, framebuffer), or None when no object reaches the view."""
        view = view_matrix(rotation, centre)
        tan_y = tan_x * height / width
        if not any(sphere_in_view((view @ np.append(c, 1.0))[:3], r, tan_x, tan_y) for c, r in prep.spheres):
            return None
        msaa = self._msaa(width, height)
        near_far = depth_range(prep.spheres, centre, tan_x, tan_y)
        self._draw(prep.draws, view, projection_matrix(tan_x, width / height, *near_far), centre, msaa)
        tex, fbo = self._resolved(width, height, slot)
        self.ctx.copy_framebuffer(fbo, msaa)
        return tex, fbo

    def _render_plane_view(self, patch: PlanePatch | None, rotation, centre, tan_x, width, height, slot):
        """The plane pass through the same camera into target ``slot``; (texture, framebuffer), or
        None when there is no patch or it lies outside the view."""
        if patch is None:
            return None
        view = view_matrix(rotation, centre)
        tan_y = tan_x * height / width
        corners = patch.corners() @ view[:3, :3].T + view[:3, 3]
        if not polygon_in_view(corners, tan_x, tan_y):
            return None
        height_above = float(np.asarray(centre).reshape(3)[1]) - patch.y
        far = float(np.max(np.linalg.norm(corners, axis=1))) * 1.01
        near = max(0.99 * height_above / math.sqrt(1.0 + tan_x ** 2 + tan_y ** 2), 1e-6 * far)
        tex, fbo = self._resolved(width, height, slot)
        self.plane.draw(projection_matrix(tan_x, width / height, near, far) @ view, fbo)
        return tex, fbo

    def _count(self, objects, plane) -> None:
        self.counters.object_views += objects is not None
        self.counters.plane_views += plane is not None
        self.counters.views_skipped += objects is None and plane is None

    def render_perspective(self, scene: FrameScene, yaw: float, pitch: float, fov: float, width: int,
                           height: int) -> np.ndarray:
        """(H, W, 4) float32 premultiplied linear RGBA of the objects alone in a view at ``yaw``,
        ``pitch`` (radians, the camera frame) with horizontal field of view ``fov``; pixels per
        engine.geometry.perspective."""
        return self.perspective_layers(scene, yaw, pitch, fov, width, height, plane=False).objects

    def perspective_layers(self, scene: FrameScene, yaw: float, pitch: float, fov: float, width: int,
                           height: int, plane: bool = True) -> FrameLayers:
        """The objects and (``plane``) the ground plane's change of a perspective view."""
        width, height = int(width), int(height)
        out = FrameLayers(np.zeros((height, width, 4), np.float32))
        if not scene.objects:
            self.counters.views_skipped += 1
            return out
        rot = np.asarray(scene.rotation, np.float64).reshape(3, 3) @ view_rotation(yaw, pitch)
        centre = np.asarray(scene.centre, np.float64).reshape(3)
        tan_x = math.tan(0.5 * fov)
        prep = self._prepare(scene)
        try:
            patch = self._begin_frame(scene, prep, plane)
            got = self._render_view(prep, rot, centre, tan_x, width, height)
            if got is not None:   # rows come back bottom first
                out.objects = _read(got[1], width, height)[::-1].copy()
            flat = self._render_plane_view(patch, rot, centre, tan_x, width, height, slot=1)
            if flat is not None:
                out.plane_change = _read(flat[1], width, height)[::-1, :, :3].copy()
            self._count(got, flat)
        finally:
            for t in prep.temps:
                t.release()
        return out

    def render_equirect(self, scene: FrameScene, width: int, height: int) -> np.ndarray:
        """(H, W, 4) float32 premultiplied linear RGBA of the objects alone in the camera's own frame,
        equirect mapping of docs/conventions.md (see :meth:`equirect_layers`)."""
        return self.equirect_layers(scene, width, height, plane=False).objects

    def equirect_layers(self, scene: FrameScene, width: int, height: int, plane: bool = True) -> FrameLayers:
        """The objects and (``plane``) the ground plane's change in the camera's own frame: six 90°
        cube faces (each with a guard band, so lookups never cross a face edge) resampled at every
        pixel's bearing (engine.geometry.pixel_grid_bearings); a face that neither an object nor the
        plane's changed patch reaches is not drawn, and a layer no face holds is not resampled."""
        width, height = int(width), int(height)
        out = FrameLayers(np.zeros((height, width, 4), np.float32))
        if not scene.objects:
            self.counters.views_skipped += 6
            return out
        rot = np.asarray(scene.rotation, np.float64).reshape(3, 3)
        centre = np.asarray(scene.centre, np.float64).reshape(3)
        face = face_size_for(width)
        size = face + 2 * FACE_GUARD_PX
        prep = self._prepare(scene)
        objects, planes = [], []
        try:
            patch = self._begin_frame(scene, prep, plane)
            for k in range(6):
                r = rot @ CUBE_FACES[k]
                objects.append(self._render_view(prep, r, centre, size / face, size, size, slot=k))
                planes.append(self._render_plane_view(patch, r, centre, size / face, size, size, slot=7 + k))
                self._count(objects[-1], planes[-1])
        finally:
            for t in prep.temps:
                t.release()
        if any(f is not None for f in objects):
            out.objects = self._resample([f and f[0] for f in objects], width, height, face / size, slot=6)
        if any(f is not None for f in planes):
            out.plane_change = self._resample([f and f[0] for f in planes], width, height, face / size,
                                              slot=13)[..., :3].copy()
        return out

    def _resample(self, faces, width: int, height: int, face_scale: float, slot: int) -> np.ndarray:
        key = (width, height)
        _, fbo = self._resolved(width, height, slot)
        if key not in self._bearings:
            b = np.ascontiguousarray(pixel_grid_bearings(width, height), np.float32)
            tex = self.ctx.texture(key, 3, b.tobytes(), dtype="f4")
            tex.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
            self._bearings[key] = tex
        self._bearings[key].use(0)
        for k, tex in enumerate(faces):
            (tex or self.clear_face).use(1 + k)
        _uniform(self.resample, "face_rot", _mat(CUBE_FACES))
        _uniform(self.resample, "face_scale", float(face_scale))
        fbo.use()
        self.ctx.disable(self.ctx.BLEND | self.ctx.DEPTH_TEST)
        self.resample_vao.render(vertices=3)
        # rows come back bottom first, which is where row 0 of the bearings went: the image's top
        return _read(fbo, width, height)

    def release(self) -> None:
        for h in self._handles:
            h.release()
        for objs in self._targets.values():
            for o in objs:
                o.release()
        for tex in self._bearings.values():
            tex.release()
        for _, tex, _ in self._probe_tex.values():
            tex.release()
        if self._atlas is not None:
            self._atlas.release()
        self.plane.release()
        for o in (self.lut, self.white, self.black_env, self.no_joints, self.clear_face, self.no_shadow,
                  self.resample_vao, self.resample, self.depth_prog, self.prog):
            o.release()
        self._atlas = None
        self._handles, self._targets, self._bearings, self._probe_tex = [], {}, {}, {}
        if self._own_ctx:
            self.ctx.release()

    def __enter__(self) -> "Renderer":
        return self

    def __exit__(self, *exc) -> None:
        self.release()
