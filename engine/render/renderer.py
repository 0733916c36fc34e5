"""The compositing renderer: glTF objects lit by the shot's probes and key lights, drawn around the
camera centre into an equirect image (six MSAA cube faces resampled per pixel) or a perspective view.

Output is linear premultiplied RGBA float32, alpha = coverage, of the objects alone;
``camera_response.composite_over`` puts it over the footage. One OpenGL 3.3 context (headless EGL
by default) serves every frame; assets are uploaded once (``load_asset``). A view renders only
what it needs: no GL work without an object, and only the cube faces an object's bounds reach.
"""
from __future__ import annotations

import math
from importlib import resources as _res

import numpy as np

from panocomp.engine.geometry import pixel_grid_bearings, view_rotation
from panocomp.engine.synth.renderer import create_context

from .brdf_lut import load_split_sum_lut
from .frame_scene import DirectionalLight, FrameScene, ObjectStyle, Probe
from .gpu_asset import ALPHA_MODES, GL_NEAREST, SRGB_SLOTS, TEXTURE_SLOTS, AssetHandle, texture_for, upload_asset
from .views import CUBE_FACES, FACE_GUARD_PX, depth_range, face_size_for, projection_matrix, view_matrix

_GLSL_VERSION = "#version 330 core\n"
MAX_LIGHTS = 4
_UNIT = {"tex_base": 0, "tex_mr": 1, "tex_normal": 2, "tex_occlusion": 3, "tex_emissive": 4, "ggx_a": 5,
         "ggx_b": 6, "brdf_lut": 7, "joint_tex": 8}


def shader_source(*names: str) -> str:
    """The GLSL version line and the named files of ``resources/shaders``, in order."""
    folder = _res.files("panocomp.resources") / "shaders"
    return _GLSL_VERSION + "".join((folder / n).read_text(encoding="utf-8") for n in names)


def _mat(m: np.ndarray) -> bytes:
    """A matrix (or a stack of them) as GLSL reads it: column-major float32."""
    m = np.asarray(m, np.float32)
    return np.ascontiguousarray(np.swapaxes(m, -1, -2)).tobytes()


def _uniform(prog, name: str, value) -> None:
    """Set a uniform the compiler kept (scalars, tuples, or raw bytes for matrices and arrays)."""
    try:
        u = prog[name]
    except KeyError:
        return
    if isinstance(value, bytes):
        u.write(value)
    else:
        u.value = value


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


class _Draw:
    """One primitive of one object, ready to draw this frame."""

    __slots__ = ("handle", "prim", "model", "skin_tex", "style", "probe", "centroid")

    def __init__(self, handle, prim, model, skin_tex, style, probe, centroid):
        self.handle, self.prim, self.model, self.skin_tex = handle, prim, model, skin_tex
        self.style, self.probe, self.centroid = style, probe, centroid


