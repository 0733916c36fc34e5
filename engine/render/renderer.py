"""The compositing renderer: glTF objects lit by the shot's probes and key lights, drawn around the
camera centre into cube faces (for an equirect image) or a perspective view, then composited over
the footage on the GPU (``composite_pass``): ``composite_equirect`` / ``composite_perspective``
return the frame's 8-bit codes; ``equirect_layers`` / ``perspective_layers`` the float layers
(objects: linear premultiplied RGBA, alpha = coverage; the plane's change) for
``camera_response.composite_over``.

One OpenGL 3.3 context (headless EGL by default) serves every frame; assets are uploaded once
(``load_asset``). A frame renders only what it needs: no GL work without an object, only the cube
faces an object's bounds reach and in them only the rectangle its box projects to, and in an
equirect frame only the region (``regions``) the objects and their plane change reach is
composited and read back; the rest is the footage copied through.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from panocomp.engine.geometry import view_rotation
from panocomp.engine.gl_context import create_context

from .brdf_lut import load_split_sum_lut
from .composite_pass import CompositePass
from .frame_scene import DirectionalLight, FrameScene, ObjectStyle, Probe
from .gl_program import gl_matrix as _mat
from .gpu_asset import AssetHandle, primitive_draws, upload_asset
from .local_scene import Caster, PlanePatch, plane_patch, rect_corners
from .object_pass import UNITS, Draw, ObjectPass, light_defines
from .regions import Region, box_scissor, equirect_regions, full_region, merge_rects, union_rect
from .shadows import ShadowAtlas
from .targets import RenderTargets
from .views import (CUBE_FACES, FACE_GUARD_PX, depth_range, face_size_for, polygon_window, projection_matrix,
                    sphere_in_view, view_matrix)

MAX_LIGHTS = 4
MAX_PATCH_EDGES = 12          # render_lights.glsl: a sunlit patch's outline vertices
SHADOW_TILE = 1024
SOFTWARE_RASTERISERS = ("llvmpipe", "softpipe", "swrast", "lavapipe")


@dataclass
class PassCounters:
    """What the renderer drew and what it skipped, since it was made (the skip rules, observable).
    A view is a cube face of an equirect frame or a perspective frame."""

    shadow_maps_drawn: int = 0
    shadow_maps_reused: int = 0
    object_views: int = 0          # views the objects were drawn into
    plane_views: int = 0           # frames whose plane change was evaluated (the plane reaches the output)
    views_skipped: int = 0         # views no object reaches: nothing drawn there
    pixels_composited: int = 0     # output pixels the composite pass covered (the rest copied through)


@dataclass
class FrameLayers:
    """A view's layers for ``camera_response.composite_over``: the objects (H, W, 4) premultiplied
    linear RGBA, and the relative change (H, W, 3) they make to the ground plane's light (its
    shadows and occlusion; None: the plane was not evaluated), 0 where they change nothing."""

    objects: np.ndarray
    plane_change: np.ndarray | None = None


@dataclass
class _Prepared:
    """A frame's per-view-independent work: what to draw, bounding spheres and boxes (8 world
    corners) of the objects, casters, GL temporaries."""

    draws: list[Draw]
    spheres: list[tuple[np.ndarray, float]]
    boxes: list[np.ndarray]
    casters: list[Caster]
    casters_key: tuple
    temps: list


def patch_uniforms(lights) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The sunlit patches of the frame's suns (``DirectionalLight.sunlit_outline``) as the shaders
    take them: per light MAX_PATCH_EDGES half-planes (a, b, c), a·x + b·z + c ≥ 0 inside with
    (a, b) unit, their count (0: no patch), the patch's floor height and edge width."""
    edges = np.zeros((MAX_LIGHTS, MAX_PATCH_EDGES, 3), np.float32)
    counts = np.zeros(MAX_LIGHTS, np.int32)
    floor_y, soft = np.zeros(MAX_LIGHTS, np.float32), np.zeros(MAX_LIGHTS, np.float32)
    for i, lt in enumerate(lights[:MAX_LIGHTS]):
        outline = getattr(lt, "sunlit_outline", None)
        if outline is None:
            continue
        pts = np.asarray(outline, np.float64).reshape(-1, 2)
        if len(pts) < 3 or len(pts) > MAX_PATCH_EDGES:
            raise ValueError(f"a sunlit outline needs 3 to {MAX_PATCH_EDGES} vertices, got {len(pts)}")
        side = np.roll(pts, -1, axis=0) - pts
        normal = np.c_[-side[:, 1], side[:, 0]] / np.maximum(np.linalg.norm(side, axis=1), 1e-12)[:, None]
        c = -np.sum(normal * pts, axis=1)
        if np.sum(normal @ pts.mean(axis=0) + c < 0) > len(pts) // 2:   # clockwise: flip inwards
            normal, c = -normal, -c
        edges[i, :len(pts)] = np.c_[normal, c]
        counts[i], floor_y[i], soft[i] = len(pts), float(lt.sunlit_floor_y), float(lt.sunlit_soft)
    return edges.reshape(-1, 3), counts, floor_y, soft


