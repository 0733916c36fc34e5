"""GL ray caster for synthetic scenes: one full-screen fragment pass per equirect frame.

The fragment shader (``resources/shaders/synth_render.frag`` + ``synth_common.glsl``) casts
``samples × samples`` stratified rays per pixel through the conventions' pixel mapping, intersects
the room and the oriented boxes analytically and returns linear HDR radiance (RGB) plus the
nearest hit distance (A). Frames are read back as float32 numpy arrays. Surfaces are Lambertian:
direct light with hard shadows plus the room's indirect light (``indirect``), solved once.
"""
from __future__ import annotations

import math
from importlib import resources as _res

import numpy as np

from panocomp.engine.errors import UsageError
from panocomp.engine.gl_context import create_context

from .indirect import solve_indirect
from .scene import MAX_BOXES, N_ROOM_SURFACES, Scene

AMBIENT_UNIT = 2             # the indirect-irradiance map (the albedo pass uses units 0 and 1)

_GLSL_VERSION = "#version 330 core\n"


def _shader_source(name: str) -> str:
    return (_res.files("panocomp.resources") / "shaders" / name).read_text(encoding="utf-8")


def _set(prog, name: str, value) -> None:
    """Set a uniform if the compiler kept it; arrays are padded to their declared length."""
    try:
        u = prog[name]
    except KeyError:
        return
    if isinstance(value, np.ndarray):
        n = u.array_length
        buf = np.zeros((n, value.shape[1] if value.ndim == 2 else 1), np.float32)
        rows = value.reshape(len(value), -1)[:n]
        buf[: len(rows)] = rows
        u.write(buf.tobytes())
    else:
        u.value = value


def _tuple(v) -> tuple:
    return tuple(float(x) for x in np.asarray(v, np.float64).reshape(-1))


def sun_prefilter(light: dict, ray_spacing: float) -> tuple[float, np.ndarray, int]:
    """Rendered sun (radius, peak radiance, smooth?) for rays ``ray_spacing`` rad apart.

    A sun smaller than two ray spacings would be missed or hit at random, so it is widened to a
    smooth kernel (1 − sin²θ/r²)² of radius 2·spacing whose integral equals the true sun
    irradiance; otherwise the true uniform disc is drawn. Either way ∫L dω = E_sun.
    """
    r_true = float(light["sun_angular_radius_rad"])
    e_sun = np.asarray(light["sun_irradiance"], np.float64)
    r = max(r_true, 2.0 * ray_spacing)
    smooth = r > r_true
    theta = np.linspace(0.0, math.asin(min(r, 1.0)), 4001)
    s = np.sin(theta)
    prof = (1.0 - s**2 / r**2) ** 2 if smooth else np.ones_like(s)
    omega = float(np.trapezoid(prof * 2.0 * np.pi * s, theta))
    return math.sin(r) if not smooth else r, e_sun / omega, int(smooth)


