"""Reflection probes along the camera path (paper Sec. 4, "Image-based Lighting").

The path is cut into ``n_segments`` pieces of equal arc length (default from the path length:
one per ``spacing`` metres, one probe when the camera barely moves). Each segment gets one probe
from its best frame — sharp (variance of the Laplacian), few clipped pixels, few occluded pixels
(transient occluders: pixels that disagree with the temporal median of the stabilised
neighbouring frames), near the segment's middle. A probe is built once:

1. the frame is stabilised into the levelled world frame (lighting.stabilise);
2. the operator/tripod region — a cap of ``nadir_mask_deg`` around the *camera's* nadir (the
   tripod or stick is fixed to the camera body; for a level camera this is the world nadir) and an
   optional user-painted mask (camera frame, white = keep) — is filled: the map is turned so the
   nadir lies on the equator (where the cap is a round hole), inpainted there (OpenCV Telea on the
   LDR frame) and turned back; only hole pixels change;
3. inverse tone mapping of the filled LDR frame (:func:`probe_hdr`, ``lighting.itm``) — only probe
   frames are inverse tone mapped;
4. outputs ``probe_XX.exr`` (linear HDR, world-aligned), ``probe_XX_ggx.npz`` (GGX prefiltered
   specular mips, lighting.prefilter) and, in ``probes.json``, the 9 SH irradiance coefficients
   (lighting.sh), position (levelled world), frame, segment and quality numbers.

:func:`nearest_probe` picks the probe to use for a point (nearest probe centre).
"""
from __future__ import annotations

import json
import os
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from panocomp.engine.errors import InputError
from panocomp.engine.geometry import Trajectory, pixel_grid_bearings, rotate_equirect, rotation_from_rotvec
from panocomp.engine.progress import Progress, report

from .itm.api import METHODS, recover_hdr, resolve_auto, validate_ldr
from .prefilter import DEFAULT_BASE_WIDTH, DEFAULT_LEVELS, prefilter_ggx
from .sh import project_sh9
from .stabilise import frame_rotations, levelling_rotation, mean_camera_up, stabilise_frame

SCHEMA_VERSION = 1
DEFAULT_SPACING_M = 1.0        # one probe per metre of path by default
MAX_DEFAULT_SEGMENTS = 8
DEFAULT_NADIR_MASK_DEG = 20.0
DEFAULT_PROBE_WIDTH = 1024
QUALITY_WIDTH = 256
OCCLUSION_WIDTH = 128          # stabilised grey frames the occlusion measure compares
OCCLUSION_WINDOW_S = 0.5       # neighbours within this many seconds form the temporal median
OCCLUSION_THRESHOLD = 0.12     # grey difference (0–1) from that median that counts as occluded
CLIP_HIGH, CLIP_LOW = 250, 2
#: Turns the nadir (0, −1, 0) to the image centre (forward, −z): R_x(−90°).
NADIR_TO_CENTRE = rotation_from_rotvec([-np.pi / 2, 0.0, 0.0])


# --------------------------------------------------------------------------------------------
# inverse tone mapping


def probe_hdr(ldr: np.ndarray, method: str = "auto", response=None) -> tuple[np.ndarray, str]:
    """Linear HDR float32 of a probe's LDR uint8 RGB frame, and the name of what produced it
    (``auto`` is recorded as what it resolved to). A blank frame (all black, all white, one flat
    colour) has no highlights to expand: it keeps its codes through the inverse camera response
    (``response``, engine.camera_response; None = sRGB)."""
    if method not in METHODS:
        raise InputError(f"unknown ITM method {method!r}; valid: {', '.join(METHODS)}")
    if method == "auto":
        method = resolve_auto()
    try:
        validate_ldr(ldr)
    except InputError as exc:
        from panocomp.engine.camera_response import SRGB

        curve = response or SRGB
        return curve.decode_codes(np.asarray(ldr, np.uint8)), f"inverse {curve.name} ({exc.message})"
    hdr = recover_hdr(ldr, method=method, response=response)
    if hdr.shape != ldr.shape or not np.all(np.isfinite(hdr)):
        raise ValueError(f"recover_hdr returned {hdr.shape} with non-finite values for {ldr.shape}")
    return hdr, f"lighting.itm:{method}"


