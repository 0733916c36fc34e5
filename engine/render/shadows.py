"""Shadow maps of the key lights: one depth tile per shadow-casting light in one atlas
(``render_shadow.glsl`` samples it), each frustum fitted to the bounds of the objects that cast.

A sun gets an orthographic frustum whose size moves in steps of 2^(1/8) and whose centre snaps to
its own texel grid, so a caster that moves a little shifts its shadow by whole texels instead of
resampling it (no shimmer); a lamp gets a perspective frustum from the lamp towards the casters.
Neither depends on the camera, so a moving camera sees the same shadow. A tile is redrawn only when
its light or a caster changed (pose, animation time, the set of casters).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .frame_scene import DirectionalLight, Light
from .views import view_matrix

ATLAS_GRID = 2                  # 2 × 2 tiles: one per light the shader takes (MAX_LIGHTS)
SIZE_STEP = 2.0 ** 0.125        # a sun frustum's half-width is a power of this
FIT_MARGIN = 1.05               # frustum beyond the casters' bounding sphere


@dataclass(frozen=True)
class ShadowFrustum:
    """A light's shadow camera: world-to-clip ``matrix`` (4, 4) and ``span``, the world width of the
    tile (a lamp's: at unit distance from it)."""

    matrix: np.ndarray
    span: float


def _light_basis(towards_light: np.ndarray) -> np.ndarray:
    """Eye-to-world rotation of a shadow camera looking along −``towards_light``."""
    z = towards_light / np.linalg.norm(towards_light)
    up = np.array([1.0, 0.0, 0.0]) if abs(z[1]) > 0.99 else np.array([0.0, 1.0, 0.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def _orthographic(half: float, near: float, far: float) -> np.ndarray:
    p = np.diag([1.0 / half, 1.0 / half, -2.0 / (far - near), 1.0])
    p[2, 3] = -(far + near) / (far - near)
    return p


def _perspective(tan_half: float, near: float, far: float) -> np.ndarray:
    p = np.zeros((4, 4))
    p[0, 0] = p[1, 1] = 1.0 / tan_half
    p[2, 2] = (far + near) / (near - far)
    p[2, 3] = 2.0 * far * near / (near - far)
    p[3, 2] = -1.0
    return p


def sun_frustum(direction: np.ndarray, centre: np.ndarray, radius: float, tile: int) -> ShadowFrustum:
    """The orthographic shadow camera of a sun (``direction`` towards it) over a bounding sphere,
    its size quantised and its centre snapped to whole texels."""
    rot = _light_basis(np.asarray(direction, np.float64))
    half = SIZE_STEP ** math.ceil(math.log(max(radius, 1e-9) * FIT_MARGIN, SIZE_STEP))
    texel = 2.0 * half / tile
    local = rot.T @ np.asarray(centre, np.float64)
    local[:2] = np.floor(local[:2] / texel) * texel
    eye = rot @ local + rot[:, 2] * (2.0 * half)
    proj = _orthographic(half, 0.5 * half, 3.5 * half)
    return ShadowFrustum(proj @ view_matrix(rot, eye), 2.0 * half)


def lamp_frustum(position: np.ndarray, centre: np.ndarray, radius: float) -> ShadowFrustum | None:
    """The perspective shadow camera of a lamp towards a bounding sphere; None when the lamp is
    inside it (a cube shadow map would be needed there)."""
    pos = np.asarray(position, np.float64)
    to = np.asarray(centre, np.float64) - pos
    dist = float(np.linalg.norm(to))
    if dist <= radius * FIT_MARGIN:
        return None
    tan_half = math.tan(math.asin(radius * FIT_MARGIN / dist))
    near = max(dist - radius * FIT_MARGIN, 1e-3 * dist)
    proj = _perspective(tan_half, near, dist + radius * FIT_MARGIN)
    return ShadowFrustum(proj @ view_matrix(_light_basis(-to), pos), 2.0 * tan_half)


def light_frustum(light: Light, centre: np.ndarray, radius: float, tile: int) -> ShadowFrustum | None:
    if isinstance(light, DirectionalLight):
        return sun_frustum(light.direction, centre, radius, tile)
    return lamp_frustum(light.position, centre, radius)


def enclosing_sphere(spheres: list[tuple[np.ndarray, float]]) -> tuple[np.ndarray, float]:
    """A sphere around spheres (centre of their bounding box; not the smallest, but stable)."""
    lo = np.min([c - r for c, r in spheres], axis=0)
    hi = np.max([c + r for c, r in spheres], axis=0)
    centre = 0.5 * (lo + hi)
    return centre, max(float(np.linalg.norm(c - centre)) + r for c, r in spheres)


def light_key(light: Light) -> tuple:
    where = light.direction if isinstance(light, DirectionalLight) else light.position
    return type(light).__name__, np.asarray(where, np.float64).tobytes()


class ShadowAtlas:
    """The depth atlas and what each tile holds; ``draw_casters(view_proj)`` draws the casters'
    depth (the renderer's shadow pass) into the current viewport."""

    def __init__(self, ctx, tile: int):
        import moderngl

        self.ctx, self.tile = ctx, int(tile)
        self.texture = ctx.depth_texture((ATLAS_GRID * self.tile,) * 2)
        self.texture.compare_func = "<="
        self.texture.filter = (moderngl.LINEAR, moderngl.LINEAR)
        self.texture.repeat_x = self.texture.repeat_y = False
        self.fbo = ctx.framebuffer(depth_attachment=self.texture)
        self._held: list[tuple | None] = [None] * ATLAS_GRID ** 2
        self._frusta: list[ShadowFrustum | None] = [None] * ATLAS_GRID ** 2

    def tile_rect(self, slot: int) -> tuple[float, float, float, float]:
        """(offset x, offset y, scale x, scale y) of tile ``slot`` in atlas texture coordinates."""
        return (slot % ATLAS_GRID) / ATLAS_GRID, (slot // ATLAS_GRID) / ATLAS_GRID, 1.0 / ATLAS_GRID, 1.0 / ATLAS_GRID

    def update(self, lights: list[Light], casters: list[tuple[np.ndarray, float]], casters_key: tuple,
               draw_casters, counters) -> list[ShadowFrustum | None]:
        """Per light, its frustum (None: no shadow); tiles whose light and casters are unchanged
        since they were drawn are kept."""
        out: list[ShadowFrustum | None] = []
        if not casters:
            return [None] * len(lights)
        centre, radius = enclosing_sphere(casters)
        for slot, light in enumerate(lights[:ATLAS_GRID ** 2]):
            key = (light_key(light), casters_key)
            if self._held[slot] == key:
                counters.shadow_maps_reused += 1
                out.append(self._frusta[slot])
                continue
            frustum = light_frustum(light, centre, radius, self.tile)
            if frustum is not None:
                self._draw_tile(slot, frustum, draw_casters)
                counters.shadow_maps_drawn += 1
            self._held[slot], self._frusta[slot] = key, frustum
            out.append(frustum)
        return out

    def _draw_tile(self, slot: int, frustum: ShadowFrustum, draw_casters) -> None:
        import moderngl

        ctx, s = self.ctx, self.tile
        rect = ((slot % ATLAS_GRID) * s, (slot // ATLAS_GRID) * s, s, s)
        self.fbo.use()
        self.fbo.viewport = rect
        self.fbo.clear(depth=1.0, viewport=rect)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.disable(moderngl.BLEND | moderngl.CULL_FACE)
        ctx.polygon_offset = 2.0, 4.0          # slope-scaled bias (the receivers add a normal offset)
        draw_casters(frustum.matrix)
        ctx.polygon_offset = 0.0, 0.0

    def release(self) -> None:
        self.fbo.release()
        self.texture.release()


__all__ = ["ShadowAtlas", "ShadowFrustum", "sun_frustum", "lamp_frustum", "light_frustum", "enclosing_sphere",
           "ATLAS_GRID"]
