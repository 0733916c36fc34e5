"""The framebuffers the renderer draws views into, made on first use and kept: a float texture per
(size, slot) that views resolve into, and the target they are drawn in, one multisampled per size
and sample count, or without MSAA the slot's texture itself with a depth buffer. The cube faces are
drawn one at a time into a face-sized multisampled texture and resolved by a shader into their
tile of the faces' atlas (a blit cannot move them), so MSAA memory is one face's, not six."""
from __future__ import annotations

from .gl_program import ProgramVariants


class RenderTargets:
    def __init__(self, ctx):
        self.ctx = ctx
        self._targets: dict[tuple, tuple] = {}
        self._resolve = ProgramVariants(ctx, ("synth_fullscreen.vert",), ("render_resolve.frag",))
        self._resolve.set("samples", 0)
        self._vaos: dict[int, object] = {}

    def resolved(self, width: int, height: int, slot: str):
        """(texture, framebuffer) of ``slot`` at a size."""
        key = ("resolved", int(width), int(height), slot)
        if key not in self._targets:
            tex = self.ctx.texture(key[1:3], 4, dtype="f4")
            tex.repeat_x = tex.repeat_y = False
            self._targets[key] = (tex, self.ctx.framebuffer(color_attachments=[tex]))
        return self._targets[key]

    def draw_target(self, width: int, height: int, samples: int, slot: str):
        """The framebuffer to draw a view of ``slot`` in (resolve it into ``resolved`` when ``samples``)."""
        key = ("msaa", int(width), int(height), samples) if samples else ("direct", int(width), int(height), slot)
        if key not in self._targets:
            size = key[1:3]
            if samples:
                colour = self.ctx.renderbuffer(size, 4, samples=samples, dtype="f4")
                depth = self.ctx.depth_renderbuffer(size, samples=samples)
                self._targets[key] = (self.ctx.framebuffer(color_attachments=[colour], depth_attachment=depth),
                                      colour, depth)
            else:
                depth = self.ctx.depth_renderbuffer(size)
                tex = self.resolved(*size, slot)[0]
                self._targets[key] = (self.ctx.framebuffer(color_attachments=[tex], depth_attachment=depth), depth)
        return self._targets[key][0]

    def multisampled_texture(self, width: int, height: int, samples: int):
        """(framebuffer, multisampled colour texture) of a size, with a depth buffer."""
        key = ("mstex", int(width), int(height), int(samples))
        if key not in self._targets:
            colour = self.ctx.texture(key[1:3], 4, samples=samples, dtype="f4")
            depth = self.ctx.depth_renderbuffer(key[1:3], samples=samples)
            self._targets[key] = (self.ctx.framebuffer(color_attachments=[colour], depth_attachment=depth),
                                  colour, depth)
        return self._targets[key][:2]

    def resolve_into(self, colour, samples: int, dst, origin: tuple[int, int], rect: tuple[int, int, int, int]) -> None:
        """The mean of ``colour``'s samples inside ``rect`` (x, y, w, h of the multisampled view)
        written into framebuffer ``dst`` at ``origin``."""
        prog = self._resolve.get({f"N_SAMPLES {int(samples)}"})
        vao = self._vaos.get(prog.glo)
        if vao is None:
            vao = self._vaos[prog.glo] = self.ctx.vertex_array(prog, [])
        prog["offset"].value = tuple(int(v) for v in origin)
        x, y, w, h = rect
        dst.viewport = (origin[0] + x, origin[1] + y, w, h)
        dst.scissor = None
        dst.use()
        self.ctx.disable(self.ctx.BLEND | self.ctx.DEPTH_TEST | self.ctx.CULL_FACE)
        colour.use(0)
        vao.render(vertices=3)

    def release(self) -> None:
        for objs in self._targets.values():
            for o in objs:
                o.release()
        for vao in self._vaos.values():
            vao.release()
        self._resolve.release()
        self._targets, self._vaos = {}, {}


__all__ = ["RenderTargets"]
