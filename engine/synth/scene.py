"""Deterministic synthetic rooms: walls, a window, furniture boxes, materials and the light.

Everything here is numpy only (no GL): the scene is a plain description that the renderer turns
into shader uniforms and that ``scene.json`` records. World frame per docs/conventions.md: y up,
metres, floor ``y = 0``; the room spans ``x ∈ [−X/2, X/2]``, ``y ∈ [0, Y]``, ``z ∈ [−Z/2, Z/2]``.

A box is an object-aligned cuboid with a yaw ψ about +y: ``world = centre + R_y(ψ) · local`` with
``R_y(ψ) = [[cos ψ, 0, sin ψ], [0, 1, 0], [−sin ψ, 0, cos ψ]]``.

Random streams are independent per concern (``np.random.default_rng([seed, k])``): room, furniture,
materials, light and camera-path jitter do not shift each other when one of them changes.
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import numpy as np

from panocomp.engine.io.json_doc import json_safe

MAX_BOXES = 24
MAX_MARKERS = 16
N_ROOM_SURFACES = 6  # floor, ceiling, x−, x+, z−, z+
ROOM_SURFACE_NAMES = ("floor", "ceiling", "wall_x-", "wall_x+", "wall_z-", "wall_z+")

# The camera paths live in a "free zone": a disc around ``free_centre`` that no furniture enters.
PATH_MAX_RADIUS = 1.5        # circle radius / half line length never exceed this
CLEARANCE = 0.4              # required distance from camera centres to any object or wall
FREE_RADIUS = PATH_MAX_RADIUS + CLEARANCE + 0.15   # + margin for handheld jitter

# Sun: ≈ the real sun's angular radius; radiance chosen from the sky so that E_sun / E_sky = ratio.
SUN_ANGULAR_RADIUS = math.radians(0.27)


def rot_y(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@dataclass
class Box:
    centre: np.ndarray          # (3,) world
    size: np.ndarray            # (3,) full extents along local x, y, z
    yaw: float                  # radians about +y
    kind: str                   # e.g. "table_top", "shelf", "pillar"
    obj: int                    # index of the furniture object it belongs to

    def to_local(self, p: np.ndarray) -> np.ndarray:
        """World points (…,3) → box-local coordinates."""
        return (np.asarray(p, np.float64) - self.centre) @ rot_y(self.yaw)

    def to_world(self, q: np.ndarray) -> np.ndarray:
        return np.asarray(q, np.float64) @ rot_y(self.yaw).T + self.centre

    def corners(self) -> np.ndarray:
        h = self.size / 2
        sgn = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
        return self.to_world(sgn * h)

    def footprint(self) -> np.ndarray:
        """The 4 floor-plan corners (x, z) in world coordinates."""
        hx, hz = self.size[0] / 2, self.size[2] / 2
        loc = np.array([[-hx, 0, -hz], [hx, 0, -hz], [hx, 0, hz], [-hx, 0, hz]])
        return self.to_world(loc)[:, [0, 2]]

    def to_dict(self) -> dict:
        return {"centre": [float(v) for v in self.centre], "size": [float(v) for v in self.size],
                "yaw_rad": float(self.yaw), "yaw_deg": float(math.degrees(self.yaw)),
                "kind": self.kind, "object": int(self.obj)}


@dataclass
class Material:
    base: np.ndarray            # linear albedo RGB
    accent: np.ndarray          # linear albedo RGB of spots/stains
    fbm_scale: float            # 1/m of the lowest fbm octave
    spot_cell: float            # m
    poster_cell: float          # m
    poster_prob: float          # 0..1
    streak: float               # 0..1 wood-grain strength
    seed: float                 # decorrelates patterns between surfaces

    def to_dict(self) -> dict:
        return {"base": [float(v) for v in self.base], "accent": [float(v) for v in self.accent],
                "fbm_scale": self.fbm_scale, "spot_cell": self.spot_cell,
                "poster_cell": self.poster_cell, "poster_prob": self.poster_prob,
                "streak": self.streak, "seed": self.seed}


@dataclass
class Marker:
    """A test-only emissive sphere (not in the ground-truth points or the lighting)."""
    position: np.ndarray
    radius: float
    radiance: float = 1000.0


@dataclass
class Scene:
    seed: int
    room_size: np.ndarray                    # (X, Y, Z)
    boxes: list[Box]
    materials: list[Material]                # 6 room surfaces, then one per box
    window: dict                             # wall axis/side, rectangle, centre, inward normal
    light: dict                              # see make_light
    camera_height: float
    free_centre: np.ndarray                  # (x, z) of the camera free zone
    free_radius: float = FREE_RADIUS
    markers: list[Marker] = field(default_factory=list)

    @property
    def room_min(self) -> np.ndarray:
        return np.array([-self.room_size[0] / 2, 0.0, -self.room_size[2] / 2])

    @property
    def room_max(self) -> np.ndarray:
        return np.array([self.room_size[0] / 2, self.room_size[1], self.room_size[2] / 2])

    def with_markers(self, markers) -> "Scene":
        """A copy with test markers: ``[(position, radius[, radiance]), …]`` or Marker objects."""
        out = copy.deepcopy(self)
        ms = []
        for m in markers:
            if isinstance(m, Marker):
                ms.append(m)
            else:
                pos, rad, *rest = m
                ms.append(Marker(np.asarray(pos, np.float64), float(rad),
                                 float(rest[0]) if rest else 1000.0))
        if len(ms) > MAX_MARKERS:
            raise ValueError(f"at most {MAX_MARKERS} markers")
        out.markers = ms
        return out

    def distance_to_obstacles(self, points: np.ndarray) -> np.ndarray:
        """Euclidean distance from points (N,3) to the nearest box or wall/floor/ceiling."""
        p = np.asarray(points, np.float64).reshape(-1, 3)
        lo, hi = self.room_min, self.room_max
        d = np.minimum(p - lo, hi - p).min(axis=1)
        for b in self.boxes:
            q = np.abs(b.to_local(p)) - b.size / 2
            outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
            inside = np.minimum(q.max(axis=1), 0.0)
            d = np.minimum(d, outside + inside)
        return d

    def to_dict(self) -> dict:
        return {
            "room": {"size": [float(v) for v in self.room_size],
                     "min": [float(v) for v in self.room_min],
                     "max": [float(v) for v in self.room_max],
                     "surfaces": list(ROOM_SURFACE_NAMES)},
            "boxes": [b.to_dict() for b in self.boxes],
            "materials": {"room": [m.to_dict() for m in self.materials[:N_ROOM_SURFACES]],
                          "boxes": [m.to_dict() for m in self.materials[N_ROOM_SURFACES:]]},
            "window": json_safe(self.window),
            "light": json_safe(self.light),
            "camera_height": float(self.camera_height),
            "free_zone": {"centre_xz": [float(v) for v in self.free_centre],
                          "radius": float(self.free_radius)},
        }


# ---------------------------------------------------------------------------------------------
# generation

def _rng(seed: int, stream: int) -> np.random.Generator:
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, stream])


def _hsv_to_rgb(h: float, s: float, v: float) -> np.ndarray:
    i = int(h * 6.0) % 6
    f = h * 6.0 - math.floor(h * 6.0)
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    return np.array([(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][i])


def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _random_material(rng: np.random.Generator, role: str) -> Material:
    hue = rng.uniform()
    if role in ("wall", "ceiling"):
        sat, val = rng.uniform(0.08, 0.35), rng.uniform(0.65, 0.9)
    elif role == "floor":
        hue = rng.uniform(0.03, 0.12) if rng.uniform() < 0.7 else hue
        sat, val = rng.uniform(0.3, 0.6), rng.uniform(0.4, 0.7)
    else:
        sat, val = rng.uniform(0.2, 0.75), rng.uniform(0.35, 0.85)
    base = _srgb_to_linear(_hsv_to_rgb(hue, sat, val))
    # accent: complementary hue, either much darker or much lighter than the base
    ahue = (hue + rng.uniform(0.3, 0.7)) % 1.0
    aval = rng.uniform(0.08, 0.25) if val > 0.55 or rng.uniform() < 0.5 else rng.uniform(0.8, 0.95)
    accent = _srgb_to_linear(_hsv_to_rgb(ahue, rng.uniform(0.3, 0.8), aval))
    streak = {"floor": rng.uniform(0.5, 0.9), "wood": rng.uniform(0.4, 0.8)}.get(role, 0.0)
    poster_prob = {"wall": rng.uniform(0.35, 0.55), "ceiling": 0.2, "floor": 0.12}.get(role, 0.3)
    return Material(
        base=np.clip(base, 0.02, 0.85), accent=np.clip(accent, 0.01, 0.9),
        fbm_scale=float(rng.uniform(1.2, 2.5)),
        spot_cell=float(rng.uniform(0.22, 0.38)),
        poster_cell=float(rng.uniform(0.9, 1.4) if role in ("wall", "ceiling", "floor")
                          else rng.uniform(0.5, 0.8)),
        poster_prob=float(poster_prob), streak=float(streak),
        seed=float(rng.uniform(0, 1000)))


def _rect_distance(point_xz: np.ndarray, box_xz_centre, half_xz, yaw: float) -> float:
    """Distance in the floor plan from a point to a yawed rectangle (0 inside)."""
    d = np.asarray(point_xz, float) - np.asarray(box_xz_centre, float)
    c, s = math.cos(yaw), math.sin(yaw)
    lx, lz = c * d[0] - s * d[1], s * d[0] + c * d[1]
    qx, qz = abs(lx) - half_xz[0], abs(lz) - half_xz[1]
    return math.hypot(max(qx, 0.0), max(qz, 0.0)) + min(max(qx, qz), 0.0)


def _rects_overlap(a: np.ndarray, b: np.ndarray, gap: float) -> bool:
    """Separating-axis test of two convex floor-plan quads (4,2), grown by ``gap``."""
    for poly in (a, b):
        for i in range(4):
            e = poly[(i + 1) % 4] - poly[i]
            n = np.array([-e[1], e[0]]) / (np.linalg.norm(e) + 1e-12)
            pa, pb = a @ n, b @ n
            if pa.max() + gap < pb.min() or pb.max() + gap < pa.min():
                return False
    return True


def _furniture_templates(rng: np.random.Generator, kind: str, room_h: float):
    """Boxes of one object in its own frame (x width, z depth; back at local z = −depth/2)."""
    if kind == "table":
        w, d, h = rng.uniform(1.0, 1.7), rng.uniform(0.7, 1.0), rng.uniform(0.72, 0.78)
        t = 0.05
        leg = rng.uniform(0.05, 0.08)
        return (w, d), [((0, h - t / 2, 0), (w, t, d), "table_top"),
                        ((-w / 2 + 0.12, (h - t) / 2, 0), (leg, h - t, d * 0.8), "table_leg"),
                        ((w / 2 - 0.12, (h - t) / 2, 0), (leg, h - t, d * 0.8), "table_leg")]
    if kind == "shelf":
        w, d, h = rng.uniform(0.8, 1.3), rng.uniform(0.3, 0.45), min(rng.uniform(1.6, 2.2), room_h - 0.3)
        return (w, d), [((0, h / 2, 0), (w, h, d), "shelf")]
    if kind == "cabinet":
        w, d, h = rng.uniform(0.6, 1.5), rng.uniform(0.45, 0.6), rng.uniform(0.8, 1.2)
        return (w, d), [((0, h / 2, 0), (w, h, d), "cabinet")]
    if kind == "sofa":
        w, d = rng.uniform(1.6, 2.2), rng.uniform(0.8, 1.0)
        seat_h, back_h, back_d = rng.uniform(0.4, 0.48), rng.uniform(0.75, 0.9), rng.uniform(0.18, 0.25)
        return (w, d), [((0, seat_h / 2, back_d / 2), (w, seat_h, d - back_d), "sofa_seat"),
                        ((0, back_h / 2, -d / 2 + back_d / 2), (w, back_h, back_d), "sofa_back")]
    if kind == "pillar":
        s = rng.uniform(0.3, 0.5)
        return (s, s), [((0, room_h / 2, 0), (s, room_h, s), "pillar")]
    if kind == "crate":
        s = rng.uniform(0.4, 0.7)
        return (s, s), [((0, s / 2, 0), (s, s, s), "crate")]
    raise ValueError(kind)


def _place_furniture(rng: np.random.Generator, room: np.ndarray, free_c: np.ndarray,
                     window: dict, count: tuple[int, int] = (6, 13)) -> list[Box]:
    X, Y, Z = room
    hx, hz = X / 2, Z / 2
    n_objects = int(rng.integers(*count))
    kinds = ["table", "shelf", "cabinet", "sofa", "pillar", "crate"]
    probs = np.array([0.2, 0.2, 0.22, 0.12, 0.1, 0.16])
    boxes: list[Box] = []
    footprints: list[np.ndarray] = []
    tops: list[tuple[int, Box]] = []   # surfaces other things can stand on
    placed = 0
    # walls: (axis of the wall normal, side, yaw that puts the object's back against it)
    walls = [("x", -1, math.pi / 2), ("x", 1, -math.pi / 2), ("z", -1, 0.0), ("z", 1, math.pi)]
    tries = 0
    while placed < n_objects and tries < 400:
        tries += 1
        # stack something small on an existing top now and then (counts as an object)
        if tops and rng.uniform() < 0.18:
            _, base = tops[int(rng.integers(len(tops)))]
            s = rng.uniform(0.25, 0.45)
            sz = np.array([s * rng.uniform(0.8, 1.4), rng.uniform(0.15, 0.4), s])
            if sz[0] > base.size[0] * 0.8 or sz[2] > base.size[2] * 0.8:
                continue
            off = np.array([rng.uniform(-1, 1) * (base.size[0] - sz[0]) * 0.4, 0,
                            rng.uniform(-1, 1) * (base.size[2] - sz[2]) * 0.4])
            centre = base.to_world(off + np.array([0, base.size[1] / 2 + sz[1] / 2, 0]))
            if centre[1] + sz[1] / 2 > Y - 0.3:
                continue
            yaw = base.yaw + rng.uniform(-0.5, 0.5)
            boxes.append(Box(centre, sz, yaw, "stacked", placed))
            tops = [t for t in tops if t[1] is not base]
            placed += 1
            continue
        kind = kinds[int(rng.choice(len(kinds), p=probs))]
        (w, d), parts = _furniture_templates(rng, kind, Y)
        against = kind in ("shelf", "cabinet", "sofa") and rng.uniform() < 0.75
        if against:
            axis, side, yaw = walls[int(rng.integers(4))]
            yaw += rng.uniform(-0.04, 0.04)
            along = (hz if axis == "x" else hx) - w / 2 - 0.05
            if along <= 0:
                continue
            t = rng.uniform(-along, along)
            gap = 0.03
            if axis == "x":
                pos = np.array([side * (hx - d / 2 - gap), t])
            else:
                pos = np.array([t, side * (hz - d / 2 - gap)])
            # keep the window clear of anything against its wall
            if window["axis"] == axis and window["side"] == side:
                a0, a1 = window["h_range"]
                if t + w / 2 > a0 - 0.1 and t - w / 2 < a1 + 0.1:
                    continue
        else:
            yaw = rng.uniform(-math.pi, math.pi)
            pos = np.array([rng.uniform(-hx, hx), rng.uniform(-hz, hz)])
        # floor-plan checks: inside the room, outside the free zone, no overlap
        probe = Box(np.array([pos[0], 0.0, pos[1]]), np.array([w, 1.0, d]), yaw, kind, placed)
        fp = probe.footprint()
        margin = 0.0 if against else 0.15
        if np.any(np.abs(fp[:, 0]) > hx - margin + 1e-9) or np.any(np.abs(fp[:, 1]) > hz - margin + 1e-9):
            continue
        if _rect_distance(free_c, pos, (w / 2, d / 2), yaw) < FREE_RADIUS:
            continue
        if any(_rects_overlap(fp, other, 0.08) for other in footprints):
            continue
        if len(boxes) + len(parts) > MAX_BOXES - 2:
            break
        r = rot_y(yaw)
        first = len(boxes)
        for centre_l, size, name in parts:
            c = np.array([pos[0], 0.0, pos[1]]) + r @ np.asarray(centre_l, float)
            boxes.append(Box(c, np.asarray(size, float), yaw, name, placed))
        footprints.append(fp)
        for b in boxes[first:]:
            if b.kind in ("table_top", "cabinet", "crate") and b.centre[1] + b.size[1] / 2 < 1.3:
                tops.append((placed, b))
        placed += 1
    return boxes


def _make_window(rng: np.random.Generator, room: np.ndarray) -> dict:
    X, Y, Z = room
    axis = "x" if rng.uniform() < 0.4 else "z"
    side = int(rng.choice([-1, 1]))
    wall_len = Z if axis == "x" else X
    width = float(rng.uniform(1.3, min(2.2, wall_len - 1.5)))
    centre_h = float(rng.uniform(-1, 1) * (wall_len / 2 - width / 2 - 0.6))
    sill = float(rng.uniform(0.8, 1.0))
    top = float(min(rng.uniform(2.1, 2.45), Y - 0.25))
    plane = side * (X / 2 if axis == "x" else Z / 2)
    if axis == "x":
        centre = np.array([plane, (sill + top) / 2, centre_h])
        normal_in = np.array([-side, 0.0, 0.0])
    else:
        centre = np.array([centre_h, (sill + top) / 2, plane])
        normal_in = np.array([0.0, 0.0, -side])
    return {"axis": axis, "side": side, "plane": float(plane),
            "h_range": [centre_h - width / 2, centre_h + width / 2], "y_range": [sill, top],
            "width": width, "height": top - sill, "area": width * (top - sill),
            "centre": centre, "normal_inward": normal_in,
            "wall": f"wall_{axis}{'+' if side > 0 else '-'}",
            "h_axis": "z" if axis == "x" else "x"}


def _sky_params(rng: np.random.Generator) -> dict:
    zen = np.array([0.55, 0.75, 1.35]) * rng.uniform(1.2, 1.7)
    hor = np.array([1.9, 2.0, 2.15]) * rng.uniform(0.9, 1.3)
    ground = np.array([0.55, 0.5, 0.4]) * rng.uniform(0.8, 1.2)
    return {"zenith": zen, "horizon": hor, "ground": ground}


def sky_radiance_np(light: dict, d: np.ndarray) -> np.ndarray:
    """The analytic sky without the sun (matches ``synth_sky`` in the shader)."""
    d = np.asarray(d, np.float64)
    y = d[..., 1:2]
    up = np.sqrt(np.clip(y, 0.0, 1.0))
    sky = np.asarray(light["sky_horizon"]) * (1 - up) + np.asarray(light["sky_zenith"]) * up
    return np.where(y >= 0.0, sky, np.asarray(light["ground"]))


def _sky_irradiance_horizontal(light: dict, n: int = 64) -> np.ndarray:
    """π·mean radiance weighted by cosθ over the upper hemisphere (numeric)."""
    mu = (np.arange(n) + 0.5) / n                   # cos θ
    d = np.stack([np.sqrt(1 - mu**2), mu, np.zeros(n)], -1)
    L = sky_radiance_np(light, d)
    return 2 * np.pi * np.sum(L * mu[:, None], axis=0) / n


def make_light(seed: int, kind: str, room: np.ndarray, window: dict, boxes: list[Box]) -> dict:
    rng = _rng(seed, 3)
    X, Y, Z = room
    sky = _sky_params(rng)
    if kind == "sun":
        light = {"type": "sun", "sky_zenith": sky["zenith"], "sky_horizon": sky["horizon"],
                 "ground": sky["ground"]}
        e_sky = _sky_irradiance_horizontal(light)
        ratio = float(rng.uniform(25.0, 40.0))
        omega = 2 * math.pi * (1 - math.cos(SUN_ANGULAR_RADIUS))
        sun_col = np.array([1.0, 0.95, 0.86])
        e_sun = ratio * float(np.mean(e_sky)) * sun_col / np.mean(sun_col)
        n_out = -np.asarray(window["normal_inward"], float)
        best = None
        for _ in range(24):
            elev = math.radians(rng.uniform(20.0, 50.0))
            az = math.radians(rng.uniform(-40.0, 40.0))
            # direction toward the sun: out of the window, tilted by az about +y, raised by elev
            horiz = rot_y(az) @ n_out
            s = np.cos(elev) * horiz + np.array([0.0, math.sin(elev), 0.0])
            s /= np.linalg.norm(s)
            frac = _sun_floor_fraction(s, window, boxes, room)
            if best is None or frac > best[0]:
                best = (frac, s, elev, az)
            if frac > 0.5:
                break
        frac, s, elev, az = best
        light.update({
            "sun_direction": s, "sun_elevation_deg": math.degrees(elev),
            "sun_azimuth_from_window_normal_deg": math.degrees(az),
            "sun_angular_radius_rad": SUN_ANGULAR_RADIUS,
            "sun_angular_radius_deg": math.degrees(SUN_ANGULAR_RADIUS),
            "sun_solid_angle_sr": omega,
            "sun_radiance": e_sun / omega, "sun_irradiance": e_sun,
            "sky_irradiance_horizontal": e_sky, "sun_to_sky_irradiance_ratio": ratio,
            "sun_patch_unblocked_fraction": frac,
        })
    elif kind == "lamp":
        light = {"type": "lamp", "sky_zenith": sky["zenith"] * 0.01,
                 "sky_horizon": sky["horizon"] * 0.01, "ground": sky["ground"] * 0.005}
        pos = np.array([rng.uniform(-0.25, 0.25) * X, Y - rng.uniform(0.35, 0.5),
                        rng.uniform(-0.25, 0.25) * Z])
        radius = float(rng.uniform(0.05, 0.08))
        col = np.array([1.0, 0.85, 0.65])
        power = float(rng.uniform(2500.0, 3500.0)) * col / np.mean(col)   # total radiant flux
        intensity = power / (4 * math.pi)
        light.update({"lamp_position": pos, "lamp_radius": radius, "lamp_power": power,
                      "lamp_intensity": intensity,
                      "lamp_radiance": intensity / (math.pi * radius**2)})
    else:
        raise ValueError(kind)
    light["ambient_model"] = ("indirect irradiance by surface normal: the fixed point of the room's own "
                              "radiance (its surfaces and the sky through the window, seen from a grid of "
                              "points) cosine-integrated, without visibility (engine.synth.indirect)")
    return light


def _sun_floor_fraction(s: np.ndarray, window: dict, boxes: list[Box], room: np.ndarray) -> float:
    """Fraction of sun rays through the window that reach the floor or a box (not a wall)."""
    rng = np.random.default_rng(0)
    n = 200
    a = rng.uniform(*window["h_range"], n)
    y = rng.uniform(*window["y_range"], n)
    if window["axis"] == "x":
        o = np.stack([np.full(n, window["plane"]), y, a], 1)
    else:
        o = np.stack([a, y, np.full(n, window["plane"])], 1)
    d = -s
    lo = np.array([-room[0] / 2, 0.0, -room[2] / 2]) - 1e-6
    hi = np.array([room[0] / 2, room[1], room[2] / 2]) + 1e-6
    with np.errstate(divide="ignore", invalid="ignore"):
        t_exit = np.maximum((lo - o) / d, (hi - o) / d).min(axis=1)
        exit_pt = o + t_exit[:, None] * d
        floor = exit_pt[:, 1] < 1e-3
        t_best = t_exit.copy()
        for b in boxes:
            ol = b.to_local(o)
            dl = d @ rot_y(b.yaw)
            h = b.size / 2
            t0, t1 = (-h - ol) / dl, (h - ol) / dl
            tn = np.minimum(t0, t1).max(axis=1)
            tf = np.maximum(t0, t1).min(axis=1)
            hit = (tf >= tn) & (tn > 0) & (tn < t_best)
            t_best = np.where(hit, tn, t_best)
            floor |= hit
    return float(np.mean(floor))


def make_scene(seed: int = 0, light: str = "sun", variation=None) -> Scene:
    """The room of ``seed`` (deterministic): size, window, furniture, materials and light.

    ``variation`` (:class:`engine.synth.variation.Variation`): room scale, furniture count and
    texture frequency of a benchmark scene; None = the plain generator."""
    if light not in ("sun", "lamp"):
        from ..errors import InputError
        raise InputError(f"unknown light {light!r}; valid: 'sun', 'lamp'")
    seed = int(seed)
    rng = _rng(seed, 0)
    room = np.array([rng.uniform(6.0, 9.0), rng.uniform(2.7, 3.2), rng.uniform(5.0, 8.0)])
    if variation is not None:
        room = room * np.array([variation.room_scale, min(variation.room_scale, 1.2), variation.room_scale])
        room[[0, 2]] = np.maximum(room[[0, 2]], 2 * FREE_RADIUS + 0.6)
    cam_h = float(rng.uniform(1.5, 1.7))
    slack = np.maximum(room[[0, 2]] / 2 - FREE_RADIUS - 0.25, 0.0)
    free_c = rng.uniform(-1, 1, 2) * slack
    window = _make_window(rng, room)
    boxes = _place_furniture(_rng(seed, 1), room, free_c, window,
                             (6, 13) if variation is None else variation.furniture)
    mrng = _rng(seed, 2)
    mats = [_random_material(mrng, "floor"), _random_material(mrng, "ceiling")]
    mats += [_random_material(mrng, "wall") for _ in range(4)]
    obj_mat: dict[int, Material] = {}
    for b in boxes:
        # all boxes of one object share a material (wood for tables/shelves more often)
        if b.obj not in obj_mat:
            role = "wood" if b.kind.startswith(("table", "shelf")) and mrng.uniform() < 0.7 else "object"
            obj_mat[b.obj] = _random_material(mrng, role)
        m = copy.deepcopy(obj_mat[b.obj])
        m.seed = float(mrng.uniform(0, 1000))
        mats.append(m)
    if variation is not None and variation.texture_frequency != 1.0:
        k = variation.texture_frequency
        for m in mats:
            m.fbm_scale *= k
            m.spot_cell /= k
            m.poster_cell /= k
    lt = make_light(seed, light, room, window, boxes)
    return Scene(seed=seed, room_size=room, boxes=boxes, materials=mats, window=window, light=lt,
                 camera_height=cam_h, free_centre=free_c)
