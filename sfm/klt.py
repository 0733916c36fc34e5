"""OpenCV's pyramidal Lucas–Kanade (KLT) with the tracker's termination and texture thresholds."""
from __future__ import annotations

import cv2
import numpy as np

from .params import TrackingParams


class Klt:
    """``klt(prev, nxt, pts, start, levels, window)`` → positions in ``nxt``, status, error.

    Points are OpenCV pixel coordinates (float32, (N, 2)); KLT starts from ``start`` (the
    prediction) instead of ``pts``."""

    def __init__(self, params: TrackingParams):
        self.criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, params.lk_max_iterations,
                         params.lk_epsilon)
        self.min_eigen = params.lk_min_eigen

    def __call__(self, prev: np.ndarray, nxt: np.ndarray, pts, start, levels: int,
                 window: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        out, st, err = cv2.calcOpticalFlowPyrLK(
            prev, nxt, np.ascontiguousarray(pts, np.float32),
            np.array(start, np.float32),  # a copy: OpenCV writes the result into it
            winSize=window, maxLevel=levels, criteria=self.criteria,
            flags=cv2.OPTFLOW_USE_INITIAL_FLOW, minEigThreshold=self.min_eigen)
        return out.reshape(-1, 2), st.reshape(-1).astype(bool), err.reshape(-1)
