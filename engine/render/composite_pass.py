"""The composite pass on the GPU (``render_composite.frag``): the footage, the objects' layer and the
ground plane's change put together per output pixel, only over the region they can change, and
read back as 8-bit codes (a quarter of the bytes of a float layer). The plane's change is evaluated
where each pixel's ray meets the plane, so there is no plane pass to draw or resample; the
background of a perspective or stabilised view is the footage resampled bilinearly in the same pass.

The shader is compiled per combination of what a frame needs (projection, objects from cube faces or
a flat view or none, the plane, a resampled background, layers out): a CPU rasteriser such as
llvmpipe executes both sides of every branch, so a path left in costs as much as one taken. The
uniforms are kept here and set on the variant that draws. With ``LAYERS`` the shader writes the
float layers instead (``Renderer.equirect_layers`` and ``perspective_layers``: tests and
diagnostics, composited on the CPU by ``composite_over``).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from panocomp.engine.camera_response import SRGB, CameraResponse

from .gl_program import gl_matrix, set_uniform, shader_source
from .local_scene import MAX_OCCLUDERS, PlanePatch
from .regions import Region, full_region, seen_region
from .views import CUBE_FACES

SHADERS = ("render_brdf.glsl", "render_ibl.glsl", "render_lights.glsl", "render_shadow.glsl", "render_plane.glsl",
           "render_composite.frag")
OBJECTS_UNIT, VIDEO_UNIT, LUT_UNIT, ENCODE_UNIT = 10, 11, 12, 13   # the renderer's own units end at 9
_EMPTY = (1.0, 1.0, 0.0, 0.0)                    # a window nothing is inside


class CompositePass:
    """The pass's programs (compiled on first use), uniforms, targets and the footage's texture.
    ``units``: sampler name → texture unit of what the renderer binds (the shadow atlas)."""

    def __init__(self, ctx, units: dict[str, int]):
        import moderngl

        self.ctx = ctx
        self._programs: dict[frozenset, tuple] = {}
        self._state: dict[str, object] = {**units, "objects": OBJECTS_UNIT, "video": VIDEO_UNIT,
                                          "decode_lut": LUT_UNIT, "encode_lut": ENCODE_UNIT,
                                          "face_rot": gl_matrix(CUBE_FACES)}
        self.lut = ctx.texture((256, 1), 3, dtype="f4")
        self.lut.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self.encode_lut = None              # a curve other than sRGB: encoded value at light u⁴
        self.set_response(SRGB)
        self._video = None
        self._targets: dict[tuple, tuple] = {}
        self._patch = False
        self._occluders = 0                 # this frame's occluders (0: no probe lights the plane)
        self.plane_on = False
        # this frame's key lights (object_pass.light_defines): with their shadow maps, and without
        self.lights = (frozenset({"N_LIGHTS 0"}), frozenset({"N_LIGHTS 0"}))
        self.objects = None                 # "FACES" | "FLAT" | None
        self.projection = "equirect"

    def set_response(self, response: CameraResponse) -> None:
        """The footage's camera response: its decode table, and (other than sRGB, which the shader
        computes) the table that encodes the composite's light back into codes."""
        import moderngl

        self.lut.write(np.ascontiguousarray(response.table, np.float32).tobytes())
        if self.encode_lut is not None:
            self.encode_lut.release()
            self.encode_lut = None
        if not response.is_srgb:
            table = response.encode_lut()
            self.encode_lut = self.ctx.texture((len(table), 1), 3, np.ascontiguousarray(table).tobytes(), dtype="f4")
            self.encode_lut.filter = (moderngl.LINEAR, moderngl.LINEAR)
            self.encode_lut.repeat_x = self.encode_lut.repeat_y = False

    def set(self, name: str, value) -> None:
        """A uniform of every variant (set when one draws)."""
        self._state[name] = value

    def _program(self, defines: frozenset):
        if defines not in self._programs:
            prog = self.ctx.program(vertex_shader=shader_source("synth_fullscreen.vert"),
                                    fragment_shader=shader_source(*SHADERS, defines=tuple(sorted(defines))))
            self._programs[defines] = (prog, self.ctx.vertex_array(prog, []))
        return self._programs[defines]

    def set_patch(self, patch: PlanePatch | None, sh9: np.ndarray | None) -> None:
        """This frame's plane rectangle, occluders and the SH9 irradiance lighting it (None: no plane)."""
        self._patch = patch is not None
        self._occluders = 0 if patch is None or sh9 is None else len(patch.occluders)
        self.enable_plane(self._patch)
        if patch is None:
            return
        self.set("plane_rect", tuple(float(v) for v in patch.rect))
        self.set("floor_y", float(patch.y))
        occ = np.zeros((MAX_OCCLUDERS, 4), np.float32)
        occ[:len(patch.occluders)] = patch.occluders
        self.set("occluders", occ.tobytes())
        if sh9 is not None:
            self.set("sh9", np.asarray(sh9, np.float32).tobytes())

    def enable_plane(self, on: bool) -> None:
        """Evaluate the plane's change (when a patch is set) or not (it lies outside the view)."""
        self.plane_on = bool(on) and self._patch

    def set_view(self, projection: str, width: int, height: int, out_to_world: np.ndarray, eye: np.ndarray,
                 view_rot: np.ndarray | None = None, tan_half: float = 1.0) -> None:
        """The output image: its projection and size, its frame (output → world) and the eye."""
        self.projection = projection
        self._view = (int(width), int(height), np.eye(3) if view_rot is None else np.asarray(view_rot, np.float64),
                      float(tan_half))
        self.set("out_size", (int(width), int(height)))
        self.set("out_to_world", gl_matrix(out_to_world))
        self.set("eye", tuple(float(v) for v in np.asarray(eye, np.float64).reshape(3)))
        self.set("view_rot", gl_matrix(np.eye(3) if view_rot is None else view_rot))
        self.set("view_tan", float(tan_half))

    def set_objects(self, texture=None, windows=None, face_scale: float = 1.0, face_texels: float = 1.0,
                    flat: bool = False) -> None:
        """The objects' layer: the cube faces' atlas (3 × 2 tiles of ``face_texels``², windows per
        face, None where nothing was drawn) or the image of the whole view (``flat``, one window),
        or nothing (``texture`` None). Outside a window the layer is empty."""
        if texture is None:
            self.objects = None
            return
        self.objects = "FLAT" if flat else "FACES"
        windows = [w if w is not None else _EMPTY for w in windows] + [_EMPTY] * (6 - len(windows))
        self.set("face_valid", np.array(windows, np.float32).tobytes())
        self.set("face_scale", float(face_scale))
        self.set("face_texels", float(face_texels))
        self._objects_tex = texture

    def _target(self, width: int, height: int, layers: bool):
        key = (int(width), int(height), layers)
        if key not in self._targets:
            if layers:
                texs = [self.ctx.texture(key[:2], 4, dtype="f4") for _ in range(2)]
            else:
                texs = [self.ctx.texture(key[:2], 4, dtype="u1")]
            self._targets[key] = (self.ctx.framebuffer(color_attachments=texs), *texs)
        return self._targets[key][0]

    def _upload(self, frame: np.ndarray, first_row: int, rows: int) -> None:
        """Rows first_row … first_row + rows of the footage into its texture (texel row j = row first_row + j)."""
        self._video_texture(frame)
        data = np.ascontiguousarray(frame[first_row:first_row + rows, :, :3], np.uint8)
        self._video.write(data, viewport=(0, 0, frame.shape[1], rows), alignment=1)

    def _video_texture(self, frame: np.ndarray):
        import moderngl

        h, w = frame.shape[:2]
        if self._video is None or self._video.size != (w, h):
            if self._video is not None:
                self._video.release()
            self._video = self.ctx.texture((w, h), 3, dtype="f1", alignment=1)
            self._video.filter = (moderngl.NEAREST, moderngl.NEAREST)
        return self._video

    def _upload_seen(self, frame: np.ndarray, to_camera: np.ndarray) -> None:
        """The footage into its texture at its own rows and columns (texel = pixel), in a
        perspective view only the part it resamples (what the view's frustum reaches, with the
        bilinear lookup's margin): the rest of a 360° frame is never read, and its upload was a
        tenth of a viewport frame on a CPU rasteriser."""
        h, w = frame.shape[:2]
        tex = self._video_texture(frame)
        region = full_region(w, h) if self.projection != "perspective" else seen_region(*self._view, to_camera, w, h)
        for part in region.parts():
            data = np.ascontiguousarray(frame[part.top:part.bottom, part.first:part.first + part.count, :3], np.uint8)
            tex.write(data, viewport=(part.first, part.top, part.count, part.rows), alignment=1)

    def _defines(self, layers: bool, resample: bool, objects: str | None, plane: bool,
                 shadows: bool = True) -> frozenset:
        d = {"LAYERS"} if layers else ({"RESAMPLE"} if resample else set())
        if self.encode_lut is not None and not layers:
            d.add("ENCODE_LUT")
        if self.projection == "perspective":
            d.add("PERSPECTIVE")
        if objects is not None:
            d.add(objects)
        if plane:
            d |= {"PLANE"} | self.lights[0 if shadows else 1]
            if self._occluders:
                d |= {"PLANE_SKY", f"N_OCCLUDERS {self._occluders}"}
        return frozenset(d)

    def _run(self, region: Region, layers: bool, resample: bool, objects: str | None, plane: bool,
             at: tuple[int, int] = (0, 0)):
        """The pass over ``region`` into the target's viewport at ``at`` (its bottom-left corner);
        without the shadow lookups where the region says no shadow falls."""
        prog, vao = self._program(self._defines(layers, resample, objects, plane, region.shadows))
        if objects is not None:
            self._objects_tex.use(OBJECTS_UNIT)
        for name, value in self._state.items():
            set_uniform(prog, name, value)
        set_uniform(prog, "region_origin", (region.first, region.top))
        set_uniform(prog, "region_rows", region.rows)
        set_uniform(prog, "frag_origin", tuple(at))
        fbo = self._target(region.width, region.height, layers)
        fbo.use()
        fbo.viewport = (at[0], at[1], region.count, region.rows)
        self.ctx.disable(self.ctx.BLEND | self.ctx.DEPTH_TEST | self.ctx.CULL_FACE)
        vao.render(vertices=3)
        return fbo

    def _passes(self, region: Region, layers: bool, resample: bool, focus: list[Region] | None):
        """The region in one pass; or, ``focus`` given (regions of the whole image ``region``, where
        the objects and the plane can show): the background alone everywhere, then everything
        without the shadow lookups over the focus regions no shadow falls in, then everything over
        those a shadow can fall in (each costs several times the one before). A kind of focus that
        covers most of the image is drawn over all of it instead."""
        lit, shadowed = ([p for f in focus or () if f.shadows == s for p in f.parts()] for s in (False, True))
        if focus is None or sum(p.pixels for p in shadowed) >= 0.8 * region.pixels:
            return self._run(region, layers, resample, self.objects, self.plane_on)
        if sum(p.pixels for p in lit) >= 0.8 * region.pixels:
            fbo, lit = self._run(replace(region, shadows=False), layers, resample, self.objects, self.plane_on), []
        else:
            fbo = self._run(region, layers, resample, None, False)
        for part in lit + shadowed:
            fbo = self._run(part, layers, resample, self.objects, self.plane_on, (part.first, region.height - part.bottom))
        return fbo

    def composite(self, frame: np.ndarray, region: Region, to_camera: np.ndarray | None,
                  focus: list[Region] | None = None) -> np.ndarray:
        """(rows, count, 3) uint8 codes of the region; ``to_camera`` None: the output is the footage's
        own equirect grid (each pixel's background is the footage's pixel), else the rotation from
        output bearings to the footage camera's (the background resampled). ``focus``: in a whole
        image, the regions where the objects and the plane's change can show (None: anywhere)."""
        if to_camera is None:
            self._upload(frame, region.top, region.rows)
            self.set("video_row0", region.top)
        else:
            self._upload_seen(frame, to_camera)
            self.set("out_to_camera", gl_matrix(to_camera))
        self._video.use(VIDEO_UNIT)
        self.lut.use(LUT_UNIT)
        if self.encode_lut is not None:
            self.encode_lut.use(ENCODE_UNIT)
        fbo = self._passes(region, False, to_camera is not None, focus)
        data = fbo.read(viewport=(0, 0, region.count, region.rows), components=3, dtype="u1", alignment=1)
        # rows come back bottom first
        return np.frombuffer(data, np.uint8).reshape(region.rows, region.count, 3)[::-1]

    def layer_images(self, region: Region, focus: list[Region] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(objects (rows, count, 4), change (rows, count, 3)) float32 of the region, rows top first."""
        fbo = self._passes(region, True, False, focus)
        out = []
        for k in range(2):
            data = fbo.read(viewport=(0, 0, region.count, region.rows), components=4, dtype="f4", attachment=k)
            out.append(np.frombuffer(data, np.float32).reshape(region.rows, region.count, 4)[::-1])
        return out[0].copy(), out[1][..., :3].copy()

    def release(self) -> None:
        for fbo, *texs in self._targets.values():
            fbo.release()
            for t in texs:
                t.release()
        self._targets = {}
        if self._video is not None:
            self._video.release()
            self._video = None
        for prog, vao in self._programs.values():
            vao.release()
            prog.release()
        self._programs = {}
        self.lut.release()
        if self.encode_lut is not None:
            self.encode_lut.release()


__all__ = ["CompositePass", "OBJECTS_UNIT"]
