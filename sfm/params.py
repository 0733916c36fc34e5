"""Every threshold of the tracker and the SfM solvers, named, documented and validated in one place.

The parameters are pydantic models: a value is checked when it is given (constructor, ``from_dict``
or assignment, e.g. ``--features`` on the command line), and a bad one raises ``InputError`` naming
its field. ``to_dict()`` is the plain dict the track stage's cache key and report are made of.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, model_validator
from pydantic_core import PydanticCustomError

from panocomp.engine.errors import InputError
from panocomp.engine.schema import error_line

DEFAULT_WORKING_WIDTH = 640
"""Equirect width the track stage decodes and tracks at. Chosen by leave-one-seed-out over 20
varied synthetic scenes (bench/sfm_seeds.py, bench/results/sfm.md, issue 18): 640 beat 512 (with
800 or 1600 features) in 19 of 20 folds (held-out median 0.82 mm vs 0.94 mm at 512); on 1920×960
footage it costs about 1.3× the time of 512."""


class Parameters(BaseModel):
    """A set of parameters: unknown names and out-of-range values are refused with the field path."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, use_attribute_docstrings=True)
    label: ClassVar[str] = "parameters"
    """How messages name this set ("tracking parameters: lk_win_size: …")."""

    def __init__(self, **values: Any) -> None:
        try:
            super().__init__(**values)
        except ValidationError as exc:
            raise self._input_error(exc) from None

    def __setattr__(self, name: str, value: Any) -> None:
        before = self.__dict__.get(name)
        try:
            super().__setattr__(name, value)
        except ValidationError as exc:
            # a cross-field check fails after the value was stored: the set stays as it was
            if name in type(self).model_fields:
                self.__dict__[name] = before
            raise self._input_error(exc) from None

    @classmethod
    def _input_error(cls, exc: ValidationError) -> InputError:
        return InputError(f"{cls.label}: {error_line(exc)}")

    def to_dict(self) -> dict:
        return self.model_dump()

    @classmethod
    def from_dict(cls, values: dict):
        return cls(**values)


def _odd(value: int) -> int:
    if value % 2 != 1:
        raise PydanticCustomError("odd", "must be odd")
    return value


OddWindow = Annotated[int, Field(ge=5), AfterValidator(_odd)]
"""A KLT window side: odd (a centre pixel) and at least 5 pixels."""


# --------------------------------------------------------------------------------------------
# tracking (sfm.tracking)
# --------------------------------------------------------------------------------------------

