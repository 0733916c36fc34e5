"""The viewport's own GL drawing on Qt's context (moderngl, Qt-free): the composited frame as a
textured quad, 2-D overlay geometry (thick lines, points, filled shapes) batched into one
triangle draw, and the selection's outline from the id pass's mask. Rendering the scene itself is
the engine's renderer; this is only what goes on top of its image."""
from __future__ import annotations

import numpy as np

from panocomp.engine.render.gl_program import set_uniform, shader_source

Colour = tuple[float, float, float, float]


class ImageQuad:
    """An (H, W, 3) uint8 image drawn into a rectangle of the framebuffer (texture kept per size)."""

    def __init__(self, ctx):
        self.ctx = ctx
        self.prog = ctx.program(vertex_shader=shader_source("editor_image.vert"),
                                fragment_shader=shader_source("editor_image.frag"))
        set_uniform(self.prog, "image", 0)
        self.vao = ctx.vertex_array(self.prog, [])
        self.texture = None
        self._uploaded = None

    def upload(self, image: np.ndarray) -> None:
        """Put ``image`` on the GPU (skipped when it is the array already there)."""
        if self._uploaded is image:
            return
        img = np.ascontiguousarray(image, np.uint8)
        h, w = img.shape[:2]
        if self.texture is None or self.texture.size != (w, h):
            if self.texture is not None:
                self.texture.release()
            self.texture = self.ctx.texture((w, h), 3, alignment=1)
            self.texture.repeat_x = self.texture.repeat_y = False
        self.texture.write(img.tobytes(), alignment=1)
        self._uploaded = image

    def draw(self, rect, viewport_size) -> None:
        import moderngl

        if self.texture is None:
            return
        self.ctx.disable(moderngl.BLEND | moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        self.texture.use(0)
        set_uniform(self.prog, "rect", tuple(float(v) for v in rect))
        set_uniform(self.prog, "viewport", tuple(float(v) for v in viewport_size))
        self.vao.render(moderngl.TRIANGLE_STRIP, vertices=4)

    def release(self) -> None:
        for o in (self.texture, self.vao, self.prog):
            if o is not None:
                o.release()
        self.texture = None


class Canvas2D:
    """Overlay shapes in device pixels (top-left origin), collected, then drawn as one batch."""

    def __init__(self, ctx):
        self.ctx = ctx
        self.prog = ctx.program(vertex_shader=shader_source("editor_canvas.vert"),
                                fragment_shader=shader_source("editor_canvas.frag"))
        self._tris: list[np.ndarray] = []      # (K, 3, 2) pixels
        self._cols: list[np.ndarray] = []      # (K, 4) per triangle
        self._buffer = None
        self._vao = None
        self._capacity = 0

    def clear(self) -> None:
        self._tris, self._cols = [], []

    def triangles(self, tris, colour: Colour) -> None:
        tris = np.asarray(tris, np.float64).reshape(-1, 3, 2)
        if len(tris):
            self._tris.append(tris)
            self._cols.append(np.tile(np.asarray(colour, np.float64), (len(tris), 1)))

    def segments(self, segs, colour: Colour, width: float = 1.5) -> None:
        """(M, 2, 2) segments as quads ``width`` pixels wide."""
        segs = np.asarray(segs, np.float64).reshape(-1, 2, 2)
        if not len(segs):
            return
        a, b = segs[:, 0], segs[:, 1]
        d = b - a
        n = np.linalg.norm(d, axis=1, keepdims=True)
        ok = n[:, 0] > 1e-9
        a, b, d, n = a[ok], b[ok], d[ok], n[ok]
        normal = np.stack([-d[:, 1], d[:, 0]], axis=1) / n * (0.5 * width)
        p0, p1, p2, p3 = a - normal, a + normal, b + normal, b - normal
        self.triangles(np.concatenate([np.stack([p0, p1, p2], 1), np.stack([p0, p2, p3], 1)]), colour)

    def points(self, pts, colour: Colour, size: float = 3.0) -> None:
        """Squares ``size`` pixels wide centred on (N, 2) pixels."""
        pts = np.asarray(pts, np.float64).reshape(-1, 2)
        if not len(pts):
            return
        h = 0.5 * size
        c = [pts + [-h, -h], pts + [h, -h], pts + [h, h], pts + [-h, h]]
        self.triangles(np.concatenate([np.stack([c[0], c[1], c[2]], 1), np.stack([c[0], c[2], c[3]], 1)]), colour)

    def polygon(self, pts, colour: Colour) -> None:
        """A filled convex polygon (a fan)."""
        pts = np.asarray(pts, np.float64).reshape(-1, 2)
        if len(pts) >= 3:
            self.triangles(np.stack([np.repeat(pts[:1], len(pts) - 2, 0), pts[1:-1], pts[2:]], 1), colour)

    def draw(self, viewport_size) -> None:
        import moderngl

        if not self._tris:
            return
        tris = np.concatenate(self._tris)
        cols = np.repeat(np.concatenate(self._cols), 3, axis=0)
        data = np.ascontiguousarray(np.concatenate([tris.reshape(-1, 2), cols], axis=1), np.float32)
        if data.nbytes > self._capacity:
            for o in (self._vao, self._buffer):
                if o is not None:
                    o.release()
            self._capacity = max(data.nbytes, 2 * self._capacity, 1 << 16)
            self._buffer = self.ctx.buffer(reserve=self._capacity)
            self._vao = self.ctx.vertex_array(self.prog, [(self._buffer, "2f 4f", "in_px", "in_colour")])
        self._buffer.write(data.tobytes())
        ctx = self.ctx
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        ctx.enable(moderngl.BLEND)
        ctx.blend_func = moderngl.ONE, moderngl.ONE_MINUS_SRC_ALPHA
        set_uniform(self.prog, "viewport", tuple(float(v) for v in viewport_size))
        self._vao.render(moderngl.TRIANGLES, vertices=len(tris) * 3)
        ctx.disable(moderngl.BLEND)
        self.clear()

    def release(self) -> None:
        for o in (self._vao, self._buffer, self.prog):
            if o is not None:
                o.release()
        self._vao = self._buffer = None


class OutlinePass:
    """The selection outline over the framebuffer from an id-pass mask texture of the same size."""

    def __init__(self, ctx):
        self.ctx = ctx
        self.prog = ctx.program(vertex_shader=shader_source("editor_image.vert"),
                                fragment_shader=shader_source("editor_outline.frag"))
        set_uniform(self.prog, "mask", 0)
        self.vao = ctx.vertex_array(self.prog, [])

    def draw(self, mask_texture, line: Colour, fill: Colour, radius: int = 2, rect=None) -> None:
        """Over ``rect`` (x, y, w, h device pixels, top-left origin; None: the whole framebuffer):
        the per-pixel neighbourhood search is the costly part on a CPU rasteriser, so only the
        selection's screen bounds are drawn."""
        import moderngl

        ctx = self.ctx
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        ctx.enable(moderngl.BLEND)
        ctx.blend_func = moderngl.ONE, moderngl.ONE_MINUS_SRC_ALPHA
        mask_texture.use(0)
        size = mask_texture.size
        set_uniform(self.prog, "rect", tuple(float(v) for v in (rect or (0, 0, *size))))
        set_uniform(self.prog, "viewport", tuple(float(v) for v in size))
        set_uniform(self.prog, "radius", int(radius))
        set_uniform(self.prog, "line_colour", tuple(float(v) for v in line))
        set_uniform(self.prog, "fill_colour", tuple(float(v) for v in fill))
        self.vao.render(moderngl.TRIANGLE_STRIP, vertices=4)
        ctx.disable(moderngl.BLEND)

    def release(self) -> None:
        self.vao.release()
        self.prog.release()


__all__ = ["ImageQuad", "Canvas2D", "OutlinePass"]
