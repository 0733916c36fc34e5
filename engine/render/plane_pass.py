"""The plane pass of differential rendering: the local scene's rectangle drawn into a view, each
pixel the relative change the objects make to the plane's light (``render_plane.frag``)."""
from __future__ import annotations

import numpy as np

from .gl_program import gl_matrix, set_uniform, shader_source
from .local_scene import MAX_OCCLUDERS, PlanePatch

PLANE_SHADERS = ("render_brdf.glsl", "render_ibl.glsl", "render_lights.glsl", "render_shadow.glsl",
                 "render_plane.frag")


class PlanePass:
    """Its program (the renderer sets the light, shadow and probe uniforms on it too) and a unit quad."""

    def __init__(self, ctx):
        self.ctx = ctx
        self.prog = ctx.program(vertex_shader=shader_source("render_plane.vert"),
                                fragment_shader=shader_source(*PLANE_SHADERS))
        self.quad = ctx.buffer(np.array([0, 0, 1, 0, 0, 1, 1, 1], np.float32).tobytes())
        self.vao = ctx.vertex_array(self.prog, [(self.quad, "2f", "in_corner")])

    def set_patch(self, patch: PlanePatch, sh9: np.ndarray | None) -> None:
        """This frame's rectangle, occluders and the SH9 irradiance lighting it (None: no probe)."""
        prog = self.prog
        set_uniform(prog, "plane_rect", tuple(float(v) for v in patch.rect))
        set_uniform(prog, "floor_y", float(patch.y))
        occ = np.zeros((MAX_OCCLUDERS, 4), np.float32)
        occ[:len(patch.occluders)] = patch.occluders
        set_uniform(prog, "n_occluders", len(patch.occluders))
        set_uniform(prog, "occluders", occ.tobytes())
        set_uniform(prog, "has_probe", int(sh9 is not None))
        if sh9 is not None:
            set_uniform(prog, "sh9", np.asarray(sh9, np.float32).tobytes())

    def draw(self, view_proj: np.ndarray, fbo) -> None:
        """The rectangle into ``fbo`` (cleared to 'no change' first)."""
        import moderngl

        fbo.use()
        fbo.clear(0.0, 0.0, 0.0, 0.0)
        self.ctx.disable(moderngl.DEPTH_TEST | moderngl.BLEND | moderngl.CULL_FACE)
        set_uniform(self.prog, "view_proj", gl_matrix(view_proj))
        self.vao.render(moderngl.TRIANGLE_STRIP)

    def release(self) -> None:
        for o in (self.vao, self.quad, self.prog):
            o.release()


__all__ = ["PlanePass", "PLANE_SHADERS"]