class TrackingParams(Parameters):
    """Every threshold of the tracker. Pixel values are in working-resolution pixels."""

    label: ClassVar[str] = "tracking parameters"

    # --- detection (Shi–Tomasi) ---
    max_features: int = Field(800, ge=1)
    """Target number of live features at ``reference_width`` × ``reference_width/2``; scaled with the
    image area when ``scale_features_with_area`` (3200 at 2048×1024, 200 at the default 512×256)."""
    reference_width: int = Field(1024, ge=1)
    scale_features_with_area: bool = True
    quality_level: float = Field(0.01, gt=0.0, lt=1.0)
    """Shi–Tomasi: corners weaker than this fraction of the strongest one (per region) are ignored."""
    min_distance_px: float = Field(8.0, ge=0.0)
    """Minimum distance between detected corners, and radius of the disc around every live point
    in which no new corner is detected."""
    block_size: int = Field(7, ge=3)
    """Shi–Tomasi neighbourhood (pixels) of the gradient covariance."""
    replenish_every: int = Field(5, ge=1)
    """Detect new features every this many frames ..."""
    replenish_below: float = Field(0.8, ge=0.0, le=1.0)
    """... or at once when the live count falls below this fraction of ``max_features``."""
    min_new_features: int = Field(1, ge=1)
    """A region is only searched when it lacks at least this many features."""

    # --- KLT ---
    lk_win_size: OddWindow = 9
    """Frame-to-frame and forward–backward KLT window side (pixels, odd)."""
    lk_levels: int = Field(3, ge=0, le=6)
    """KLT pyramid levels above the base (OpenCV ``maxLevel``); the seam padding is
    ``lk_win_size · 2^lk_levels`` columns on each side."""
    lk_max_iterations: int = Field(30, ge=1)
    lk_epsilon: float = Field(0.01, gt=0.0)
    lk_min_eigen: float = 1e-4
    """OpenCV ``minEigThreshold``: textureless windows fail (status 0)."""
    lk_max_error: float = Field(25.0, gt=0.0)
    """End a track when KLT's mean absolute grey difference over the window exceeds this (0–255)."""
    fb_max_error_px: float = Field(2.0, gt=0.0)
    """Forward–backward check: end the track when tracking back to the previous frame misses the
    previous position by more than this (the paper's 2 px)."""
    cut_fraction: float = Field(0.7, gt=0.0, le=1.0)
    """When more than this fraction of (at least ``cut_min_tracks``) live tracks fails in one
    step, the step is a cut (new shot, corrupt frame): all tracks end there, and the backward pass
    does not extend across it. (On a cut a few percent of points find a coincidental match that
    passes the forward–backward check.)"""
    cut_min_tracks: int = Field(20, ge=1)
    reacquire: bool = True
    """After a cut, look for the features live before it in each of the next ``reacquire_max_gap``
    frames (KLT from the last good frame, verified by one relative pose); those found continue
    their tracks, joining the pieces (sfm.reacquire). A cut to another scene stays a cut."""
    reacquire_max_gap: int = Field(60, ge=1)
    reacquire_win_size: OddWindow = 15
    reacquire_min_points: int = Field(20, ge=8)
    reacquire_min_fraction: float = Field(0.2, gt=0.0, le=1.0)
    """Share of the suspended features that must be found and consistent for a revival."""

    # --- templates ---
    max_template_age: int = Field(30, ge=1)
    """Re-anchor a feature's template (to its current position) after this many frames."""
    anchor_every: int = Field(5, ge=1)
    """Templates are (re-)anchored only on every this-many-th frame (and on detection frames);
    points that need a new template continue frame to frame until then. Bounds the anchor
    images alive (≈ 2·max_template_age / anchor_every) and so the per-frame cost of resampling
    templates from them; accuracy is practically the same as re-anchoring at once."""
    warp_templates: bool = True
    """Resample each template through the local affine map predicted by the estimated camera
    rotation between its anchor frame and the current frame (rotating / distorting patches near
    the poles and under pitch/roll otherwise bias translation-only KLT by ~0.1 px per degree)."""
    rotation_prior: bool = True
    """Start KLT from where the estimated inter-frame camera rotation (constant angular velocity
    forward; the forward estimate in the backward pass) moves each point."""
    template_win_size: OddWindow = 13
    """KLT window side of the refinement against the template (pixels, odd)."""
    template_gain: bool = True
    """Compensate gain (contrast) and bias between template and current patch (exposure) ..."""
    template_gain_min: float = Field(0.1, ge=0.0)
    """... when contrast differs by more than this fraction or the mean by more than this
    fraction of 255 (matching the statistics of two windows that are not exactly aligned adds
    noise of its own)."""
    template_affine: bool = True
    """Also estimate each template's residual affine deformation, i.e. what the rotation does not
    predict: perspective change under camera translation (one vectorised inverse-compositional
    Gauss–Newton step per update, the estimate carried over between frames). On the engine.synth
    room with the camera walking 0.9 m/s it halves the tracks' triangulation residuals (median
    0.43 → 0.20 px, p90 1.6 → 1.0 px at 1024×512); off saves ~10 % time."""
    affine_every: int = Field(1, ge=1)
    """With ``template_affine``: update the deformation of each point every this many frames
    (round robin over the points). Every frame by default: under fast translation the
    deformation changes from frame to frame, and a template matched through a warp a few frames
    old slides along the image structure (circle 1920×60, a full turn in 2 s: tracks'
    triangulation residual from the true poses 0.66 → 0.20 px median; 3 frames: 0.43 px)."""
    template_max_deform: float = Field(2.0, gt=0.0)
    """With ``template_affine``: re-anchor when the estimated deformation exceeds this (entries
    of A − I). A bound on what an affine model of the patch can mean, not a limit on motion: a
    template re-anchored at 0.3 gave 0.31 px residual on the fast circle, at 2.0 0.20 px."""
    template_max_shift_px: float = Field(1.5, gt=0.0)
    """When template refinement and frame-to-frame prediction disagree by more than this, the
    appearance changed too much: keep the prediction and re-anchor the template."""
    template_max_error: float = Field(25.0, gt=0.0)
    """Same, when the template's KLT error exceeds this (0–255 mean absolute difference)."""

    # --- full-resolution refinement (sfm.full_resolution) ---
    full_res: bool = False
    """Refine the tracked observations at the video's own size when it is larger than the
    working size (decoded once at full size; tracking stays at the working width): each track's
    reference patch matched on the sphere's tangent planes through the camera rotation and an
    affine deformation fitted with the position (sfm.full_resolution,
    tests/test_sfm_full_resolution.py). On the 7 clips at 1920 of bench/results/sfm_fullres.md it
    lowers the error on 6 (mean 0.560 → 0.392 mm, worst 1.221 → 0.649; a blurred tumble 0.358 →
    0.516) at 1.2–2.0× decode for the refinement, the whole run 5.1–8.1× decode against the
    ≤ 6× target (defaults 3.7–5.7×): off by default (issue 18)."""
    full_res_budget_mb: float = Field(1200.0, gt=0.0)
    """Full-size grey frames kept for it: every frame while they fit, else every k-th."""
    full_res_win_size: OddWindow = 21
    """KLT window side at the video's resolution (pixels, odd)."""
    full_res_anchor_age: int = Field(60, ge=1)
    """A track's full-resolution reference patch is re-anchored after this many frames."""
    full_res_max_shift_px: float = Field(1.0, gt=0.0)
    """A refinement moving further than this (working pixels) from its predicted position (the
    tracker's position plus the track's last refined offset) is refused."""
    full_res_max_offset_px: float = Field(1.0, gt=0.0)
    """... or further than this (working pixels) from the tracker's own position: the refinement
    corrects the tracker's sub-pixel error; it must not walk away from it (its reference chain
    re-anchored many times would)."""
    full_res_max_latitude_deg: float = Field(75.0, gt=0.0, le=85.0)
    """Observations beyond this |latitude| are not refined (a window's columns spread as
    1/cos(latitude) there); they are shifted by their track's refined offsets. 75° measured
    against 60°: mean over 7 clips 0.394 vs 0.438 mm (the harness of sfm_fullres.md)."""
    full_res_iterations: int = Field(3, ge=1)
    """Gauss–Newton iterations of the affine fit (position and deformation together), at most
    (3 against 4 with the prior below: 7-clip harness mean 0.343 vs 0.348 mm)."""
    full_res_tolerance_px: float = Field(0.02, ge=0.0)
    """A point's fit stops once an iteration moves it by less than this (full-size pixels; 0:
    every point runs every iteration). 0.02 against 0.01 on the 7 clips of
    bench/results/sfm_fullres.md (harness, with 6 damped iterations then): mean 0.376 vs 0.382
    mm, 3.8 vs 4.6 patches sampled a fit (6 without)."""
    full_res_deform_damping: float = Field(0.1, ge=0.0)
    """Weight of the prior that holds the deformation to the one carried from the previous frame
    (a share of its terms' mean curvature; a Tikhonov term, so the fit converges in a few steps).
    0.1 against 0.03 / 1.0 (7-clip harness: mean 0.343 / 0.369 mm; circle residual 0.143 /
    0.134 / 0.236 px); the first version damped each step by 1.0 instead, over 6 iterations
    (mean 0.376 mm, 26 % more time)."""
    full_res_min_correlation: float = Field(0.8, ge=-1.0, le=1.0)
    """A fit whose patch correlates less than this with the reference patch is refused."""
    full_res_max_deform: float = Field(0.5, gt=0.0)
    """Re-anchor a track's reference when its deformation exceeds this (entries of A − I)."""

    # --- poles ---
    pole_latitude_deg: float = Field(50.0, gt=0.0, le=90.0)
    """Points above this |latitude| are tracked (and detected) in the 90°-rotated copy."""
    pole_hysteresis_deg: float = Field(10.0, ge=0.0)
    """A point in the rotated copy returns to the frame only below ``pole_latitude_deg`` minus this."""

    # --- termination, output ---
    border_px: float = Field(2.0, ge=0.0)
    """End a track whose position comes this close to the top or bottom row of the image it is
    tracked in (left/right wrap; with the pole copy this practically never triggers)."""
    min_track_length: int = Field(2, ge=1)
    """Tracks with fewer observations are dropped from the result."""
    backward_pass: bool = True
    """Run the backward pass that extends tracks before the frame they were detected in."""
    duplicate_distance_px: float | None = Field(None, ge=0.0)
    """Backward pass: stop extending a track within this distance (pixels at the equator, as an
    angle) of another track's observation; ``None`` = ``min_distance_px``."""

    @model_validator(mode="after")
    def _hysteresis_below_the_pole_latitude(self) -> "TrackingParams":
        if self.pole_hysteresis_deg >= self.pole_latitude_deg:
            raise PydanticCustomError("hysteresis", "pole_hysteresis_deg must be below pole_latitude_deg")
        return self

    @property
    def margin_px(self) -> int:
        """Seam padding on each side: the KLT window at the coarsest pyramid level."""
        return int(self.lk_win_size * 2 ** self.lk_levels)

    def features_for(self, width: int, height: int) -> int:
        """``max_features`` at this working size."""
        if not self.scale_features_with_area:
            return int(self.max_features)
        ref = float(self.reference_width) * (self.reference_width / 2.0)
        return max(1, int(round(self.max_features * width * height / ref)))


