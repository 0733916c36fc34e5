"""GPU picking: an id pass that draws a frame's objects (the Renderer's uploaded assets, their
vertex buffers reused, skinned and animated as the renderer draws them) with each object's index
into an integer framebuffer. One pixel read along a ray says which object a click hit; the whole
image is the selection mask the editor outlines.

It only reads the renderer (its context, its uploaded :class:`AssetHandle` s): the renderer itself
knows nothing of it.
"""
from __future__ import annotations

import math

import numpy as np

from .frame_scene import FrameScene, ObjectStyle
from .gl_program import ProgramVariants, gl_matrix, set_uniform
from .gpu_asset import primitive_draws
from .views import depth_range, projection_matrix, view_matrix

NO_OBJECT = -1
_JOINT_UNIT = 8


def ray_rotation(direction) -> np.ndarray:
    """(3, 3) eye-to-world rotation of an eye looking along ``direction`` (its −z), x horizontal."""
    f = np.asarray(direction, np.float64).reshape(3)
    f = f / np.linalg.norm(f)
    up = np.array([0.0, 1.0, 0.0]) if abs(f[1]) < 0.99 else np.array([1.0, 0.0, 0.0])
    x = np.cross(f, up)
    x /= np.linalg.norm(x)
    y = np.cross(x, f)
    return np.stack([x, y, -f], axis=1)


class IdPass:
    """Object indices of a :class:`FrameScene` (``scene.objects[k]`` draws as k) through a camera."""

    def __init__(self, renderer):
        self.renderer = renderer
        self.ctx = renderer.ctx
        self.progs = ProgramVariants(self.ctx, ("render_mesh.vert",), ("render_pick.frag",))   # SKINNED or not
        self.progs.set("joint_tex", _JOINT_UNIT)
        self._targets: dict[tuple[int, int], tuple] = {}

    # -- what to draw --------------------------------------------------------------------------
    def _draws(self, scene: FrameScene, only=None):
        """(index, primitive, model matrix, joint texture or None) of every primitive, the bounding
        spheres (world centre, radius) of the objects drawn, and GL temporaries to release."""
        draws, spheres, temps = [], [], []
        for index, (handle, model, *rest) in enumerate(scene.objects):
            if only is not None and index not in only:
                continue
            style = rest[0] if rest else ObjectStyle()
            asset = handle.asset
            model = np.asarray(model, np.float64).reshape(4, 4)
            anim, t = None, 0.0
            if style.animation is not None and getattr(asset, "animations", None):
                duration = float(asset.animations[style.animation].duration)
                t = float(scene.time) * float(style.speed)
                anim, t = style.animation, (t % duration) if duration > 0 else 0.0
            world = asset.world_matrices(anim, t)
            lo, hi = (np.asarray(b, np.float64) for b in asset.bounds(anim, t))
            centre = (model @ np.append(0.5 * (lo + hi), 1.0))[:3]
            scale = float(np.max(np.linalg.norm(model[:3, :3], axis=0)))
            spheres.append((centre, max(0.5 * float(np.linalg.norm(hi - lo)) * scale, 1e-6)))
            for prim, m, tex in primitive_draws(self.ctx, asset, handle, world, model, temps):
                draws.append((index, prim, m, tex))
        return draws, spheres, temps

    def _target(self, width: int, height: int):
        key = (int(width), int(height))
        if key not in self._targets:
            colour = self.ctx.texture(key, 1, dtype="i4")
            colour.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
            colour.repeat_x = colour.repeat_y = False
            depth = self.ctx.depth_renderbuffer(key)
            self._targets[key] = (self.ctx.framebuffer(color_attachments=[colour], depth_attachment=depth),
                                  colour, depth)
        return self._targets[key]

    # -- passes --------------------------------------------------------------------------------
    def draw(self, scene: FrameScene, rotation, centre, tan_x: float, width: int, height: int, only=None):
        """The id pass through an eye with eye-to-world ``rotation`` at ``centre`` (horizontal half-angle
        tangent ``tan_x``, square pixels) into a (width, height) integer texture, which it returns
        (value: object index + 1, 0 where none; rows bottom first, as GL stores them). ``only``: the
        object indices to draw (a selection's mask)."""
        import moderngl

        fbo, colour, _ = self._target(width, height)
        draws, spheres, temps = self._draws(scene, only)
        try:
            fbo.use()
            fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            if not draws:
                return colour
            ctx = self.ctx
            centre = np.asarray(centre, np.float64).reshape(3)
            near, far = depth_range(spheres, centre, tan_x, tan_x * height / width)
            view = view_matrix(rotation, centre)
            self.progs.set("view_proj", gl_matrix(projection_matrix(tan_x, width / height, near, far) @ view))
            ctx.disable(moderngl.BLEND | moderngl.CULL_FACE)
            ctx.enable(moderngl.DEPTH_TEST)
            for index, prim, model, tex in draws:
                prog = self.progs.get({"SKINNED"} if tex is not None else ())
                set_uniform(prog, "object_id", int(index))
                set_uniform(prog, "model", gl_matrix(model))
                (tex or self.renderer.object_pass.no_joints).use(_JOINT_UNIT)
                prim.vao_for(ctx, prog).render(moderngl.TRIANGLES)
            ctx.disable(moderngl.DEPTH_TEST)
        finally:
            for t in temps:
                t.release()
        return colour

    def ids(self, scene: FrameScene, rotation, centre, tan_x: float, width: int, height: int,
            only=None) -> np.ndarray:
        """(height, width) int32 object index at every pixel (rows top first), NO_OBJECT where none."""
        self.draw(scene, rotation, centre, tan_x, width, height, only)
        fbo = self._target(width, height)[0]
        raw = np.frombuffer(fbo.read(components=1, dtype="i4"), np.int32).reshape(height, width)
        return raw[::-1] - 1

    def pick(self, scene: FrameScene, direction, pixel_angle: float = math.radians(0.1)) -> int | None:
        """The index of the object first hit by the ray from the camera centre along ``direction``
        (world), or None: a one-pixel id pass whose pixel spans ``pixel_angle`` radians."""
        if not scene.objects:
            return None
        tan_x = math.tan(0.5 * max(float(pixel_angle), 1e-6))
        hit = int(self.ids(scene, ray_rotation(direction), scene.centre, tan_x, 1, 1)[0, 0])
        return None if hit == NO_OBJECT else hit

    def release(self) -> None:
        for objs in self._targets.values():
            for o in objs:
                o.release()
        self._targets = {}
        self.progs.release()


__all__ = ["IdPass", "ray_rotation", "NO_OBJECT"]
