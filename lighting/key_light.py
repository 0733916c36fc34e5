"""The key light of one image: the sun or a few dominant lamps, found as bright blobs of an equirect map.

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

A video's lights: lighting.key_light_video. The record: lighting.light.
"""
from __future__ import annotations

import numpy as np

from panocomp.engine.colour import LUMA
from panocomp.engine.errors import InputError
from panocomp.engine.geometry import angular_distance, bearing_to_pixel, pixel_grid_bearings, row_solid_angles
from panocomp.engine.io.image import check_equirect_size, check_ldr_frame

from .light import Light
from .sphere import dilate_seam, sphere_components


WORK_WIDTH = 1024
MIN_CONTRAST = 30.0          # HDR: peak / background for "there is a dominant light"
LDR_CLIP_CODE = 250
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
SUN_MIN_CONTRAST = 50.0       # peak / background of a sun (a lamp indoors may be dimmer)
LDR_SKY_BLUE = 0.06           # one LDR image: a sun needs a sky this blue (see _classify)
RIM_OUTER = 4                # pixels: the ring outside an LDR core whose level tells sharp from soft
LIT_SPOT_DEG = 25.0          # a soft lamp this close to a sharp one is the spot it lights
LIT_SPOT_RIM = 0.1           # … when its rim is this much nearer the clip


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




def shrink_to_width(img: np.ndarray, width: int) -> np.ndarray:
    """``img`` area-averaged down to ``width`` columns, its aspect kept (as is when no wider)."""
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
        clipped = shrink_to_width((codes.max(axis=-1) >= LDR_CLIP_CODE).astype(np.float32), work_width)
        white = shrink_to_width((codes.min(axis=-1) >= LDR_WHITE_CODE).astype(np.float32), work_width)
    small = shrink_to_width(lin, work_width)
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
        lights = emitters_first(lights, any_kind=True)[:max_lights]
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
    ``ring_deg`` ring (two pixels at least) outside it. What a light found as a clipped LDR blob
    holds in a recovered map even where the map has no peak of its own to detect."""
    lin = np.asarray(hdr, np.float32)[..., :3]
    h, w = lin.shape[:2]
    d = np.asarray(direction, np.float64).reshape(3)
    d = d / np.linalg.norm(d)
    ang = np.arccos(np.clip(pixel_grid_bearings(w, h) @ d, -1.0, 1.0))
    pixel = 2.0 * np.pi / w
    r = float(radius) + np.deg2rad(1.0) + 2.0 * pixel
    disc, ring = ang <= r, (ang > r) & (ang <= r + max(np.deg2rad(ring_deg), 2.0 * pixel))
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
    grown = dilate_seam(comp, 2)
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


def _rim_level(core: np.ndarray, y: np.ndarray) -> float:
    """Median of ``y`` in a ring 2–4 pixels outside ``core`` (seam-wrapped): an emitter's clipped
    core ends in a sharp edge, a glare or a surface lit by a lamp fades out still near the clip."""
    ring = dilate_seam(core, RIM_OUTER) & ~dilate_seam(core, 1)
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


def emitters_first(results: list[Light], any_kind: bool = False) -> list[Light]:
    """A lamp near a ceiling lights a spot on it that clips white as well and, wider than the lamp,
    is seen from more frames. Of two lamps close in direction, the one whose clipped core fades
    out near the clip (soft rim) is that lit spot: the sharp one, the emitter, goes before it."""
    out = list(results)
    for j in range(1, len(out)):
        for i in range(j):
            a, b = out[i], out[j]
            if ((any_kind or a.kind == b.kind == "lamp") and a.rim_level >= b.rim_level + LIT_SPOT_RIM
                    and np.degrees(angular_distance(a.direction, b.direction)) < LIT_SPOT_DEG):
                a.lit_spot = True
                out.insert(i, out.pop(j))
                break
    return out



__all__ = ["estimate_key_light", "energy_around", "linear_from_image", "shrink_to_width", "emitters_first"]