# --------------------------------------------------------------------------------------------
# structure from motion (sfm.two_view, sfm.reconstruct, sfm.bundle)
# --------------------------------------------------------------------------------------------

class TwoViewParams(Parameters):
    label: ClassVar[str] = "two-view parameters"

    ransac_threshold_deg: float = 0.3
    """Angular distance of a bearing to its epipolar great circle that still counts as inlier."""
    ransac_iterations: int = 400
    ransac_confidence: float = 0.9999
    min_inliers: int = 30
    max_eps_e: float = 0.5
    """The paper's cull: a triangulated point with chord error ε_e > 0.5 is on the wrong side."""
    rotation_only_parallax_deg: float = 0.15
    """Median rotation-compensated parallax below this: no measurable translation (rotation only)."""
    seed: int = 0

    @property
    def threshold_rad(self) -> float:
        return float(np.deg2rad(self.ransac_threshold_deg))


class KeyframeParams(Parameters):
    label: ClassVar[str] = "keyframe parameters"

    min_parallax_deg: float = 2.5
    """A new keyframe once the median rotation-compensated parallax to the last one exceeds this."""
    max_step: int = 10
    """…or after this many frames (the paper used a fixed step of 5)."""
    min_shared_fraction: float = 0.5
    """…or when fewer than this share of the last keyframe's tracks are still seen."""
    min_shared_tracks: int = 40