# --------------------------------------------------------------------------------------------
# choosing frames


def default_segments(trajectory: Trajectory, spacing: float = DEFAULT_SPACING_M,
                     max_segments: int = MAX_DEFAULT_SEGMENTS) -> int:
    """One segment per ``spacing`` of path length (trajectory units), at least 1, at most ``max_segments``."""
    if not (spacing > 0 and np.isfinite(spacing)):
        raise ValueError(f"probe spacing must be positive, got {spacing}")
    length = trajectory.path_length() if len(trajectory) > 1 else 0.0
    return int(np.clip(np.floor(length / spacing + 0.5), 1, max_segments))


def segment_bounds(trajectory: Trajectory, n_segments: int) -> list[tuple[int, int]]:
    """[start, stop) frame ranges of ``n_segments`` pieces of equal arc length (none empty)."""
    n = len(trajectory)
    if n == 0:
        raise InputError("the trajectory has no poses")
    k = int(n_segments)
    if k < 1:
        raise InputError(f"the number of probe segments must be ≥ 1, got {n_segments}")
    k = min(k, n)
    step = np.linalg.norm(np.diff(trajectory.centres, axis=0), axis=1) if n > 1 else np.zeros(0)
    s = np.concatenate([[0.0], np.cumsum(step)])
    total = s[-1]
    if total <= 1e-12:
        cuts = np.linspace(0, n, k + 1).round().astype(int)
    else:
        cuts = np.searchsorted(s, total * np.arange(1, k) / k, side="left")
        cuts = np.concatenate([[0], cuts, [n]])
    # no empty segment: force strictly increasing cut points
    for i in range(1, len(cuts)):
        cuts[i] = max(cuts[i], cuts[i - 1] + 1)
    for i in range(len(cuts) - 2, -1, -1):
        cuts[i] = min(cuts[i], cuts[i + 1] - 1)
    cuts[0], cuts[-1] = 0, n
    return [(int(a), int(b)) for a, b in zip(cuts[:-1], cuts[1:])]