class Renderer:
    """Renders :class:`FrameScene` s; ``ctx``: an OpenGL 3.3 context to share (default: its own,
    headless). ``samples``: MSAA samples (clamped to what the driver offers; a call may ask for
    others, 0 for interaction); ``shadow_size``: texels of a light's shadow map; ``anisotropy``:
    the material textures' anisotropic filtering (None: 8 on a GPU, 1 on a CPU rasteriser such as
    llvmpipe, where 8× costs three times the whole object pass). ``counters``: the passes drawn and
    skipped; ``skips`` False draws every view whole and composites every pixel (what the skips
    save, measured by bench/render.py)."""

    def __init__(self, ctx=None, samples: int = 4, lut_cache_dir=None, shadow_size: int = SHADOW_TILE,
                 anisotropy: float | None = None):
        self._own_ctx = ctx is None
        self.ctx = create_context() if ctx is None else ctx
        self.samples = max(0, min(int(samples), int(self.ctx.max_samples)))
        software = any(n in str(self.ctx.info.get("GL_RENDERER", "")).lower() for n in SOFTWARE_RASTERISERS)
        self.anisotropy = float(anisotropy) if anisotropy is not None else (1.0 if software else 8.0)
        self.skips = True
        self._focus: list[Region] = []   # where a perspective view's objects and plane can show
        self.object_pass = ObjectPass(self.ctx, self.anisotropy)
        self.compose = CompositePass(self.ctx, {"shadow_atlas": UNITS["shadow_atlas"]})
        self.shadow_size = int(shadow_size)
        self._atlas: ShadowAtlas | None = None
        self.no_shadow = self.ctx.depth_texture((1, 1))
        self.no_shadow.compare_func = "<="
        self.counters = PassCounters()
        lut = load_split_sum_lut(lut_cache_dir)
        self.lut = self.ctx.texture(lut.shape[1::-1], 2, np.ascontiguousarray(lut).tobytes(), dtype="f4")
        self.lut.repeat_x = self.lut.repeat_y = False
        self.targets = RenderTargets(self.ctx)
        self._probe_tex: dict[int, tuple[Probe, object, float]] = {}
        self._handles: list[AssetHandle] = []

    def set_camera_response(self, response) -> None:
        """The footage's camera response (engine.camera_response): how the composite decodes the
        footage and encodes the objects' light (sRGB until set)."""
        self.compose.set_response(response)

    def _samples(self, samples: int | None) -> int:
        if samples is None:
            return self.samples
        return max(0, min(int(samples), int(self.ctx.max_samples)))

    # -- assets and probes -------------------------------------------------------------------
    def load_asset(self, asset) -> AssetHandle:
        """Upload an ``engine.gltf`` asset once; the handle goes into :class:`FrameScene` objects."""
        handle = upload_asset(self.ctx, self.object_pass.base_program, asset)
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
        draws, spheres, boxes, casters, key, temps = [], [], [], [], [], []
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
            corners = np.stack(np.meshgrid(*zip(lo, hi), indexing="ij"), axis=-1).reshape(-1, 3)
            corners = corners @ model[:3, :3].T + model[:3, 3]
            boxes.append(corners)
            if style.cast_shadows:
                casters.append(Caster(centre, max(radius, 1e-6), corners.min(axis=0), corners.max(axis=0)))
                key.append((id(handle), model.tobytes(), anim, t))
            probe = self._probe_binding(scene, centre)
            for prim, m, skin_tex in primitive_draws(self.ctx, asset, handle, world, model, temps):
                draws.append(Draw(handle, prim, m, skin_tex, style, probe, (m @ np.append(prim.centroid, 1.0))[:3]))
        return _Prepared(draws, spheres, boxes, casters, tuple(key), temps)

    def _probe_binding(self, scene: FrameScene, position: np.ndarray):
        """(sh9 blended, [(texture, top level, weight)]) of the probes lighting ``position``."""
        if scene.probes is None or not scene.probes.probes:
            return None
        ws = scene.probes.weights(position)
        sh = sum(w * np.asarray(scene.probes.probes[k].sh9, np.float64) for k, w in ws)
        return sh, [(*self._probe_texture(scene.probes.probes[k]), w) for k, w in ws]

    def _begin_frame(self, scene: FrameScene, prep: _Prepared, plane: bool) -> PlanePatch | None:
        """The shadow maps (drawn or kept) and the lights of the frame on every program; the local
        scene's patch when the objects change the plane (``plane``: wanted at all), set on the
        composite pass."""
        lights = list(scene.lights)[:MAX_LIGHTS]
        frusta = [None] * len(lights)
        if lights and prep.casters:
            if self._atlas is None:
                self._atlas = ShadowAtlas(self.ctx, self.shadow_size)
            frusta = self._atlas.update(lights, [(c.centre, c.radius) for c in prep.casters], prep.casters_key,
                                        lambda vp: self.object_pass.draw_depth(prep.draws, vp), self.counters)
        where = np.zeros((MAX_LIGHTS, 4), np.float32)
        power = np.zeros((MAX_LIGHTS, 3), np.float32)
        kinds = []                                          # (a lamp, with its highlight, its shadow map)
        mats = np.tile(np.eye(4, dtype=np.float32), (MAX_LIGHTS * 6, 1, 1))     # six per light: a cube's faces
        tiles = np.zeros((MAX_LIGHTS * 6, 4), np.float32)
        spans, texels = np.ones(MAX_LIGHTS, np.float32), np.full(MAX_LIGHTS, 1.0 / self.shadow_size, np.float32)
        for i, (lt, fr) in enumerate(zip(lights, frusta)):
            if isinstance(lt, DirectionalLight):
                d = np.asarray(lt.direction, np.float64)
                where[i] = [*(d / np.linalg.norm(d)), 0.0]
                power[i] = lt.irradiance
            else:
                where[i] = [*np.asarray(lt.position, np.float64), 1.0]
                power[i] = lt.intensity
            kinds.append((not isinstance(lt, DirectionalLight), bool(lt.specular),
                          0 if fr is None else 2 if fr.cube else 1))
            if fr is not None:
                spans[i], texels[i] = fr.span, fr.texel
                for f, (frustum, tile) in enumerate(zip(fr.frusta, fr.tiles)):
                    mats[6 * i + f], tiles[6 * i + f] = frustum.matrix, tile
        edges, counts, floor_y, soft = patch_uniforms(lights)
        for name, value in (("patch_edges", edges.tobytes()), ("patch_edge_count", counts.tobytes()),
                            ("patch_floor_y", floor_y.tobytes()), ("patch_soft", soft.tobytes())):
            self.object_pass.pbr.set(name, value)
            self.compose.set(name, value)
        for name, value in (("light_where", where.tobytes()),
                            ("light_power", power.tobytes()),
                            ("shadow_matrix", _mat(mats)), ("shadow_tile", tiles.tobytes()),
                            ("shadow_span", spans.tobytes()), ("shadow_texel", texels.tobytes())):
            self.object_pass.pbr.set(name, value)
            self.compose.set(name, value)
        defines = light_defines(kinds, bool(counts.any()))
        self.object_pass.set_lights(defines)
        self.compose.lights = (defines, light_defines([(lamp, s, 0) for lamp, s, _ in kinds], bool(counts.any())))
        self.object_pass.pbr.set("cam_pos", tuple(float(v) for v in np.asarray(scene.centre, np.float64).reshape(3)))
        self.lut.use(UNITS["brdf_lut"])
        (self._atlas.texture if self._atlas is not None else self.no_shadow).use(UNITS["shadow_atlas"])
        patch = None
        if plane and scene.ground_y is not None and float(np.asarray(scene.centre).reshape(3)[1]) > scene.ground_y:
            patch = plane_patch(scene.ground_y, prep.casters, [lt for lt, fr in zip(lights, frusta) if fr is not None])
        probe = None
        if patch is not None:
            x0, z0, x1, z1 = patch.rect
            probe = self._probe_binding(scene, np.array([0.5 * (x0 + x1), patch.y, 0.5 * (z0 + z1)]))
        self.compose.set_patch(patch, None if probe is None else probe[0])
        return patch

    # -- views -------------------------------------------------------------------------------
    def _render_view(self, prep: _Prepared, rotation, centre, tan_x, width, height, target, origin=(0, 0)):
        """Draw the objects through eye-to-world ``rotation`` into the (width, height) viewport at
        ``origin`` of ``target``, only inside the rectangle their boxes project to; the texel window
        (x0, y0, x1, y1) in the viewport a bilinear lookup stays inside, or None when no object
        reaches the view."""
        view = view_matrix(rotation, centre)
        tan_y = tan_x * height / width
        rects = []
        for (c, r), box in zip(prep.spheres, prep.boxes):
            if not self.skips:
                rects.append((0, 0, width, height))
            elif sphere_in_view((view @ np.append(c, 1.0))[:3], r, tan_x, tan_y):
                rects.append(box_scissor((box - centre) @ rotation, tan_x, tan_y, width, height))
        rect = union_rect(rects)
        if rect is None:
            return None
        x, y, w, h = rect
        target.viewport = (origin[0], origin[1], width, height)
        target.scissor = (origin[0] + x, origin[1] + y, w, h)     # the clear, the draw and the resolve stay inside
        near_far = depth_range(prep.spheres, centre, tan_x, tan_y)
        self.object_pass.draw(prep.draws, projection_matrix(tan_x, width / height, *near_far) @ view, centre, target)
        return x + 0.5, y + 0.5, x + w - 0.5, y + h - 0.5

    def _resolve(self, target, slot: str, samples: int, windows) -> object:
        """The texture of ``slot`` holding what was drawn into ``target`` (resolved when multisampled)."""
        tex, fbo = self.targets.resolved(*target.size, slot)
        if samples:
            for win in windows:
                if win is not None:
                    x0, y0, x1, y1 = win
                    target.scissor = (int(x0 - 0.5), int(y0 - 0.5), int(x1 - x0) + 1, int(y1 - y0) + 1)
                    target.use()
                    self.ctx.copy_framebuffer(fbo, target)
        target.scissor = None
        return tex

    def _faces(self, scene: FrameScene, prep: _Prepared, width: int, samples: int) -> None:
        """The six cube faces of an equirect frame (``views.CUBE_FACES``, each with a guard band so
        lookups never cross a face edge) side by side in one texture (3 × 2), only those an object
        reaches drawn, set on the composite pass. With MSAA each face is drawn into one face-sized
        multisampled texture and resolved into its tile."""
        rot = np.asarray(scene.rotation, np.float64).reshape(3, 3)
        centre = np.asarray(scene.centre, np.float64).reshape(3)
        face = face_size_for(width)
        size = face + 2 * FACE_GUARD_PX
        atlas, atlas_fbo = self.targets.resolved(3 * size, 2 * size, "faces")
        if samples:
            target, colour = self.targets.multisampled_texture(size, size, samples)
        else:
            target = self.targets.draw_target(3 * size, 2 * size, 0, "faces")
        windows = []
        for k in range(6):
            tile = ((k % 3) * size, (k // 3) * size)
            win = self._render_view(prep, rot @ CUBE_FACES[k], centre, size / face, size, size, target,
                                    (0, 0) if samples else tile)
            if win is not None and samples:
                x0, y0, x1, y1 = win
                self.targets.resolve_into(colour, samples, atlas_fbo, tile,
                                          (int(x0), int(y0), int(x1 - x0) + 1, int(y1 - y0) + 1))
            windows.append(win)
        target.scissor = None
        drawn = sum(w is not None for w in windows)
        self.counters.object_views += drawn
        self.counters.views_skipped += 6 - drawn
        self.compose.set_objects(atlas if drawn else None, windows, face / size, size)

    def _set_view(self, scene: FrameScene, projection: str, width: int, height: int, view_rot=None,
                  tan_half: float = 1.0) -> None:
        self.compose.set_view(projection, width, height, np.asarray(scene.rotation, np.float64).reshape(3, 3),
                              scene.centre, view_rot, tan_half)

    def _perspective(self, scene: FrameScene, yaw, pitch, fov, width, height, plane, samples):
        """The objects and the plane of a perspective view set up on the composite pass; whether
        anything reaches the view."""
        view_rot = view_rotation(yaw, pitch)
        tan_x = math.tan(0.5 * fov)
        self._set_view(scene, "perspective", width, height, view_rot, tan_x)
        self._focus = []
        if not scene.objects:
            self.counters.views_skipped += 1
            self.compose.set_patch(None, None)
            self.compose.set_objects()
            return False
        rot = np.asarray(scene.rotation, np.float64).reshape(3, 3) @ view_rot
        centre = np.asarray(scene.centre, np.float64).reshape(3)
        prep = self._prepare(scene)
        samples = self._samples(samples)
        try:
            patch = self._begin_frame(scene, prep, plane)
            target = self.targets.draw_target(width, height, samples, "view")
            got = self._render_view(prep, rot, centre, tan_x, width, height, target)
        finally:
            for t in prep.temps:
                t.release()
        windows = []                        # (x, y, w, h) the plane's parts reach, whether shadowed
        if patch is not None and self.skips:
            for rect, shadowed in patch.parts:
                win = polygon_window((rect_corners(rect, patch.y) - centre) @ rot, tan_x, tan_x * height / width,
                                     width, height)
                windows += [(win, shadowed)] if win is not None else []
        elif patch is not None:
            windows.append(((0, 0, width, height), True))
        seen = bool(windows)
        if got is not None:
            windows.append(((int(got[0]), int(got[1]), int(got[2] - got[0]) + 1, int(got[3] - got[1]) + 1), False))
        self._focus = [Region(height - y - h, height - y, x, w, width, height, shadowed)
                       for shadowed in (False, True)
                       for x, y, w, h in merge_rects([r for r, s in windows if s == shadowed])]
        self.compose.enable_plane(seen)
        if got is not None:
            self.compose.set_objects(self._resolve(target, "view", samples, [got]), [got], flat=True)
        else:
            self.compose.set_objects()
        self.counters.object_views += got is not None
        self.counters.views_skipped += got is None
        self.counters.plane_views += seen
        return got is not None or seen

    def _equirect(self, scene: FrameScene, width, height, plane, samples):
        """The faces and the plane of an equirect frame set up on the composite pass; the regions
        they reach (none: nothing to composite)."""
        self._set_view(scene, "equirect", width, height)
        if not scene.objects:
            self.counters.views_skipped += 6
            self.compose.set_patch(None, None)
            self.compose.set_objects()
            return []
        prep = self._prepare(scene)
        try:
            patch = self._begin_frame(scene, prep, plane)
            self._faces(scene, prep, width, self._samples(samples))
        finally:
            for t in prep.temps:
                t.release()
        self.counters.plane_views += patch is not None
        if not self.skips:
            return [full_region(width, height)]
        return equirect_regions(scene.rotation, scene.centre, prep.spheres, patch, width, height)

    def render_perspective(self, scene: FrameScene, yaw: float, pitch: float, fov: float, width: int,
                           height: int, samples: int | None = None) -> np.ndarray:
        """(H, W, 4) float32 premultiplied linear RGBA of the objects alone in a view at ``yaw``,
        ``pitch`` (radians, the camera frame) with horizontal field of view ``fov``; pixels per
        engine.geometry.perspective."""
        return self.perspective_layers(scene, yaw, pitch, fov, width, height, plane=False, samples=samples).objects

    def perspective_layers(self, scene: FrameScene, yaw: float, pitch: float, fov: float, width: int,
                           height: int, plane: bool = True, samples: int | None = None) -> FrameLayers:
        """The objects and (``plane``) the ground plane's change of a perspective view."""
        width, height = int(width), int(height)
        out = FrameLayers(np.zeros((height, width, 4), np.float32))
        if self._perspective(scene, yaw, pitch, fov, width, height, plane, samples):
            out.objects, change = self.compose.layer_images(full_region(width, height), self._focus)
            if self.compose.plane_on:
                out.plane_change = change
        return out

    def render_equirect(self, scene: FrameScene, width: int, height: int, samples: int | None = None) -> np.ndarray:
        """(H, W, 4) float32 premultiplied linear RGBA of the objects alone in the camera's own frame,
        equirect mapping of docs/conventions.md (see :meth:`equirect_layers`)."""
        return self.equirect_layers(scene, width, height, plane=False, samples=samples).objects

    def equirect_layers(self, scene: FrameScene, width: int, height: int, plane: bool = True,
                        samples: int | None = None) -> FrameLayers:
        """The objects and (``plane``) the ground plane's change in the camera's own frame, at every
        pixel's bearing (engine.geometry.pixel_grid_bearings): the objects looked up in six 90° cube
        faces, a face that no object reaches not drawn; the plane's change where each pixel's ray
        meets it."""
        width, height = int(width), int(height)
        out = FrameLayers(np.zeros((height, width, 4), np.float32))
        regions = self._equirect(scene, width, height, plane, samples)
        if regions:
            out.objects, change = self.compose.layer_images(full_region(width, height), regions)
            if self.compose.plane_on:
                out.plane_change = change
        return out

    def composite_equirect(self, scene: FrameScene, frame: np.ndarray, width: int | None = None,
                           height: int | None = None, to_camera: np.ndarray | None = None,
                           samples: int | None = None) -> np.ndarray:
        """(H, W, 3) uint8: the objects and their plane change over ``frame`` (the footage's equirect
        RGB frame), in the scene's frame (``scene.rotation``). ``to_camera`` None: the output is the
        footage's own grid (same size and orientation), composited only over the region the objects
        reach, the rest copied bit-exactly; else the rotation from output bearings to the footage
        camera's, and every pixel's background is resampled (``width`` × ``height``, default the
        frame's)."""
        fh, fw = frame.shape[:2]
        width, height = int(width or fw), int(height or fh)
        if to_camera is None and (width, height) != (fw, fh):
            raise ValueError(f"an output of {width}x{height} is not the frame's grid ({fw}x{fh}): give to_camera")
        regions = self._equirect(scene, width, height, True, samples)
        if to_camera is None:
            out = np.array(frame[..., :3], np.uint8, copy=True)
            for region in regions:
                region.paste(out, self.compose.composite(frame, region, None))
                self.counters.pixels_composited += region.pixels
            return out
        self.counters.pixels_composited += width * height
        return self.compose.composite(frame, full_region(width, height), to_camera, regions).copy()

    def composite_perspective(self, scene: FrameScene, frame: np.ndarray, yaw: float, pitch: float, fov: float,
                              width: int, height: int, to_camera: np.ndarray | None = None,
                              samples: int | None = None) -> np.ndarray:
        """(H, W, 3) uint8: the perspective view (as :meth:`perspective_layers`) of the objects over
        the footage ``frame`` resampled at each pixel's bearing (``to_camera``: output bearings to the
        footage camera's, default the identity)."""
        width, height = int(width), int(height)
        self._perspective(scene, yaw, pitch, fov, width, height, True, samples)
        self.counters.pixels_composited += width * height
        return self.compose.composite(frame, full_region(width, height), np.eye(3) if to_camera is None else to_camera,
                                      self._focus).copy()

    def release(self) -> None:
        for h in self._handles:
            h.release()
        self.targets.release()
        for _, tex, _ in self._probe_tex.values():
            tex.release()
        if self._atlas is not None:
            self._atlas.release()
        self.compose.release()
        self.object_pass.release()
        for o in (self.lut, self.no_shadow):
            o.release()
        self._atlas = None
        self._handles, self._probe_tex = [], {}
        if self._own_ctx:
            self.ctx.release()

    def __enter__(self) -> "Renderer":
        return self

    def __exit__(self, *exc) -> None:
        self.release()
