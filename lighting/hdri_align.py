"""A user's HDR panorama turned and scaled onto the video: rotation by a coarse-to-fine search
over the gradients of log luminance, exposure by the median ratio of the well-exposed pixels.

The user shot a real HDRI where the video was shot; it knows the light that the 8-bit video clips
(the sun, lamps), but it is in its own heading (and maybe tilt) and its own units. What the two
share is where the edges are — the skyline, window frames, the horizon — more than what colour
or brightness they have, so the search compares **gradient magnitudes of log luminance** (an
exposure changes log luminance by a constant, which no gradient sees; the HDRI is first put
into the frame's range — scaled to the frame's median, clipped at the clip level and at the dark
floor — so that both see the same clipped and black parts). Equirect maps of 64, 128, 256 (and
512) pixels wide; gradients on the sphere (the east–west difference over cos latitude); the
score is the solid-angle-weighted normalised cross-correlation (NCC) over the usable pixels of
all the frames given (the nadir hole of a probe frame weighs 0).

Search (rotation ``R``: the aligned map shows at bearing d the HDRI at ``R · d``; ``R = T · R_y(ψ)``
with a tilt ``T`` = pitch and roll ≤ ``MAX_TILT_DEG``):

1. 64 px: every tilt on a ``COARSE_TILT_DEG`` grid × every yaw (a yaw is a column shift there);
2. the ``KEEP`` best distinct candidates refined by pattern search on (yaw, pitch, roll) at 128 px,
   the step halved from one pixel to half a pixel; the best goes on to 256 (512) px.

The residual is 1 − NCC at the finest level. Failure (:class:`InputError`, naming the file): NCC
below ``MIN_NCC``, or a rotation at least ``DISTINCT_DEG`` away that scores within
``MIN_MARGIN`` of the best (two headings explain the frames equally: a symmetric room, a frame
of fog). Exposure: ``scale`` = exp(weighted median of log(Y_frame / Y_hdri)) over usable pixels
of the frame between ``WELL_EXPOSED`` (both maps then in the frame's linear units, clip level 1).
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from panocomp.engine.colour import LUMA
from panocomp.engine.errors import InputError
from panocomp.engine.geometry import rotate_equirect, rotation_from_rotvec, row_solid_angles

LEVELS = (64, 128, 256, 512)
MAX_TILT_DEG = 15.0
COARSE_TILT_DEG = 5.0
KEEP = 4
MIN_NCC = 0.3
MIN_MARGIN = 0.03
DISTINCT_DEG = 15.0
DARK_FLOOR = 2e-3             # linear luminance below which the LDR says nothing (code ~ 10)
WELL_EXPOSED = (0.01, 0.8)    # linear luminance range whose ratio sets the exposure


@dataclass
class Alignment:
    """The HDRI's rotation into the frames' world and its scale to their exposure."""
    rotation: np.ndarray                   # aligned(d) = hdri(rotation · d)
    yaw_deg: float
    pitch_deg: float
    roll_deg: float
    ncc: float                             # at the finest level, all frames together
    residual: float                        # 1 − ncc
    margin: float                          # ncc − that of the best rotation ≥ DISTINCT_DEG away
    scales: list[float] = field(default_factory=list)        # per frame: frame units / HDRI units
    photometric_rms: list[float] = field(default_factory=list)  # per frame: rms log-luminance misfit

    def to_dict(self) -> dict:
        return {"rotation": np.round(self.rotation, 9).tolist(), "yaw_deg": round(self.yaw_deg, 3),
                "pitch_deg": round(self.pitch_deg, 3), "roll_deg": round(self.roll_deg, 3),
                "ncc": round(self.ncc, 4), "residual": round(self.residual, 4),
                "margin": round(self.margin, 4), "scales": [float(s) for s in self.scales],
                "photometric_rms_log": [round(float(r), 4) for r in self.photometric_rms]}


def tilt_yaw_rotation(yaw_deg: float, pitch_deg: float, roll_deg: float) -> np.ndarray:
    """``T · R_y(ψ)``: the tilt (pitch about x, then roll about z) after the yaw about up (+y)."""
    ry = rotation_from_rotvec([0.0, np.deg2rad(yaw_deg), 0.0])
    rx = rotation_from_rotvec([np.deg2rad(pitch_deg), 0.0, 0.0])
    rz = rotation_from_rotvec([0.0, 0.0, np.deg2rad(roll_deg)])
    return rz @ rx @ ry


# --------------------------------------------------------------------------------------------
# features


def _luminance(img: np.ndarray) -> np.ndarray:
    a = np.asarray(img)
    if a.dtype == np.uint8:
        from panocomp.lighting.itm.features import linearise

        a = linearise(a)
    return np.maximum(np.asarray(a, np.float64)[..., :3] @ LUMA, 0.0)


def _shrink(y: np.ndarray, width: int) -> np.ndarray:
    """Solid-angle-weighted area average of a scalar map to (width/2, width)."""
    from panocomp.lighting.hdr_metrics import downsample_env

    return downsample_env(np.repeat(y[..., None].astype(np.float32), 3, axis=-1), width)[..., 0].astype(np.float64)


def gradient_magnitude(log_y: np.ndarray) -> np.ndarray:
    """|∇ log Y| on the sphere (per radian), central differences, seam-wrapped, cos φ ≥ 0.1."""
    h, w = log_y.shape
    lat = 0.5 * np.pi - np.pi * (np.arange(h) + 0.5) / h
    up = np.concatenate([log_y[:1], log_y[:-1]], axis=0)
    down = np.concatenate([log_y[1:], log_y[-1:]], axis=0)
    d_lat = (up - down) / (2.0 * np.pi / h)
    d_lon = (np.roll(log_y, -1, axis=1) - np.roll(log_y, 1, axis=1)) / (4.0 * np.pi / w)
    d_lon /= np.maximum(np.cos(lat), 0.1)[:, None]
    return np.hypot(d_lat, d_lon)


def _frame_features(y: np.ndarray, usable: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
    """(gradient magnitude, weight) of one frame at ``width``."""
    small = _shrink(np.clip(y, DARK_FLOOR, 1.0), width)
    g = gradient_magnitude(np.log(small))
    use = _shrink(usable.astype(np.float64), width) > 0.999
    # a gradient next to the hole is the hole's edge, not the scene's
    use &= np.roll(use, 1, 0) & np.roll(use, -1, 0) & np.roll(use, 1, 1) & np.roll(use, -1, 1)
    h = small.shape[0]
    wgt = row_solid_angles(width, h)[:, None] * use
    return g, wgt


def _ncc(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> float:
    sw = w.sum()
    if sw <= 0:
        return 0.0
    ma, mb = (w * a).sum() / sw, (w * b).sum() / sw
    da, db = a - ma, b - mb
    den = np.sqrt((w * da * da).sum() * (w * db * db).sum())
    return float((w * da * db).sum() / den) if den > 0 else 0.0


def _weighted_median(v: np.ndarray, w: np.ndarray) -> float:
    o = np.argsort(v)
    c = np.cumsum(w[o])
    return float(v[o][min(int(np.searchsorted(c, 0.5 * c[-1])), len(v) - 1)])


# --------------------------------------------------------------------------------------------
# search


class _Problem:
    """Per level: the frames' features and the HDRI's gradient magnitude in its own frame."""

    def __init__(self, hdri_y: np.ndarray, frames_y: list[np.ndarray], usable: list[np.ndarray],
                 levels: tuple[int, ...]):
        self.levels = levels
        sa_h = row_solid_angles(hdri_y.shape[1], hdri_y.shape[0])[:, None] * np.ones_like(hdri_y)
        med_h = _weighted_median(hdri_y.ravel(), sa_h.ravel())
        self.frames, self.hdri = {}, {}
        for w in levels:
            self.frames[w] = [_frame_features(y, u, w) for y, u in zip(frames_y, usable)]
        self.hdri_by_frame = []
        for y, u in zip(frames_y, usable):
            sa = row_solid_angles(y.shape[1], y.shape[0])[:, None] * np.ones_like(y)
            med_f = _weighted_median(y[u].ravel(), sa[u].ravel())
            scale = med_f / med_h if med_h > 0 and med_f > 0 else 1.0
            clipped = np.clip(hdri_y * scale, DARK_FLOOR, 1.0)       # in the frame's range
            self.hdri_by_frame.append({w: gradient_magnitude(np.log(_shrink(clipped, w))) for w in levels})

    def score(self, level: int, rot: np.ndarray) -> float:
        num = 0.0
        for (g, wgt), hd in zip(self.frames[level], self.hdri_by_frame):
            num += _ncc(g, rotate_equirect(hd[level], rot), wgt)
        return num / len(self.frames[level])

    def coarse(self) -> list[tuple[float, tuple[float, float, float]]]:
        """(score, (yaw, pitch, roll)) of every tilt × yaw shift at the coarsest level."""
        w = self.levels[0]
        tilts = np.arange(-MAX_TILT_DEG, MAX_TILT_DEG + 1e-9, COARSE_TILT_DEG)
        out = []
        for pitch in tilts:
            for roll in tilts:
                t = tilt_yaw_rotation(0.0, pitch, roll)
                rolled = [rotate_equirect(hd[w], t) for hd in self.hdri_by_frame]
                for s in range(w):
                    # R = T · R_y(ψ): the aligned map is rotate(H, T) sampled at R_y(ψ)·d, a column
                    # shift by s columns for ψ = −360° · s / w
                    sc = np.mean([_ncc(g, np.roll(b, -s, axis=1), wgt)
                                  for (g, wgt), b in zip(self.frames[w], rolled)])
                    out.append((float(sc), (-360.0 * s / w, float(pitch), float(roll))))
        return out

    def refine(self, level: int, start: tuple[float, float, float], step: float,
               min_step: float) -> tuple[float, tuple[float, float, float]]:
        best = np.array(start, float)
        best_s = self.score(level, tilt_yaw_rotation(*best))
        while step >= min_step:
            improved = False
            for axis in range(3):
                for sign in (1.0, -1.0):
                    cand = best.copy()
                    cand[axis] += sign * step
                    if axis and abs(cand[axis]) > MAX_TILT_DEG + step:
                        continue
                    s = self.score(level, tilt_yaw_rotation(*cand))
                    if s > best_s + 1e-9:
                        best, best_s, improved = cand, s, True
            if not improved:
                step *= 0.5
        return best_s, (float(best[0]), float(best[1]), float(best[2]))


def _angle_between(a: tuple, b: tuple) -> float:
    from panocomp.engine.geometry import rotation_angle

    return float(np.degrees(rotation_angle(tilt_yaw_rotation(*a).T @ tilt_yaw_rotation(*b))))


def align_hdri(hdri: np.ndarray, frames: list[np.ndarray], usable: list[np.ndarray] | None = None,
               path: str | os.PathLike | None = None) -> Alignment:
    """Rotation and exposure of ``hdri`` (linear float (H, W, 3)) onto ``frames`` (8-bit or linear
    equirect frames in one world frame, e.g. the stabilised probe frames); ``usable`` (bool per
    frame pixel, True = usable). InputError (naming ``path``) when the alignment fails."""
    hdri = np.asarray(hdri, np.float64)
    if hdri.ndim != 3 or hdri.shape[2] < 3 or not np.all(np.isfinite(hdri)) or hdri.max() <= 0:
        raise InputError("the HDRI is not a finite, non-black RGB panorama", path)
    if not frames:
        raise InputError("no video frame to align the HDRI to", path)
    hy = _luminance(hdri)
    fys = [_luminance(f) for f in frames]
    uses = [np.ones(y.shape, bool) if usable is None else np.asarray(u, bool) for y, u in
            zip(fys, usable if usable is not None else [None] * len(fys))]
    width = min(min(y.shape[1] for y in fys), hy.shape[1])
    levels = tuple(w for w in LEVELS if w <= max(width, LEVELS[1])) or LEVELS[:2]
    prob = _Problem(hy, fys, uses, levels)
    coarse = sorted(prob.coarse(), key=lambda c: -c[0])
    seeds: list[tuple[float, tuple]] = []
    for sc, rot in coarse:
        if all(_angle_between(rot, r) >= DISTINCT_DEG for _, r in seeds):
            seeds.append((sc, rot))
        if len(seeds) >= KEEP:
            break
    w1 = levels[1]
    refined = [prob.refine(w1, rot, 360.0 / w1, 180.0 / w1) for _, rot in seeds]
    refined.sort(key=lambda c: -c[0])
    best_s, best = refined[0]
    rivals = [s for s, r in refined[1:] if _angle_between(r, best) >= DISTINCT_DEG]
    for w in levels[2:]:
        best_s, best = prob.refine(w, best, 360.0 / w, 180.0 / w)
    margin = best_s - max(rivals) if rivals else best_s
    name = "" if path is None else os.fspath(path)
    if best_s < MIN_NCC:
        raise InputError(f"the HDRI does not match the video (edge correlation {best_s:.2f} < {MIN_NCC}): "
                         "is it of this place, and the right way up?", name or None)
    if margin < MIN_MARGIN:
        raise InputError(f"the HDRI's heading is ambiguous (two rotations {DISTINCT_DEG:g}° apart match "
                         f"the video within {margin:.3f}): give frames with more structure, or rotate "
                         "the HDRI yourself", name or None)
    rot = tilt_yaw_rotation(*best)
    turned: dict[tuple[int, int], np.ndarray] = {}
    scales, rms = [], []
    for y, u in zip(fys, uses):
        size = (y.shape[1], y.shape[0])
        if size not in turned:
            turned[size] = rotate_equirect(hy.astype(np.float32), rot, size).astype(np.float64)
        s, r = exposure_scale(turned[size], y, u, name or None)
        scales.append(s)
        rms.append(r)
    return Alignment(rot, best[0], best[1], best[2], best_s, 1.0 - best_s, margin, scales, rms)


def exposure_scale(aligned_y: np.ndarray, frame_y: np.ndarray, usable: np.ndarray,
                   path=None) -> tuple[float, float]:
    """(scale, rms log misfit): frame luminance ≈ scale × aligned HDRI luminance over the usable,
    well-exposed pixels of the frame (a weighted median of the log ratio)."""
    h, w = frame_y.shape
    sa = np.broadcast_to(row_solid_angles(w, h)[:, None], (h, w))
    ok = usable & (frame_y > WELL_EXPOSED[0]) & (frame_y < WELL_EXPOSED[1]) & (aligned_y > 0)
    if ok.sum() < 16:
        raise InputError("too few well-exposed pixels in the video frame to scale the HDRI's exposure", path)
    d = np.log(frame_y[ok]) - np.log(aligned_y[ok])
    m = _weighted_median(d, sa[ok])
    rms = float(np.sqrt(np.average((d - m) ** 2, weights=sa[ok])))
    return float(np.exp(m)), rms


def aligned_hdri(hdri: np.ndarray, alignment: Alignment, size: tuple[int, int], frame: int = 0) -> np.ndarray:
    """The HDRI turned into the frames' world at ``size`` (W, H), in frame ``frame``'s units."""
    out = rotate_equirect(np.asarray(hdri, np.float32)[..., :3], alignment.rotation, size)
    return np.maximum(out * np.float32(alignment.scales[frame]), 0.0).astype(np.float32)
