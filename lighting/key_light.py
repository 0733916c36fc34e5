"""The key light: the sun or a few dominant lamps, found as bright blobs of an equirect map.

One image (:func:`estimate_key_light`, LDR uint8 or linear HDR float):

1. luminance ``Y`` (Rec.709) of the linear map — LDR codes are linearised by the inverse sRGB
   curve, which is enough to find a clipped blob (its intensity is then only a lower bound,
   ``saturated=True``); the map is area-averaged to at most ``work_width`` columns;
2. the background ``B`` is the solid-angle-weighted median of ``Y`` over the upper hemisphere (world
   up when the image's ``rotation`` is given, the image's own up otherwise, ``margin_deg`` below
   the horizon included for low suns);
3. candidate pixels: HDR ``Y > B + 0.1 (peak − B)`` with ``peak > min_contrast · B``; LDR: clipped
   codes (≥ 250). Connected components, wrapped across the seam and across both poles. An LDR blob
   must hold white pixels (every channel ≥ 240): the sun and lamps clip white, while a sunlit
   coloured surface clips in one or two channels and is no light;
4. components ranked by energy ``Σ (Y − B) dω`` (LDR: the solid angle of their white part, since
   the sky around a glare clips in one channel over a far wider area than the light itself); the
   key light is the largest, further lights are kept while their energy is ≥
   ``min_relative_energy`` of the first (``max_lights``);
5. per light: direction = energy-weighted mean bearing of its core (``Y − B ≥ ½ (peak − B)``);
   LDR: the point deepest inside the blob's white part (a clipped sun blooms into a glare, tens of
   degrees wide under auto exposure, roughly centred on the sun; its centroid is not: clouds and
   trees cut it unevenly);
   the pixel (u, v) it falls on, intensity = ``∫ (L − B) dω`` (RGB, the irradiance the light
   gives a surface facing it, in the map's units), angular radius from the core's solid angle
   (``resolved=False`` when the core is a few pixels or clipped: the radius is then an upper bound).

A video (:func:`estimate_key_light_video`): the above on sampled frames (LDR, at reduced width),
directions rotated to the world by the stabilising rotations, then the direction supported by the
most frames and its median over them. A light whose direction moves with the camera (parallax) is
a lamp, triangulated from the camera centres; a fixed one is the sun. A lamp near a ceiling lights
a spot there that clips white too and is seen from more frames than the lamp: of two lamps close
in direction, the one whose clipped core fades out near the clip (``rim_level``) is taken for that
lit spot and goes after the sharp-edged emitter.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from panocomp.engine.errors import InputError
from panocomp.engine.colour import LUMA
from panocomp.engine.geometry import angular_distance, bearing_to_pixel, pixel_grid_bearings, row_solid_angles
from panocomp.engine.io import json_safe
from panocomp.engine.io.image import check_equirect_size, check_ldr_frame
from panocomp.engine.progress import Progress, report


WORK_WIDTH = 1024
MIN_CONTRAST = 30.0          # HDR: peak / background for "there is a dominant light"
LDR_CLIP_CODE = 250
MIN_SUPPORT_SHARE = 0.1       # video: share of the analysed frames a light must be seen in (≤ 3)
LDR_WHITE_CODE = 240         # all channels: a light's core (codec chroma smear keeps it below 250)
LDR_MAX_BLOB_SR = 2 * np.pi * (1 - np.cos(np.deg2rad(60.0)))   # wider white blobs: overexposed sky, skipped
GLARE_GRID = 129             # local grid (per side) on which the depth inside an LDR blob is measured
GLARE_DEEP = 0.8             # the glare's centre: pixels at ≥ 0.8 × the greatest depth
CANDIDATE_FRACTION = 0.1     # HDR candidate threshold: B + 0.1·(peak − B)
CORE_FRACTION = 0.5
MIN_RELATIVE_ENERGY = 0.1
MARGIN_DEG = 5.0
UNRESOLVED_PIXELS = 6
SUN_MAX_RADIUS_DEG = 10.0
WIDE_GLARE_DEG = 15.0         # LDR: a clipped core wider than this hides where in it the light is
SUN_MIN_CONTRAST = 50.0       # peak / background of a sun (a lamp indoors may be dimmer)
LDR_SKY_BLUE = 0.06           # one LDR image: a sun needs a sky this blue (see _classify)
CLUSTER_DEG = 4.0
RIM_OUTER = 4                # pixels: the ring outside an LDR core whose level tells sharp from soft
LIT_SPOT_DEG = 25.0          # video: a soft lamp this close to a sharp one is the spot it lights
LIT_SPOT_RIM = 0.1           # … when its rim is this much nearer the clip


@dataclass
class Light:
    """One dominant light. ``direction`` points from the camera towards the light."""

    kind: str                          # "sun" | "lamp"
    direction: np.ndarray              # unit vector, in ``frame``
    pixel: tuple[float, float]         # (u, v) in an image of ``image_size`` (centre = i+0.5)
    intensity: np.ndarray              # RGB ∫(L − B) dω, map units (irradiance at normal incidence)
    angular_radius: float              # radians
    solid_angle: float                 # sr of the core
    peak: float                        # peak luminance
    background: float                  # background luminance B
    saturated: bool = False            # LDR: clipped, intensity is a lower bound
    resolved: bool = True              # False: radius is only an upper bound (a few pixels)
    rim_level: float = float("nan")    # LDR: median level just outside the white core (1 = clip)
    frame: str = "camera"              # "camera" (the image's own) or "world"
    camera_direction: np.ndarray | None = None
    frames: int = 1                    # video: frames that support it
    spread_deg: float = 0.0            # video: median angular deviation of the frames
    position: np.ndarray | None = None  # lamp, triangulated (world)
    source: str = "estimated"          # "estimated" | "user"
    image_size: tuple[int, int] = (0, 0)  # (W, H) the pixel refers to (video: a stabilised frame)
    extra: dict = field(default_factory=dict)

    @property
    def elevation_deg(self) -> float:
        return float(np.degrees(np.arcsin(np.clip(self.direction[1], -1.0, 1.0))))

    @property
    def azimuth_deg(self) -> float:
        """Longitude of the direction in degrees (0 = −z forward, +90 = +x right)."""
        return float(np.degrees(np.arctan2(self.direction[0], -self.direction[2])))

    def direction_note(self) -> str | None:
        """Why the direction may be off, when a clipped glare hides where in it the light is."""
        radius = float(np.degrees(self.angular_radius))
        if not self.saturated or self.source == "user" or "found_by" in self.extra or radius <= WIDE_GLARE_DEG:
            return None
        return (f"it is hidden in a clipped glare as large as a disc {2 * radius:.0f}° across, whose deepest point is taken "
                "for it: its direction may be several degrees off; check the shadows, or set it by hand "
                "(settings.lights)")

    def to_dict(self) -> dict:
        d = {
            "kind": self.kind, "frame": self.frame, "source": self.source,
            "direction": [float(v) for v in self.direction],
            "elevation_deg": self.elevation_deg, "azimuth_deg": self.azimuth_deg,
            "pixel": [float(self.pixel[0]), float(self.pixel[1])],
            "image_size": [int(self.image_size[0]), int(self.image_size[1])],
            "intensity": [float(v) for v in self.intensity],
            "intensity_note": "∫(L − B) dω over the light, RGB, map units"
                              + (" (clipped LDR: a lower bound)" if self.saturated
                                 and not self.extra.get("intensity_measured") else ""),
            "angular_radius_deg": float(np.degrees(self.angular_radius)),
            "solid_angle_sr": float(self.solid_angle),
            "peak": float(self.peak), "background": float(self.background),
            "saturated": bool(self.saturated), "resolved": bool(self.resolved),
            "rim_level": float(self.rim_level),
            "frames": int(self.frames), "spread_deg": float(self.spread_deg),
        }
        if self.camera_direction is not None:
            d["camera_direction"] = [float(v) for v in self.camera_direction]
        if self.position is not None:
            d["position"] = [float(v) for v in self.position]
        if note := self.direction_note():
            d["direction_note"] = note
        d.update(self.extra)
        return json_safe(d)

    @classmethod
    def from_dict(cls, d: dict, where: str = "light", image_size: tuple[int, int] = (0, 0)) -> "Light":
        """A light as a user places it: at least ``direction`` (3 numbers); validated, unit length.
        ``image_size``: the (stabilised) frame its ``pixel`` is given in; none without one."""
        if not isinstance(d, dict):
            raise InputError(f"{where} must be an object with a 'direction'")
        try:
            direc = np.asarray(d["direction"], np.float64).reshape(3)
        except (KeyError, TypeError, ValueError):
            raise InputError(f"{where}.direction must be 3 numbers") from None
        n = float(np.linalg.norm(direc))
        if not np.all(np.isfinite(direc)) or n < 1e-9:
            raise InputError(f"{where}.direction must be a finite non-zero vector")
        direc = direc / n
        inten = np.asarray(d.get("intensity", [1.0, 1.0, 1.0]), np.float64).reshape(-1)
        if inten.size == 1:
            inten = np.repeat(inten, 3)
        if inten.shape != (3,) or not np.all(np.isfinite(inten)) or np.any(inten < 0):
            raise InputError(f"{where}.intensity must be one or three non-negative numbers")
        radius = float(d.get("angular_radius_deg", 0.27))
        if not (np.isfinite(radius) and 0 <= radius < 90):
            raise InputError(f"{where}.angular_radius_deg must be in [0, 90)")
        kind = d.get("kind", "sun")
        if kind not in ("sun", "lamp"):
            raise InputError(f"{where}.kind must be 'sun' or 'lamp'")
        pos = d.get("position")
        if pos is not None:
            try:
                pos = np.asarray(pos, np.float64).reshape(3)
            except (TypeError, ValueError):
                pos = None
            if pos is None or not np.all(np.isfinite(pos)):
                raise InputError(f"{where}.position must be 3 finite numbers (levelled world)")
        w, h = int(image_size[0]), int(image_size[1])
        pixel = tuple(float(v) for v in bearing_to_pixel(direc, w, h)) if w > 0 and h > 0 else (
            float("nan"), float("nan"))
        return cls(kind=kind, direction=direc, pixel=pixel, intensity=inten,
                   angular_radius=np.deg2rad(radius), solid_angle=2 * np.pi * (1 - np.cos(np.deg2rad(radius))),
                   peak=float("nan"), background=float("nan"), frame=d.get("frame", "world"),
                   position=pos, source=d.get("source", "user"), frames=0, image_size=(w, h))


# --------------------------------------------------------------------------------------------
# input checks


def linear_from_image(img) -> tuple[np.ndarray, bool]:
    """(linear float32 RGB, is_ldr); clear errors for blank, constant or non-finite images."""
    a = np.asarray(img)
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=2)
    if a.ndim != 3 or a.shape[2] < 3:
        raise InputError(f"expected an equirect RGB image, got shape {a.shape}")
    a = a[..., :3]
    if a.dtype == np.uint8:
        check_ldr_frame(a, task="find")
        # inverse sRGB EOTF: enough to rank pixels; clipped codes stay clipped (intensity unknown)
        x = a.astype(np.float32) / 255.0
        lin = np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4).astype(np.float32)
        return lin, True
    if a.dtype == np.uint16:
        raise InputError("16-bit images are not supported: give an 8-bit LDR or an EXR/HDR map")
    check_equirect_size(a)
    f = a.astype(np.float32)
    if not np.all(np.isfinite(f)):
        raise InputError("the HDR map contains NaN or inf values")
    f = np.maximum(f, 0.0)
    peak = float(f.max())
    if peak <= 0.0:
        raise InputError("the HDR map is all black: no light to find")
    if float(f.min()) >= peak * (1 - 1e-6):
        raise InputError("the HDR map is one flat colour: no light to find")
    return f, False


# --------------------------------------------------------------------------------------------
# components on the sphere


def sphere_components(mask: np.ndarray) -> tuple[np.ndarray, int]:
    """8-connected labels of a mask on the sphere: wrapped at the seam and across both poles."""
    import cv2
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    h, w = mask.shape
    n, lab = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    if n <= 2:
        return lab, n - 1
    a, b = [], []
    left, right = lab[:, 0], lab[:, -1]
    for dr in (-1, 0, 1):                      # seam: column W−1 touches column 0 (8-neighbours)
        r0 = np.arange(max(0, -dr), min(h, h - dr))
        a.append(left[r0])
        b.append(right[r0 + dr])
    for row in (0, h - 1):                     # poles: column i touches column i + W/2
        a.append(lab[row])
        b.append(np.roll(lab[row], w // 2))
    a, b = np.concatenate(a), np.concatenate(b)
    keep = (a > 0) & (b > 0) & (a != b)
    graph = coo_matrix((np.ones(int(keep.sum())), (a[keep], b[keep])), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    # relabel: background stays 0, components 1..k
    roots = comp[1:]
    uniq, new = np.unique(roots, return_inverse=True)
    table = np.concatenate([[0], new + 1])
    return table[lab], len(uniq)


def _area_resize(img: np.ndarray, width: int) -> np.ndarray:
    import cv2

    h, w = img.shape[:2]
    if w <= width:
        return img
    height = max(2, int(round(width * h / w)))
    return cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA)


def _weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    if values.size == 0:
        return 0.0
    order = np.argsort(values)
    cw = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cw, 0.5 * cw[-1])])


# --------------------------------------------------------------------------------------------
# one image


def estimate_key_light(image, max_lights: int = 1, rotation=None, margin_deg: float = MARGIN_DEG,
                       min_contrast: float = MIN_CONTRAST, min_relative_energy: float = MIN_RELATIVE_ENERGY,
                       work_width: int = WORK_WIDTH, upper_only: bool = True) -> list[Light]:
    """Dominant lights of one equirect image (LDR uint8 or linear HDR float), brightest first.

    ``rotation``: the image's camera-to-world (or stabilising) rotation; the upper hemisphere is then
    the world's and each light carries its world ``direction`` (frame "world") besides
    ``camera_direction``. Without it directions are in the image's own frame (frame "camera").
    Returns [] when no light stands out (overcast, night, no clipped pixel in an LDR image).
    Raises InputError for an all-black, all-white, flat or tiny image.
    """
    lin, is_ldr = linear_from_image(image)
    h0, w0 = lin.shape[:2]
    clipped = white = None
    if is_ldr:
        codes = np.asarray(image)[..., :3]
        clipped = _area_resize((codes.max(axis=-1) >= LDR_CLIP_CODE).astype(np.float32), work_width)
        white = _area_resize((codes.min(axis=-1) >= LDR_WHITE_CODE).astype(np.float32), work_width)
    small = _area_resize(lin, work_width)
    h, w = small.shape[:2]
    y = small @ LUMA.astype(np.float32)
    dirs = pixel_grid_bearings(w, h)
    omega = np.broadcast_to(row_solid_angles(w, h)[:, None], (h, w))
    r = None if rotation is None else np.asarray(rotation, np.float64).reshape(3, 3)
    world = dirs if r is None else dirs @ r.T
    upper = world[..., 1] >= -np.sin(np.deg2rad(margin_deg)) if upper_only else np.ones((h, w), bool)
    if not upper.any():
        return []
    bg = _weighted_median(y[upper], omega[upper])
    bg_rgb = np.array([_weighted_median(small[..., c][upper], omega[upper]) for c in range(3)])
    peak = float(y[upper].max())
    if is_ldr:
        cand = upper & (clipped >= 0.5)
        if not cand.any():
            return []
    else:
        if peak <= max(min_contrast * bg, 1e-30):
            return []
        cand = upper & (y > bg + CANDIDATE_FRACTION * (peak - bg))
    labels, n = sphere_components(cand)
    if n == 0:
        return []
    excess = np.maximum(y - bg, 0.0) * omega
    flat = labels.ravel()
    energy = np.bincount(flat, weights=excess.ravel(), minlength=n + 1)[1:]
    if is_ldr:
        # clipped: every pixel is "1". Rank by the white part's solid angle: a glare's rim clips in
        # one channel over a far wider sky (blue around the sun, red at dawn) than the light is;
        # no white pixel, no light
        white_omega = omega * (white >= 0.5)
        energy = np.bincount(flat, weights=white_omega.ravel(), minlength=n + 1)[1:]
    order = np.argsort(-energy)
    white_labels = None
    lights: list[Light] = []
    first = None
    wanted = max_lights + 1 if is_ldr else max_lights     # LDR: a spare, a lit spot may hide a lamp
    for k in order[:max(1, 4 * wanted)]:
        if len(lights) >= wanted or energy[k] <= 0:
            break
        if first is not None and energy[k] < min_relative_energy * first:
            break
        comp = labels == (k + 1)
        if is_ldr and white_omega[comp].sum() > LDR_MAX_BLOB_SR:
            continue                  # an overexposed region (sky, window), not a light's blob
        glare = None
        if is_ldr:
            # the glare's depth over all of its white, the part below the horizon margin included
            # (a low sun over snow, sand or water: cut at the margin, its deepest point would rise)
            if white_labels is None:
                white_labels, _ = sphere_components((white >= 0.5) & (clipped >= 0.5))
            ids = np.unique(white_labels[comp & (white >= 0.5)])
            glare = np.isin(white_labels, ids[ids > 0])
        light = _measure(small, y, dirs, omega, comp, bg, bg_rgb, white, (w0, h0), (w, h), r, glare)
        if light is not None:
            lights.append(light)
            first = energy[k] if first is None else first
    if is_ldr:
        lights = _emitters_first(lights, any_kind=True)[:max_lights]
    sky = None
    if is_ldr:      # outdoors the sky above 20° is blue; a room's ceiling is not (see _classify)
        high = (world[..., 1] > np.sin(np.deg2rad(20.0))) & (white < 0.5)
        if high.any():
            sky = _weighted_median((small[..., 2] - small[..., 0])[high], omega[high])
    _classify(lights, is_ldr, sky)
    return lights


def energy_around(hdr: np.ndarray, direction, radius: float, ring_deg: float = 5.0) -> np.ndarray:
    """RGB ∫(L − B)⁺ dω of a linear equirect map over the disc of ``radius`` (radians, grown by
    1° and two pixels for blur) around ``direction`` (the map's frame); B: the median of a
    ``ring_deg`` ring outside it. What a light found as a clipped LDR blob holds in a recovered map
    even where the map has no peak of its own to detect."""
    lin = np.asarray(hdr, np.float32)[..., :3]
    h, w = lin.shape[:2]
    d = np.asarray(direction, np.float64).reshape(3)
    d = d / np.linalg.norm(d)
    ang = np.arccos(np.clip(pixel_grid_bearings(w, h) @ d, -1.0, 1.0))
    r = float(radius) + np.deg2rad(1.0) + 2.0 * np.pi / w
    disc, ring = ang <= r, (ang > r) & (ang <= r + np.deg2rad(ring_deg))
    if not disc.any() or not ring.any():
        return np.zeros(3)
    omega = np.broadcast_to(row_solid_angles(w, h)[:, None], (h, w))
    bg = np.median(lin[ring], axis=0)
    return np.einsum("n,nc->c", omega[disc], np.maximum(lin[disc] - bg, 0.0)).astype(np.float64)


def _measure(img, y, dirs, omega, comp, bg, bg_rgb, white, size0, size, rotation, glare=None) -> Light | None:
    """One light from its component; ``white`` (LDR only, else None): share of white pixels;
    ``glare`` (LDR): the white region the component belongs to, whose deepest point is the light."""
    is_ldr = white is not None
    w0, h0 = size0
    w, h = size
    yc = np.where(comp, y, 0.0)
    pk = float(yc.max())
    if is_ldr:
        core = comp & (white >= 0.5)
        core = core if core.any() else comp
        wgt = np.where(core, omega, 0.0)
    else:
        core = comp & (y - bg >= CORE_FRACTION * (pk - bg))
        wgt = np.where(core, np.maximum(y - bg, 1e-12) * omega, 0.0)
    v = np.einsum("hw,hwc->c", wgt, dirs)
    norm = float(np.linalg.norm(v))
    if norm <= 0:
        return None
    d_cam = v / norm
    if is_ldr:
        d_cam = _deepest_point(core if glare is None or not glare.any() else glare, dirs, d_cam)
    # intensity over the component grown by 2 pixels (its blur), seam-wrapped
    grown = _dilate_seam(comp, 2)
    ex = np.maximum(img - bg_rgb[None, None, :].astype(np.float32), 0.0)
    intensity = np.einsum("hw,hwc->c", np.where(grown, omega, 0.0), ex)
    om = float(omega[core].sum())
    radius = float(np.arccos(np.clip(1.0 - om / (2 * np.pi), -1.0, 1.0)))
    rim = _rim_level(core, y) if is_ldr else float("nan")
    u, vv = bearing_to_pixel(d_cam, w0, h0)
    world = d_cam if rotation is None else rotation @ d_cam
    return Light(kind="sun", direction=world, pixel=(float(u), float(vv)), intensity=intensity,
                 angular_radius=radius, solid_angle=om, peak=pk, background=float(bg),
                 saturated=bool(is_ldr), resolved=bool(core.sum() > UNRESOLVED_PIXELS and not is_ldr),
                 rim_level=rim,
                 frame="camera" if rotation is None else "world",
                 camera_direction=None if rotation is None else d_cam, image_size=(w0, h0))


def _dilate_seam(mask: np.ndarray, radius: int) -> np.ndarray:
    """``mask`` grown by ``radius`` pixels (square), wrapped across the seam."""
    import cv2

    k = 2 * radius + 1
    padded = np.pad(mask.astype(np.uint8), ((0, 0), (radius, radius)), mode="wrap")
    return cv2.dilate(padded, np.ones((k, k), np.uint8))[:, radius:-radius].astype(bool)


def _rim_level(core: np.ndarray, y: np.ndarray) -> float:
    """Median of ``y`` in a ring 2–4 pixels outside ``core`` (seam-wrapped): an emitter's clipped
    core ends in a sharp edge, a glare or a surface lit by a lamp fades out still near the clip."""
    ring = _dilate_seam(core, RIM_OUTER) & ~_dilate_seam(core, 1)
    return float(np.median(y[ring])) if ring.any() else float("nan")


def _deepest_point(core: np.ndarray, dirs: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Direction of the points deepest inside ``core`` (farthest from its edge), measured on a local
    azimuthal-equidistant grid about ``centre`` so that depth is isotropic (poles, seam)."""
    import cv2

    h, w = core.shape
    radius = float(np.max(angular_distance(dirs[core], centre[None, :]))) + 4 * np.pi / h
    radius = min(radius, np.pi)
    helper = np.array([0.0, 1.0, 0.0]) if abs(centre[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    t1 = np.cross(helper, centre)
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(centre, t1)
    s = np.linspace(-radius, radius, GLARE_GRID)
    gx, gy = np.meshgrid(s, s)
    rho = np.hypot(gx, gy)
    safe = np.maximum(rho, 1e-12)
    d = (np.cos(rho)[..., None] * centre + (np.sin(rho) / safe)[..., None]
         * (gx[..., None] * t1 + gy[..., None] * t2))
    u, v = bearing_to_pixel(d, w, h)
    local = core[np.clip(v.astype(int), 0, h - 1), np.asarray(u, int) % w] & (rho <= radius)
    depth = cv2.distanceTransform(np.pad(local.astype(np.uint8), 1), cv2.DIST_L2, 5)[1:-1, 1:-1]
    if depth.max() <= 0:
        return centre
    deep = depth >= GLARE_DEEP * depth.max()
    out = np.einsum("ij,ijc->c", np.where(deep, depth, 0.0), d)
    return out / np.linalg.norm(out)


def _classify(lights: list[Light], is_ldr: bool, sky_blue: float | None = None) -> None:
    """Sun: one small, very bright light above the horizon; otherwise lamps (indoors). A clipped
    LDR blob is as bright as any lamp, so one image's light is a sun only under a blue sky
    (``sky_blue``: median linear blue − red above 20° of elevation, white pixels left out: 24
    real, procedural and synthetic rooms measured ≤ 0.04, 14 of 17 outdoor maps with a sun
    0.09–0.75; greenish or grey skies below 0.06 give "lamp", the cautious label). A video tells
    a sun from a lamp by parallax instead."""
    for i, lt in enumerate(lights):
        # a clipped LDR sun blooms into a glare of any size: its radius is only an upper bound
        small = np.degrees(lt.angular_radius) <= SUN_MAX_RADIUS_DEG or not lt.resolved
        bright = (sky_blue is not None and sky_blue >= LDR_SKY_BLUE) if is_ldr else (
            lt.peak >= SUN_MIN_CONTRAST * max(lt.background, 1e-30))
        up = lt.direction[1] > -np.sin(np.deg2rad(MARGIN_DEG))
        lt.kind = "sun" if (i == 0 and small and bright and up) else "lamp"


# --------------------------------------------------------------------------------------------
# a video


def median_direction(dirs: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Robust central direction of unit vectors: the geometric median on the sphere (Weiszfeld)."""
    d = np.asarray(dirs, np.float64).reshape(-1, 3)
    wts = np.ones(len(d)) if weights is None else np.asarray(weights, np.float64)
    m = np.median(d, axis=0)
    m = m / max(np.linalg.norm(m), 1e-12)
    for _ in range(50):
        ang = np.maximum(angular_distance(d, m[None, :]), 1e-9)
        v = (d * (wts / ang)[:, None]).sum(axis=0)
        new = v / max(np.linalg.norm(v), 1e-12)
        if np.linalg.norm(new - m) < 1e-12:
            break
        m = new
    return m


def triangulate_rays(centres: np.ndarray, dirs: np.ndarray) -> np.ndarray | None:
    """Least-squares point closest to the rays c_i + t d_i (None when the rays are parallel)."""
    c = np.asarray(centres, np.float64).reshape(-1, 3)
    d = np.asarray(dirs, np.float64).reshape(-1, 3)
    proj = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
    a = proj.sum(axis=0)
    b = np.einsum("nij,nj->i", proj, c)
    if np.linalg.cond(a) > 1e6:
        return None
    return np.linalg.solve(a, b)


def estimate_key_light_video(video, stabilising_rotations, centres=None, max_lights: int = 1,
                             max_frames: int = 30, work_width: int = 512,
                             progress: Progress | None = None) -> list[Light]:
    """Key light(s) of a video in world coordinates (levelled world of the rotations).

    ``video``: a path (decoded at ``work_width``) or a sequence of frames (LDR or HDR).
    ``stabilising_rotations``: (N, 3, 3) ``S_i`` (world-from-camera) per frame; ``centres`` (N, 3)
    the camera centres in the same world (used to tell a lamp from the sun and place it).
    Up to ``max_frames`` evenly spaced frames are analysed. Returns [] when no frame shows a light.
    """
    rots = np.asarray(stabilising_rotations, np.float64).reshape(-1, 3, 3)
    n = len(rots)
    idx = np.unique(np.linspace(0, n - 1, min(max_frames, n)).round().astype(int))
    per_frame: list[tuple[int, Light]] = []

    def analyse(i, frame):
        for lt in estimate_key_light(frame, max_lights=max(3, max_lights), rotation=rots[i],
                                     work_width=work_width, min_relative_energy=0.02):
            per_frame.append((i, lt))

    if isinstance(video, (str, os.PathLike)):
        from panocomp.engine.video import VideoReader

        with VideoReader(video) as probe:
            vw, vh = probe.width, probe.height
            if probe.frame_count != n:
                raise InputError(f"{n} rotations for a video of {probe.frame_count} frames", video)
        size = None
        if vw > work_width:
            size = (work_width, max(2, int(round(work_width * vh / vw))))
        with VideoReader(video, size=size) as reader:
            wanted = set(idx.tolist())
            done = 0
            for i, frame in reader.frames(0, int(idx[-1]) + 1):
                if i in wanted:
                    analyse(i, frame)
                    done += 1
                    report(progress, done, len(wanted), "key light")
    else:
        frames = list(video) if not isinstance(video, np.ndarray) else video
        if len(frames) != n:
            raise InputError(f"{n} rotations for {len(frames)} frames")
        for k, i in enumerate(idx):
            analyse(int(i), frames[int(i)])
            report(progress, k + 1, len(idx), "key light")
    if not per_frame:
        return []
    cams = None if centres is None else np.asarray(centres, np.float64).reshape(-1, 3)
    results: list[Light] = []
    remaining = list(per_frame)
    rng = np.random.default_rng(0)
    # a light must be seen in MIN_SUPPORT_SHARE of the frames analysed (at most 3, so that a sun
    # glimpsed through a window counts): one frame's blob is a flash, a reflection, noise
    min_support = max(1, min(3, int(np.ceil(MIN_SUPPORT_SHARE * len(idx)))))
    while remaining and len(results) < max_lights + 2:    # spares: a lit spot may hide a lamp
        dirs = np.array([lt.direction for _, lt in remaining])
        frame_of = np.array([i for i, _ in remaining])
        sun_sel, sun_dir = _sun_hypothesis(dirs, frame_of)
        lamp = None if cams is None else _lamp_hypothesis(dirs, frame_of, cams, rng)
        if max(len(sun_sel), 0 if lamp is None else len(lamp[0])) < min_support:
            break
        if lamp is not None and len(lamp[0]) > len(sun_sel):
            sel, pos = lamp
            rays = pos[None, :] - cams[frame_of[sel]]
            rays /= np.linalg.norm(rays, axis=1, keepdims=True)
            spread = float(np.degrees(np.median(angular_distance(dirs[sel], rays))))
            med = pos - cams.mean(axis=0)
            med /= np.linalg.norm(med)
            kind = "lamp"
        else:
            sel, pos, med, kind = sun_sel, None, sun_dir, "sun"
            spread = float(np.degrees(np.median(angular_distance(dirs[sel], med[None, :]))))
        lights_sel = [remaining[m][1] for m in sel]
        sw, sh = lights_sel[0].image_size
        pu, pv = bearing_to_pixel(med, sw, sh)
        light = Light(kind=kind if not results else "lamp", direction=med, pixel=(float(pu), float(pv)),
                      image_size=(sw, sh),
                      intensity=np.median(np.array([lt.intensity for lt in lights_sel]), axis=0),
                      angular_radius=float(np.median([lt.angular_radius for lt in lights_sel])),
                      solid_angle=float(np.median([lt.solid_angle for lt in lights_sel])),
                      peak=float(np.median([lt.peak for lt in lights_sel])),
                      background=float(np.median([lt.background for lt in lights_sel])),
                      saturated=any(lt.saturated for lt in lights_sel),
                      resolved=all(lt.resolved for lt in lights_sel), frame="world",
                      rim_level=float(np.median([lt.rim_level for lt in lights_sel])),
                      frames=len(sel), spread_deg=spread, position=pos)
        light.extra["frame_indices"] = [int(frame_of[m]) for m in sel]
        results.append(light)
        # drop this light's candidates: those chosen, and any within the gate of its direction
        gate = angular_distance(dirs, med[None, :]) < np.deg2rad(2 * CLUSTER_DEG)
        chosen = np.zeros(len(remaining), bool)
        chosen[sel] = True
        remaining = [remaining[m] for m in range(len(remaining))
                     if not chosen[m] and not (gate[m] and kind == "sun")]
    return _emitters_first(results)[:max_lights]


def _emitters_first(results: list[Light], any_kind: bool = False) -> list[Light]:
    """A lamp near a ceiling lights a spot on it that clips white as well and, wider than the lamp,
    is seen from more frames. Of two lamps close in direction, the one whose clipped core fades
    out near the clip (soft rim) is that lit spot: the sharp one, the emitter, goes before it."""
    out = list(results)
    for j in range(1, len(out)):
        for i in range(j):
            a, b = out[i], out[j]
            if ((any_kind or a.kind == b.kind == "lamp") and a.rim_level >= b.rim_level + LIT_SPOT_RIM
                    and np.degrees(angular_distance(a.direction, b.direction)) < LIT_SPOT_DEG):
                a.extra["lit_spot"] = True
                out.insert(i, out.pop(j))
                break
    return out


def _one_per_frame(idx: np.ndarray, frame_of: np.ndarray, err: np.ndarray) -> np.ndarray:
    """Of the candidate indices ``idx``, the one with the smallest ``err`` in each frame."""
    best: dict[int, int] = {}
    for m in idx:
        f = int(frame_of[m])
        if f not in best or err[m] < err[best[f]]:
            best[f] = int(m)
    return np.array(sorted(best.values()), dtype=int)


def _sun_hypothesis(dirs: np.ndarray, frame_of: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A fixed world direction: the candidate seen within CLUSTER_DEG in the most frames."""
    gate = np.deg2rad(CLUSTER_DEG)
    close = angular_distance(dirs[:, None, :], dirs[None, :, :]) < gate
    support = np.array([len(np.unique(frame_of[row])) for row in close])
    best = int(np.argmax(support))
    sel = _one_per_frame(np.flatnonzero(close[best]), frame_of, angular_distance(dirs, dirs[best][None, :]))
    med = median_direction(dirs[sel])
    # re-gather around the median (the seed was one noisy frame)
    err = angular_distance(dirs, med[None, :])
    sel = _one_per_frame(np.flatnonzero(err < gate), frame_of, err)
    if len(sel) == 0:
        sel = np.array([best])
    return sel, median_direction(dirs[sel])


def _lamp_hypothesis(dirs, frame_of, cams, rng, pairs: int = 300):
    """A point light at P (parallax): RANSAC over ray pairs from different frames."""
    frames = np.unique(frame_of)
    if len(frames) < 3:
        return None
    c = cams[frame_of]
    scale = float(np.max(np.linalg.norm(cams[frames] - cams[frames].mean(0), axis=1)))
    if scale <= 1e-9:
        return None
    gate = np.deg2rad(CLUSTER_DEG)
    best = (np.zeros(0, int), None)
    a = rng.integers(0, len(dirs), pairs)
    b = rng.integers(0, len(dirs), pairs)
    for i, j in zip(a, b):
        if frame_of[i] == frame_of[j] or np.linalg.norm(c[i] - c[j]) < 0.05 * scale:
            continue
        p = triangulate_rays(c[[i, j]], dirs[[i, j]])
        if p is None or (p - c[i]) @ dirs[i] <= 0 or (p - c[j]) @ dirs[j] <= 0:
            continue
        if np.linalg.norm(p - cams[frames].mean(0)) > 50 * scale:
            continue                      # at "infinity": that is the sun hypothesis
        pred = p[None, :] - c
        pred /= np.maximum(np.linalg.norm(pred, axis=1, keepdims=True), 1e-12)
        err = angular_distance(dirs, pred)
        sel = _one_per_frame(np.flatnonzero(err < gate), frame_of, err)
        if len(sel) > len(best[0]):
            best = (sel, p)
    sel, p = best
    if p is None or len(sel) < 3:
        return None
    p2 = triangulate_rays(c[sel], dirs[sel])
    return sel, (p if p2 is None else p2)


__all__ = ["Light", "estimate_key_light", "estimate_key_light_video", "linear_from_image",
           "median_direction", "triangulate_rays"]
