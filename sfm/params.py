"""Every threshold of the SfM solvers, named and documented in one place."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np


DEFAULT_WORKING_WIDTH = 512
"""Equirect width the track stage decodes and tracks at: the fastest point of the benchmark's
Pareto front (bench/results/sfm.md) that keeps every row ≤ 1 mm, within 6× of decoding;
768 halves the error at about twice the time."""


@dataclass
class TwoViewParams:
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


@dataclass
class KeyframeParams:
    min_parallax_deg: float = 2.5
    """A new keyframe once the median rotation-compensated parallax to the last one exceeds this."""
    max_step: int = 10
    """…or after this many frames (the paper used a fixed step of 5)."""
    min_shared_fraction: float = 0.5
    """…or when fewer than this share of the last keyframe's tracks are still seen."""
    min_shared_tracks: int = 40


@dataclass
class BundleParams:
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
    split_rounds: int = 3
    """Rounds of cutting drifting tracks into consistent pieces and solving again (0 = never)."""
    split_factor: float = 2.5
    """A track is cut where its error exceeds this multiple of the median error …"""
    split_floor_deg: float = 0.15
    """… and at least this (degrees; noise alone never reaches it at working resolution)."""
    max_point_error_deg: float = 1.0
    """Observations with a final error above this are dropped before the last solve."""


@dataclass
class SfmParams:
    two_view: TwoViewParams = field(default_factory=TwoViewParams)
    keyframes: KeyframeParams = field(default_factory=KeyframeParams)
    bundle: BundleParams = field(default_factory=BundleParams)

    def to_dict(self) -> dict:
        return asdict(self)