class Renderer:
    """Renders :class:`FrameScene` s; ``ctx``: an OpenGL 3.3 context to share (default: its own,
    headless). ``samples``: MSAA samples (clamped to what the driver offers)."""

    def __init__(self, ctx=None, samples: int = 4, lut_cache_dir=None):
        import moderngl

        self._own_ctx = ctx is None
        self.ctx = create_context() if ctx is None else ctx
        self.samples = max(0, min(int(samples), int(self.ctx.max_samples)))
        self.prog = self.ctx.program(
            vertex_shader=shader_source("render_mesh.vert"),
            fragment_shader=shader_source("render_brdf.glsl", "render_material.glsl", "render_ibl.glsl",
                                          "render_punctual.glsl", "render_pbr.frag"))
        for name, unit in _UNIT.items():
            _uniform(self.prog, name, unit)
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

    def _prepare(self, scene: FrameScene) -> tuple[list[_Draw], list[tuple[np.ndarray, float]], list]:
        """Per-frame work shared by every view: node and joint matrices, probe choice, bounds."""
        draws, spheres, temps = [], [], []
        for handle, model, *rest in scene.objects:
            style = rest[0] if rest else ObjectStyle()
            asset = handle.asset
            model = np.asarray(model, np.float64).reshape(4, 4)
            anim, t = self._object_time(asset, style, scene.time)
            world = asset.world_matrices(anim, t)
            lo, hi = asset.bounds(anim, t)
            centre_m = 0.5 * (np.asarray(lo) + np.asarray(hi))
            centre = (model @ np.append(centre_m, 1.0))[:3]
            radius = 0.5 * float(np.linalg.norm(np.asarray(hi) - np.asarray(lo))) \
                * float(np.max(np.linalg.norm(model[:3, :3], axis=0)))
            spheres.append((centre, max(radius, 1e-6)))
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
        return draws, spheres, temps

    def _probe_binding(self, scene: FrameScene, position: np.ndarray):
        """(sh9 blended, [(texture, top level, weight)]) of the probes lighting ``position``."""
        if scene.probes is None or not scene.probes.probes:
            return None
        ws = scene.probes.weights(position)
        sh = sum(w * np.asarray(scene.probes.probes[k].sh9, np.float64) for k, w in ws)
        return sh, [(*self._probe_texture(scene.probes.probes[k]), w) for k, w in ws]

    def _frame_uniforms(self, scene: FrameScene) -> None:
        prog = self.prog
        lights = list(scene.lights)[:MAX_LIGHTS]
        where = np.zeros((MAX_LIGHTS, 4), np.float32)
        power = np.zeros((MAX_LIGHTS, 3), np.float32)
        spec = np.zeros(MAX_LIGHTS, np.int32)
        for i, lt in enumerate(lights):
            if isinstance(lt, DirectionalLight):
                d = np.asarray(lt.direction, np.float64)
                where[i] = [*(d / np.linalg.norm(d)), 0.0]
                power[i] = lt.irradiance
            else:
                where[i] = [*np.asarray(lt.position, np.float64), 1.0]
                power[i] = lt.intensity
            spec[i] = int(lt.specular)
        _uniform(prog, "n_lights", len(lights))
        _uniform(prog, "light_where", where.tobytes())
        _uniform(prog, "light_power", power.tobytes())
        _uniform(prog, "light_specular", spec.tobytes())
        _uniform(prog, "cam_pos", tuple(float(v) for v in np.asarray(scene.centre, np.float64).reshape(3)))
        self.lut.use(_UNIT["brdf_lut"])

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

    def _render_view(self, draws, spheres, rotation, centre, tan_x, width, height, slot=0):
        """Draw through eye-to-world ``rotation`` into the resolved target ``slot`` of (width, height);
        (texture, framebuffer), or None when no object reaches the view."""
        view = view_matrix(rotation, centre)
        tan_y = tan_x * height / width
        if not any(sphere_in_view((view @ np.append(c, 1.0))[:3], r, tan_x, tan_y) for c, r in spheres):
            return None
        msaa = self._msaa(width, height)
        near_far = depth_range(spheres, centre, tan_x, tan_y)
        self._draw(draws, view, projection_matrix(tan_x, width / height, *near_far), centre, msaa)
        tex, fbo = self._resolved(width, height, slot)
        self.ctx.copy_framebuffer(fbo, msaa)
        return tex, fbo

    def render_perspective(self, scene: FrameScene, yaw: float, pitch: float, fov: float, width: int,
                           height: int) -> np.ndarray:
        """(H, W, 4) float32 premultiplied linear RGBA of a view at ``yaw``, ``pitch`` (radians, the
        camera frame) with horizontal field of view ``fov``; pixels per engine.geometry.perspective."""
        width, height = int(width), int(height)
        out = np.zeros((height, width, 4), np.float32)
        if not scene.objects:
            return out
        rot = np.asarray(scene.rotation, np.float64).reshape(3, 3) @ view_rotation(yaw, pitch)
        centre = np.asarray(scene.centre, np.float64).reshape(3)
        draws, spheres, temps = self._prepare(scene)
        try:
            self._frame_uniforms(scene)
            got = self._render_view(draws, spheres, rot, centre, math.tan(0.5 * fov), width, height)
            if got is not None:   # rows come back bottom first
                out = np.frombuffer(got[1].read(components=4, dtype="f4"), np.float32).reshape(height, width, 4)
                out = out[::-1].copy()
        finally:
            for t in temps:
                t.release()
        return out

    def render_equirect(self, scene: FrameScene, width: int, height: int) -> np.ndarray:
        """(H, W, 4) float32 premultiplied linear RGBA in the camera's own frame, equirect mapping of
        docs/conventions.md: six 90° cube faces (each with a guard band, so lookups never cross a
        face edge) resampled at every pixel's bearing (engine.geometry.pixel_grid_bearings); faces
        no object reaches are not drawn."""
        width, height = int(width), int(height)
        if not scene.objects:
            return np.zeros((height, width, 4), np.float32)
        rot = np.asarray(scene.rotation, np.float64).reshape(3, 3)
        centre = np.asarray(scene.centre, np.float64).reshape(3)
        face = face_size_for(width)
        size = face + 2 * FACE_GUARD_PX
        draws, spheres, temps = self._prepare(scene)
        try:
            self._frame_uniforms(scene)
            faces = [self._render_view(draws, spheres, rot @ CUBE_FACES[k], centre, size / face, size, size,
                                       slot=k) for k in range(6)]
        finally:
            for t in temps:
                t.release()
        if all(f is None for f in faces):
            return np.zeros((height, width, 4), np.float32)
        return self._resample([None if f is None else f[0] for f in faces], width, height, face / size)

    def _resample(self, faces, width: int, height: int, face_scale: float) -> np.ndarray:
        key = (width, height)
        _, fbo = self._resolved(width, height, slot=6)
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
        return np.frombuffer(fbo.read(components=4, dtype="f4"), np.float32).reshape(height, width, 4).copy()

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
        for o in (self.lut, self.white, self.black_env, self.no_joints, self.clear_face, self.resample_vao,
                  self.resample, self.prog):
            o.release()
        self._handles, self._targets, self._bearings, self._probe_tex = [], {}, {}, {}
        if self._own_ctx:
            self.ctx.release()

    def __enter__(self) -> "Renderer":
        return self

    def __exit__(self, *exc) -> None:
        self.release()