class BundleParams(Parameters):
    label: ClassVar[str] = "bundle adjustment parameters"

    huber_deg: float = 0.1
    """Huber threshold on the tangential error (degrees, as an angle on the sphere)."""
    max_iterations: int = 30
    relative_tolerance: float = 1e-4
    """Stop once an accepted step lowers the cost by less than this fraction (1e-6 took twice the
    iterations for < 1 µm on the benchmark, bench/results/sfm.md)."""
    incremental_iterations: int = 4
    """LM iterations of the drift-stopping keyframe BAs while the path is built."""
    dense_step: int = 0
    """Second pass: jointly adjust points and every this-many-th frame (plus keyframes), then
    refine the remaining frames' poses against that structure. 1 = all frames (slowest), 0 = none
    (keyframe structure only)."""
    pose_iterations: int = 8
    """Gauss–Newton steps of the second pass (per-frame pose refinement)."""
    min_observations: int = 2
    split_rounds: int = 1
    """Rounds of cutting drifting tracks into consistent pieces and solving again (0 = never).
    One round, chosen by leave-one-seed-out over 20 varied scenes (issue 18, bench/sfm_seeds.py):
    the lowest mean error of the configurations tried at a third of the time of three rounds
    (three: a lower median but long tracks cut into more pieces, the loop's ends worse)."""
    presplit_iterations: int = Field(2, ge=0)
    """LM iterations (in two robust rounds) of the keyframe BA before the first split, whose only
    uses are deciding that split and warm-starting the full solve after it; 0 = a full solve.
    2, chosen by leave-one-seed-out over the 20 varied scenes (20 of 20 folds): 29 % less SfM CPU
    and a lower mean, median and worst error (1.021 / 0.974 / 2.236 → 0.982 / 0.954 / 2.157 mm);
    which tracks are cut moves single clips by ±10 % either way (s10 +7 %, s14 +10 %, circle
    1920×60 +3 %; bench/results/sfm_solve_ab.json, issue 18 fourth pass)."""
    split_factor: float = 2.5
    """A track is cut where its error exceeds this multiple of the median error …"""
    split_floor_deg: float = 0.15
    """… and at least this (degrees; noise alone never reaches it at working resolution)."""
    max_point_error_deg: float = 1.0
    """Observations with a final error above this are dropped before the last solve."""
    robust_min_dropped: float = Field(0.0, ge=0.0, le=1.0)
    """A robust BA round (sfm.bundle.robust_bundle_adjust) that leaves out fewer than this share
    of its observations is the last one (0 = rounds until nothing changes). 0.01 saves 4–21 % of
    the SfM's CPU time on the 1920 benchmark clips but raises their error by 2–5 % (and ties over
    20 varied seeds, bench/results/sfm.md, issue 18): off by default."""


