"""The framebuffers the renderer draws views into, made on first use and kept: a float texture per
(size, slot) that views resolve into, and the target they are drawn in, one multisampled per size
and sample count, or without MSAA the slot's texture itself with a depth buffer."""
from __future__ import annotations


class RenderTargets:
    def __init__(self, ctx):
        self.ctx = ctx
        self._targets: dict[tuple, tuple] = {}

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

    def release(self) -> None:
        for objs in self._targets.values():
            for o in objs:
                o.release()
        self._targets = {}


__all__ = ["RenderTargets"]