class SynthRenderer:
    """Renders one :class:`Scene` at a fixed size; reuse it for every frame of a video."""

    def __init__(self, scene: Scene, width: int, samples: int = 2, ctx=None, ambient: np.ndarray | None = None,
                 hide_emitters: bool = False):
        width = int(width)
        if width < 8 or width % 2:
            raise UsageError(f"width must be even and ≥ 8, got {width}")
        if not 1 <= int(samples) <= 8:
            raise UsageError(f"samples must be 1..8, got {samples}")
        if len(scene.boxes) > MAX_BOXES:
            raise UsageError(f"at most {MAX_BOXES} boxes")
        self.scene = scene
        self.width = width
        self.height = width // 2
        self.samples = int(samples)
        self._own_ctx = ctx is None
        self.ctx = create_context() if ctx is None else ctx
        self.prog = self.vao = None
        self._albedo_prog = None
        self._albedo_vao = None
        self.tex = self.ctx.texture((self.width, self.height), 4, dtype="f4")
        self.fbo = self.ctx.framebuffer(color_attachments=[self.tex])
        self.hide_emitters = bool(hide_emitters)
        self.ambient_tex = None
        self._build_program()
        self.set_ambient(solve_indirect(scene, self.ctx) if ambient is None else ambient)

    def _defines(self) -> str:
        return (f"#define LIGHT_TYPE {0 if self.scene.light['type'] == 'sun' else 1}\n"
                f"#define N_BOXES {len(self.scene.boxes)}\n"
                f"#define N_MARKERS {len(self.scene.markers)}\n")

    def _build_program(self) -> None:
        """Compile for the scene's light, box count and marker count (compile-time constants)."""
        for obj in (self.vao, self.prog):
            if obj is not None:
                obj.release()
        vert = _GLSL_VERSION + _shader_source("synth_fullscreen.vert")
        frag = (_GLSL_VERSION + self._defines() + _shader_source("synth_common.glsl")
                + _shader_source("synth_render.frag"))
        self.prog = self.ctx.program(vertex_shader=vert, fragment_shader=frag)
        self.vao = self.ctx.vertex_array(self.prog, [])
        self._upload_scene(self.prog)
        self._set_view_uniforms()

    # -- uniforms ---------------------------------------------------------------------------
    def _upload_scene(self, prog) -> None:
        sc = self.scene
        _set(prog, "room_lo", _tuple(sc.room_min))
        _set(prog, "room_hi", _tuple(sc.room_max))
        cc = np.zeros((MAX_BOXES, 4))
        hs = np.zeros((MAX_BOXES, 4))
        for i, b in enumerate(sc.boxes):
            cc[i] = [*b.centre, math.cos(b.yaw)]
            hs[i] = [*(b.size / 2), math.sin(b.yaw)]
        _set(prog, "box_cc", cc)
        _set(prog, "box_hs", hs)
        ns = N_ROOM_SURFACES + MAX_BOXES
        base = np.zeros((ns, 4))
        acc = np.zeros((ns, 4))
        pat = np.zeros((ns, 4))
        for i, m in enumerate(sc.materials):
            base[i] = [*m.base, m.fbm_scale]
            acc[i] = [*m.accent, m.spot_cell]
            pat[i] = [m.poster_cell, m.poster_prob, m.streak, m.seed]
        _set(prog, "surf_base", base)
        _set(prog, "surf_accent", acc)
        _set(prog, "surf_pat", pat)

    def _set_view_uniforms(self) -> None:
        prog, sc, lt = self.prog, self.scene, self.scene.light
        spacing = math.pi / (self.height * self.samples)
        _set(prog, "img_size", (float(self.width), float(self.height)))
        _set(prog, "spp", self.samples)
        _set(prog, "pix_angle", spacing)
        w = sc.window
        wax = 0 if w["axis"] == "x" else 2
        _set(prog, "win_axis", wax)
        _set(prog, "win_amask", _tuple(np.eye(3)[wax]))
        _set(prog, "win_hmask", _tuple(np.eye(3)[2 - wax]))
        _set(prog, "win_side", float(w["side"]))
        _set(prog, "win_plane", float(w["plane"]))
        _set(prog, "win_rect", (*map(float, w["h_range"]), *map(float, w["y_range"])))
        _set(prog, "sky_zenith", _tuple(lt["sky_zenith"]))
        _set(prog, "sky_horizon", _tuple(lt["sky_horizon"]))
        _set(prog, "sky_ground", _tuple(lt["ground"]))
        _set(prog, "amb_map", AMBIENT_UNIT)
        _set(prog, "hide_emitters", int(self.hide_emitters))
        if lt["type"] == "sun":
            r, peak, smooth = sun_prefilter(lt, spacing)
            _set(prog, "sun_dir", _tuple(lt["sun_direction"]))
            _set(prog, "sun_irr", _tuple(lt["sun_irradiance"]))
            _set(prog, "sun_r", float(r))
            _set(prog, "sun_peak", _tuple(peak))
            _set(prog, "sun_smooth", smooth)
        else:
            _set(prog, "lamp_pos", _tuple(lt["lamp_position"]))
            _set(prog, "lamp_r", float(lt["lamp_radius"]))
            _set(prog, "lamp_I", _tuple(lt["lamp_intensity"]))
            _set(prog, "lamp_L", _tuple(lt["lamp_radiance"]))
        if sc.markers:
            _set(prog, "markers", np.array([[*m.position, m.radius] for m in sc.markers]))
            _set(prog, "marker_L", np.array([m.radiance for m in sc.markers]))

    def set_ambient(self, irradiance: np.ndarray) -> None:
        """The indirect irradiance by surface normal (``indirect.solve_indirect``: the default)."""
        self.ambient = np.asarray(irradiance, np.float32)
        h, w = self.ambient.shape[:2]
        if self.ambient_tex is None or self.ambient_tex.size != (w, h):
            if self.ambient_tex is not None:
                self.ambient_tex.release()
            self.ambient_tex = self.ctx.texture((w, h), 3, dtype="f4")
            self.ambient_tex.filter = (self.ctx.LINEAR, self.ctx.LINEAR)
            self.ambient_tex.repeat_y = False
        self.ambient_tex.write(np.ascontiguousarray(self.ambient).tobytes())

    def set_markers(self, markers) -> None:
        """Replace the test markers (see :meth:`Scene.with_markers`); recompiles the shader."""
        self.scene = self.scene.with_markers(markers)
        self._build_program()

    # -- rendering --------------------------------------------------------------------------
    def render(self, R_wc: np.ndarray, c: np.ndarray) -> np.ndarray:
        """(H, W, 4) float32: linear RGB radiance and the nearest hit distance (m; to the window
        opening for sky rays); read-only (it wraps the bytes read back), copy it to modify it."""
        R = np.asarray(R_wc, np.float64).reshape(3, 3)
        c = np.asarray(c, np.float64).reshape(3)
        if not (np.all(np.isfinite(R)) and np.all(np.isfinite(c))):
            raise ValueError("pose contains NaN or inf")
        if "R_wc" in self.prog:
            self.prog["R_wc"].write(np.ascontiguousarray(R.T, np.float32).tobytes())  # column-major
        _set(self.prog, "cam_c", _tuple(c))
        ol = np.zeros((MAX_BOXES, 3))
        for i, b in enumerate(self.scene.boxes):
            ol[i] = b.to_local(c)
        _set(self.prog, "box_ol", ol)
        self.ambient_tex.use(AMBIENT_UNIT)
        self.fbo.use()
        self.vao.render(vertices=3)
        raw = self.fbo.read(components=4, dtype="f4")
        return np.frombuffer(raw, np.float32).reshape(self.height, self.width, 4)

    def albedo(self, points: np.ndarray, surface_ids: np.ndarray, axes: np.ndarray,
               footprint: float = 0.004) -> np.ndarray:
        """Linear albedo (N, 3) at surface points, evaluated by the renderer's own function."""
        pts = np.asarray(points, np.float64).reshape(-1, 3)
        n = len(pts)
        if n == 0:
            return np.zeros((0, 3), np.float32)
        if self._albedo_prog is None:
            vert = _GLSL_VERSION + _shader_source("synth_fullscreen.vert")
            frag = (_GLSL_VERSION + self._defines() + _shader_source("synth_common.glsl")
                    + _shader_source("synth_albedo.frag"))
            self._albedo_prog = self.ctx.program(vertex_shader=vert, fragment_shader=frag)
            self._albedo_vao = self.ctx.vertex_array(self._albedo_prog, [])
            self._upload_scene(self._albedo_prog)
        tw = min(n, 1024)
        th = -(-n // tw)
        a = np.zeros((th * tw, 4), np.float32)
        a[:n, :3] = pts
        a[:n, 3] = surface_ids
        b = np.zeros((th * tw, 4), np.float32)
        b[:n, 0] = axes
        b[:n, 1] = footprint
        t_pts = self.ctx.texture((tw, th), 4, a.tobytes(), dtype="f4")
        t_aux = self.ctx.texture((tw, th), 4, b.tobytes(), dtype="f4")
        for t in (t_pts, t_aux):
            t.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
        out = self.ctx.texture((tw, th), 4, dtype="f4")
        fbo = self.ctx.framebuffer(color_attachments=[out])
        try:
            t_pts.use(0)
            t_aux.use(1)
            _set(self._albedo_prog, "pts", 0)
            _set(self._albedo_prog, "aux", 1)
            fbo.use()
            self._albedo_vao.render(vertices=3)
            res = np.frombuffer(fbo.read(components=4, dtype="f4"), np.float32).reshape(-1, 4)
        finally:
            for obj in (fbo, out, t_pts, t_aux):
                obj.release()
        return res[:n, :3].copy()

    def release(self) -> None:
        for obj in (self.fbo, self.tex, self.ambient_tex, self.vao, self.prog, self._albedo_vao, self._albedo_prog):
            if obj is not None:
                obj.release()
        if self._own_ctx:
            self.ctx.release()
        self._albedo_prog = self._albedo_vao = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()


def render_frame_hdr(scene: Scene, R_wc, c, width: int, samples: int = 2, ctx=None,
                     with_depth: bool = False) -> np.ndarray:
    """One HDR equirect frame (H, W, 3) float32 (or (H, W, 4) with the hit distance)."""
    with SynthRenderer(scene, width, samples, ctx=ctx) as r:
        img = r.render(R_wc, c)
    return img.copy() if with_depth else img[..., :3].copy()