class LoopClosureParams(Parameters):
    """Re-identifying features across time (sfm.loop_closure): loop closure and re-localisation."""

    label: ClassVar[str] = "loop closure parameters"

    enabled: bool = True
    descriptor: Literal["orb", "sift"] = "orb"
    """Upright descriptors at the tracked positions: SIFT (distinctive on fine, self-similar
    texture) or ORB (binary, cheaper)."""
    sample_every: int = Field(5, ge=1)
    """Descriptors of the tracked features on every this-many-th frame (and around each break)."""
    patch_px: int = Field(23, ge=7)
    """ORB patch side (working pixels); upright descriptors (revisits keep the camera roughly level)."""
    max_latitude_deg: float = Field(60.0, gt=0.0, le=90.0)
    """Features nearer the poles are not described (the equirect stretches them)."""
    max_distance: int = Field(48, ge=1, le=256)
    """Largest Hamming distance of an accepted ORB match (of 256 bits)."""
    max_distance_sift: float = Field(250.0, gt=0.0)
    """Largest L2 distance of an accepted SIFT match (descriptors of norm 512)."""
    ratio: float = Field(0.8, gt=0.0, le=1.0)
    """Lowe's ratio test against the best match of another track."""
    min_inliers: int = Field(20, ge=8)
    """A frame pair is accepted only with this many matches consistent with one relative pose …"""
    min_inlier_ratio: float = Field(0.3, gt=0.0, le=1.0)
    """… making up at least this share of its descriptor matches."""
    loop_gap_frames: int = Field(60, ge=1)
    """A verified pair this many frames apart is reported as a loop closure (nearer: re-found tracks)."""
    min_join_tracks: int = Field(20, ge=8)
    """After a tracking break, join the next piece to an earlier keyframe sharing this many tracks."""


class SfmParams(Parameters):
    label: ClassVar[str] = "sfm parameters"

    two_view: TwoViewParams = Field(default_factory=TwoViewParams)
    keyframes: KeyframeParams = Field(default_factory=KeyframeParams)
    bundle: BundleParams = Field(default_factory=BundleParams)
    loop: LoopClosureParams = Field(default_factory=LoopClosureParams)
    keyframe_points: bool = True
    """Also triangulate many structure-only corners between consecutive keyframes from the final
    poses (sfm.densify.keyframe_pair_points): points for the editor's overlay, the ground plane
    and the probes, at no per-frame cost; the poses do not use them."""


@dataclass
class TrackOptions:
    """What `panocomp track` runs with (kept here, with the parameters, so that reading a
    project's stage keys does not import the tracker and its solvers)."""

    working_width: int | None = DEFAULT_WORKING_WIDTH
    """Decode at this width (height follows the video's aspect); None = full size."""
    camera_height: float | None = None
    """Metres from the camera to the ground plane; scales the result to metres."""
    nadir_mask_deg: float = 0.0
    """Ignore features within this angle of the nadir (the operator, a tripod)."""
    mask_path: str | None = None
    """Image of the frame's size or aspect: white = usable, black = ignored."""
    start: int = 0
    stop: int | None = None
    force: bool = False
    tracking: TrackingParams = field(default_factory=TrackingParams)
    sfm: SfmParams = field(default_factory=SfmParams)