def frame_quality(video: str | os.PathLike, width: int = QUALITY_WIDTH, step: int | None = None,
                  mask: np.ndarray | None = None, rotations: np.ndarray | None = None,
                  progress: Progress | None = None) -> dict[str, np.ndarray]:
    """Per-frame ``sharpness`` (variance of the Laplacian, |latitude| < 60°), ``clipped``
    (fraction of usable pixels with a channel ≥ 250 or all ≤ 2) and, given the frames' camera-to-
    world ``rotations``, ``occluded`` (:func:`occluded_fractions`); one decoding pass at ``width``.

    ``step`` > 1 measures every step-th frame (the others get their nearest measured value).
    ``mask`` (camera frame, True = usable) excludes the operator/tripod.
    """
    import cv2

    from panocomp.engine.video import VideoReader

    with VideoReader(video) as probe:
        w0, h0, n, fps = probe.width, probe.height, probe.frame_count, probe.fps
    if rotations is not None and len(rotations) != n:
        raise InputError(f"{len(rotations)} camera rotations for {n} frames", video)
    size = None
    if w0 > width:
        size = (width, max(2, int(round(width * h0 / w0))))
    if step is None:
        step = max(1, n // 400)
    sharp = np.full(n, np.nan)
    clip = np.full(n, np.nan)
    small_size = (OCCLUSION_WIDTH, OCCLUSION_WIDTH // 2)
    stabilised, usable = [], []
    with VideoReader(video, size=size) as reader:
        h, w = reader.height, reader.width
        lat = 90.0 - 180.0 * (np.arange(h) + 0.5) / h
        band = np.abs(lat) < 60.0
        use = np.ones((h, w), bool) if mask is None else _resize_mask(mask, w, h)
        use_small = _resize_mask(use, *small_size).astype(np.float32)
        denom = max(int(use.sum()), 1)
        for i, frame in reader.frames(step=step):
            grey = cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY)
            lap = cv2.Laplacian(grey, cv2.CV_32F)
            sel = use[band]
            sharp[i] = float(np.var(lap[band][sel])) if sel.any() else 0.0
            hi = frame.max(axis=-1) >= CLIP_HIGH
            lo = frame.max(axis=-1) <= CLIP_LOW
            clip[i] = float(((hi | lo) & use).sum()) / denom
            if rotations is not None:
                g = cv2.resize(grey, small_size, interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
                stabilised.append(stabilise_frame(g, rotations[i]))
                usable.append(stabilise_frame(use_small, rotations[i]) > 0.99)
            if i % 25 == 0:
                report(progress, i, n, "frame quality")
    measured = np.flatnonzero(np.isfinite(sharp))
    if len(measured) == 0:
        raise InputError("no frames could be decoded", video)
    nearest = measured[np.clip(np.searchsorted(measured, np.arange(n)), 0, len(measured) - 1)]
    fill = ~np.isfinite(sharp)
    sharp[fill], clip[fill] = sharp[nearest[fill]], clip[nearest[fill]]
    out = {"sharpness": sharp, "clipped": clip}
    if rotations is not None:
        half = max(1, int(round(OCCLUSION_WINDOW_S * fps / step)))
        occ = np.zeros(n)
        occ[measured] = occluded_fractions(np.stack(stabilised), np.stack(usable), half)
        occ[fill] = occ[nearest[fill]]
        out["occluded"] = occ
    return out


def occluded_fractions(stabilised: np.ndarray, usable: np.ndarray, half_window: int) -> np.ndarray:
    """Share of each stabilised frame that disagrees with the temporal median around it.

    A person walking past or a hand in front of the lens covers part of the environment in a
    few frames only; after stabilisation the static surroundings stay put, so the per-pixel
    median of the neighbouring frames shows them and a frame's transient occluders stand out
    (grey difference > ``OCCLUSION_THRESHOLD`` after matching the frame's exposure to the
    median's). ``stabilised`` (M, h, w) grey in [0, 1], ``usable`` (M, h, w) bool, frames in
    time order; ``half_window`` neighbours on each side. Fewer than 3 frames: no evidence, 0.
    """
    m = len(stabilised)
    out = np.zeros(m)
    if m < 3:
        return out
    stack = np.where(usable, stabilised, np.nan).astype(np.float32)
    for k in range(m):
        a, b = max(0, k - half_window), min(m, k + half_window + 1)
        if b - a < 3:
            continue
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)   # all-NaN pixels (masked everywhere)
            med = np.nanmedian(stack[a:b], axis=0)
        cur = stack[k]
        both = np.isfinite(cur) & np.isfinite(med)
        if both.sum() < 16:
            continue
        ref = float(np.median(med[both]))
        gain = float(np.median(cur[both])) / ref if ref > 1e-3 else 1.0
        gain = gain if np.isfinite(gain) and gain > 0.05 else 1.0
        out[k] = float(np.mean(np.abs(cur[both] / gain - med[both]) > OCCLUSION_THRESHOLD))
    return out


def _resize_mask(mask: np.ndarray, w: int, h: int) -> np.ndarray:
    import cv2

    m = np.asarray(mask)
    if m.shape == (h, w):
        return m.astype(bool)
    return cv2.resize(m.astype(np.uint8) * 255, (w, h), interpolation=cv2.INTER_AREA) >= 128


@dataclass
class ProbeChoice:
    segment: int
    start: int
    stop: int
    frame: int
    score: float


def choose_probe_frames(trajectory: Trajectory, n_segments: int | None = None, sharpness=None,
                        clipped_fraction=None, occluded_fraction=None,
                        spacing: float = DEFAULT_SPACING_M) -> list[ProbeChoice]:
    """One frame per path segment: the sharpest with the fewest clipped/occluded pixels, near the
    segment's middle. Without quality numbers the middle frame of each segment is chosen.

    Score = min(sharpness / segment median, 2) − 4·clipped − 10·occluded − 0.3·|offset from middle| /
    half length. Occlusion weighs most: an occluder's hard edges raise the sharpness, and a
    passer-by in a probe is reflected by every glossy object.
    """
    n = len(trajectory)
    k = default_segments(trajectory, spacing) if n_segments is None else int(n_segments)

    def arr(a, default):
        if a is None:
            return np.full(n, default, np.float64)
        a = np.asarray(a, np.float64).reshape(-1)
        if len(a) != n:
            raise InputError(f"frame quality has {len(a)} entries for {n} poses")
        return np.where(np.isfinite(a), a, default)

    sharp, clip, occ = arr(sharpness, 1.0), arr(clipped_fraction, 0.0), arr(occluded_fraction, 0.0)
    out = []
    for seg, (a, b) in enumerate(segment_bounds(trajectory, k)):
        idx = np.arange(a, b)
        med = float(np.median(sharp[idx]))
        s_norm = sharp[idx] / med if med > 0 else np.ones(len(idx))
        mid = 0.5 * (a + b - 1)
        half = max(0.5 * (b - a), 1.0)
        score = np.minimum(s_norm, 2.0) - 4.0 * clip[idx] - 10.0 * occ[idx] - 0.3 * np.abs(idx - mid) / half
        j = int(np.argmax(score))
        out.append(ProbeChoice(seg, a, b, int(idx[j]), float(score[j])))
    return out


# --------------------------------------------------------------------------------------------
# nadir mask and fill


def nadir_mask(width: int, height: int, nadir_mask_deg: float) -> np.ndarray:
    """(H, W) bool, True inside the cap of ``nadir_mask_deg`` around the image's nadir."""
    if nadir_mask_deg <= 0:
        return np.zeros((height, width), bool)
    d = pixel_grid_bearings(width, height)
    return d[..., 1] < -np.cos(np.deg2rad(nadir_mask_deg))


def fill_hole(img: np.ndarray, hole: np.ndarray, radius_px: float = 5.0) -> np.ndarray:
    """Fill ``hole`` (H, W bool) of an equirect uint8 RGB image from the ring around it.

    The map is turned so the nadir lies at the image centre (a pole cap becomes a round hole,
    no seam, no polar stretching), inpainted by OpenCV Telea there, turned back; only hole pixels
    of the result differ from ``img``.
    """
    import cv2

    a = np.asarray(img)
    hole = np.asarray(hole, bool)
    if not hole.any():
        return a.copy()
    if hole.all():
        raise InputError("the mask covers the whole image: nothing to fill the hole from")
    if a.dtype != np.uint8:
        raise ValueError("fill_hole expects uint8 RGB")
    turned = rotate_equirect(a, NADIR_TO_CENTRE)
    tmask = rotate_equirect(hole.astype(np.float32), NADIR_TO_CENTRE) > 0.01
    tmask = cv2.dilate(tmask.astype(np.uint8), np.ones((3, 3), np.uint8))
    filled = cv2.inpaint(np.ascontiguousarray(turned), tmask, radius_px, cv2.INPAINT_TELEA)
    back = rotate_equirect(filled, NADIR_TO_CENTRE.T)
    out = a.copy()
    out[hole] = back[hole]
    return out


# --------------------------------------------------------------------------------------------
# building probes


def _levelled(trajectory: Trajectory, up) -> tuple[np.ndarray, Trajectory]:
    lev = levelling_rotation(mean_camera_up(trajectory.rotations) if up is None else up)
    return lev, Trajectory(trajectory.timestamps, np.einsum("ij,njk->nik", lev, trajectory.rotations),
                           trajectory.centres @ lev.T)


def _write_probe_exr(path: Path, hdr: np.ndarray) -> None:
    from panocomp.engine.io import write_exr

    write_exr(path, hdr, half=float(hdr.max()) < 60000.0)


def build_probes(video: str | os.PathLike, trajectory: Trajectory, out_dir: str | os.PathLike,
                 n_segments: int | None = None, nadir_mask_deg: float = DEFAULT_NADIR_MASK_DEG,
                 progress: Progress | None = None, up=None, spacing: float = DEFAULT_SPACING_M,
                 probe_width: int = DEFAULT_PROBE_WIDTH, user_mask: np.ndarray | None = None,
                 itm_method: str = "auto", ggx_levels: int = DEFAULT_LEVELS,
                 ggx_base_width: int = DEFAULT_BASE_WIDTH, quality: dict | None = None,
                 metres_per_unit: tuple[float, str] | None = None, response=None) -> dict:
    """Build the probes into ``out_dir``; returns (and writes) the ``probes.json`` document.

    ``trajectory``: camera-to-world poses of the video's frames (SfM world). ``up``: the world up
    in that frame (ground-plane normal …); the probes are in the levelled world ``L·world``
    (``levelling`` in probes.json), positions included. ``user_mask``: camera-frame image,
    True/white = usable, False/black = fill. ``quality``: precomputed :func:`frame_quality`.
    ``metres_per_unit``: (scale, where it comes from), recorded with each probe's ``position_m``.
    ``response``: the footage's camera response (engine.camera_response; None = sRGB).
    """
    from panocomp.engine.video import VideoReader

    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with VideoReader(video) as probe:
        n, fps, w0, h0 = probe.frame_count, probe.fps, probe.width, probe.height
    rots = frame_rotations(trajectory, n, fps, path=video)
    cams = trajectory.centres if len(trajectory) == n else trajectory.interpolate(np.arange(n) / fps).centres
    traj = Trajectory(np.arange(n) / fps, rots, cams)
    lev, ltraj = _levelled(traj, up)
    size = None
    if w0 > probe_width:
        size = (probe_width - probe_width % 2, max(2, int(round(probe_width * h0 / w0))))
    pw, ph = size if size is not None else (w0, h0)
    cam_hole = nadir_mask(pw, ph, nadir_mask_deg)
    if user_mask is not None:
        cam_hole |= ~_resize_mask(np.asarray(user_mask) > 0 if np.asarray(user_mask).dtype != bool
                                  else user_mask, pw, ph)
    if quality is None:
        quality = frame_quality(video, mask=~nadir_mask(QUALITY_WIDTH, QUALITY_WIDTH // 2, nadir_mask_deg),
                                rotations=ltraj.rotations,
                                progress=progress.sub("probe frames") if progress else None)
    choices = choose_probe_frames(ltraj, n_segments, quality["sharpness"], quality["clipped"],
                                  quality.get("occluded"), spacing=spacing)
    probes = []
    itm_used = set()
    with VideoReader(video, size=size) as reader:
        for k, ch in enumerate(choices):
            report(progress, k, len(choices), f"probe {k + 1}/{len(choices)}")
            s_rot = ltraj.rotations[ch.frame]
            raw = reader.read(ch.frame)
            ldr = stabilise_frame(raw, s_rot)
            hole = stabilise_frame(cam_hole.astype(np.float32), s_rot) > 0.5
            if hole.any():
                ldr = fill_hole(ldr, hole)
            hdr, method = probe_hdr(ldr, itm_method, response)
            itm_used.add(method)
            name = f"probe_{k:02d}"
            _write_probe_exr(out / f"{name}.exr", hdr)
            chain = prefilter_ggx(hdr, levels=ggx_levels, base_width=ggx_base_width)
            chain.save(out / f"{name}_ggx.npz")
            sh = project_sh9(chain.mips[0])          # the area-averaged base: same integral, 16× fewer pixels
            probes.append({
                "index": k, "segment": [ch.start, ch.stop], "frame": ch.frame,
                "time_s": ch.frame / fps,
                "position": [float(v) for v in ltraj.centres[ch.frame]],
                **({"position_m": [float(v) * metres_per_unit[0] for v in ltraj.centres[ch.frame]]}
                   if metres_per_unit else {}),
                "rotation_world_from_camera": np.round(s_rot, 12).tolist(),
                "exr": f"{name}.exr", "ggx": f"{name}_ggx.npz",
                "ggx_roughness": [float(r) for r in chain.roughness],
                "ggx_sizes": [[int(m.shape[1]), int(m.shape[0])] for m in chain.mips],
                "sh9": np.round(sh, 9).tolist(),
                "size": [int(hdr.shape[1]), int(hdr.shape[0])],
                "sharpness": float(quality["sharpness"][ch.frame]),
                "clipped_fraction": float(quality["clipped"][ch.frame]),
                "occluded_fraction": float(quality["occluded"][ch.frame]) if "occluded" in quality else None,
                "masked_fraction": float(hole.mean()),
                "itm": method,
            })
    report(progress, len(choices), len(choices), "probes")
    doc = {
        "schema_version": SCHEMA_VERSION,
        "conventions": "docs/conventions.md; maps, positions and SH in the levelled world "
                       "(x_levelled = levelling · x_sfm), y up",
        "levelling": np.round(lev, 12).tolist(),
        "units": "positions in SfM units (trajectory_levelled.tum); position_m = position × metres_per_unit",
        "metres_per_unit": float(metres_per_unit[0]) if metres_per_unit else None,
        "metres_per_unit_source": metres_per_unit[1] if metres_per_unit else None,
        "n_segments": len(choices),
        "nadir_mask_deg": float(nadir_mask_deg),
        "nadir_mask_frame": "camera (the tripod/stick is fixed to the camera body)",
        "user_mask": user_mask is not None,
        "itm": sorted(itm_used),
        "sh9_note": "9×3 RGB coefficients (Y00, Y1-1, Y10, Y11, Y2-2, Y2-1, Y20, Y21, Y22) in the "
                    "bearings' x, y, z; irradiance E(n) = Σ Â_l L_lm Y_lm(n) (lighting.sh)",
        "ggx_note": "probe_XX_ggx.npz: roughness (levels,), mip_k (H_k, W_k, 3) float32, "
                    "prefiltered radiance for GGX α = roughness² (lighting.prefilter)",
        "build_time_s": round(time.perf_counter() - t0, 3),
        "probes": probes,
    }
    from panocomp.engine.atomic import atomic_write_text

    atomic_write_text(out / "probes.json", json.dumps(doc, indent=1) + "\n")
    return doc


# --------------------------------------------------------------------------------------------
# using probes


def load_probes(path: str | os.PathLike) -> dict:
    """probes.json (a folder holding it, or the file)."""
    p = Path(path)
    if p.is_dir():
        p = p / "probes.json"
    try:
        doc = json.loads(p.read_text("utf-8"))
    except FileNotFoundError:
        raise InputError("no probes.json: run `panocomp light PROJECT` first", p) from None
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read probes ({exc})", p) from None
    if not isinstance(doc, dict) or not isinstance(doc.get("probes"), list) or not doc["probes"]:
        raise InputError("probes.json lists no probes", p)
    return doc


def nearest_probe(probes, position) -> dict:
    """The probe (a probes.json entry) whose position is nearest to ``position`` (levelled world).

    ``probes``: a probes.json document, its ``probes`` list, or a path to it.
    """
    if isinstance(probes, (str, os.PathLike)):
        probes = load_probes(probes)
    if isinstance(probes, dict):
        probes = probes["probes"]
    if not probes:
        raise InputError("there are no probes to choose from")
    p = np.asarray(position, np.float64).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise InputError(f"position must be 3 finite numbers, got {position!r}")
    pos = np.array([pr["position"] for pr in probes], np.float64)
    return probes[int(np.argmin(np.linalg.norm(pos - p, axis=1)))]


__all__ = ["probe_hdr", "default_segments", "segment_bounds", "frame_quality",
           "occluded_fractions", "choose_probe_frames", "ProbeChoice", "nadir_mask", "fill_hole", "build_probes",
           "load_probes", "nearest_probe", "NADIR_TO_CENTRE"]
