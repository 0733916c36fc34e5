"""Quick timing of the feature tracker on synthetic frames (not a test, no results file).

    python bench/tracking.py [--width 1024] [--frames 60] [--repeat 3] [--cache frames.npy] [--threads N]

The frames are a band-limited noise sphere seen by a camera that yaws 1.5° and pitches 0.8° per
frame; the tracker runs with and without its backward pass, and the fastest of ``--repeat`` runs
is reported per frame (wall and CPU time), with the last run's track statistics.
"""
from __future__ import annotations

import argparse
import math
import os
import time

import cv2
import numpy as np

from panocomp.engine.geometry import pixel_grid_bearings, rotate_equirect, rotation_from_rotvec
from panocomp.sfm.params import TrackingParams
from panocomp.sfm.tracking import track_frames


def synthetic_frames(width: int, height: int, n: int, seed: int = 0) -> np.ndarray:
    """A band-limited noise sphere seen by a camera that yaws and pitches (synthetic)."""
    rng = np.random.default_rng(seed)
    d = pixel_grid_bearings(width, height)
    tex = np.zeros((height, width), np.float64)
    px = 2.0 * np.pi / width
    for _ in range(64):
        k = rng.normal(size=3)
        k /= np.linalg.norm(k)
        lam = rng.uniform(6, 40) * px
        tex += lam * np.cos(2.0 * np.pi / lam * (d @ k) + rng.uniform(0, 2 * np.pi))
    tex = np.tanh(1.5 * tex / tex.std())
    base = (127.5 + 120.0 * tex).astype(np.float32)
    out = np.empty((n, height, width), np.uint8)
    for i in range(n):
        r = rotation_from_rotvec([math.radians(0.8) * i, math.radians(1.5) * i, 0.0])
        out[i] = np.clip(np.rint(rotate_equirect(base, r)), 0, 255).astype(np.uint8)
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description="time the feature tracker on synthetic frames")
    ap.add_argument("--width", type=int, default=1024)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--repeat", type=int, default=3, help="report the fastest of this many runs")
    ap.add_argument("--cache", help="optional .npy file to keep the synthetic frames in")
    ap.add_argument("--threads", type=int, default=0, help="OpenCV threads (0: OpenCV's default)")
    a = ap.parse_args(argv)
    if a.threads:
        cv2.setNumThreads(a.threads)
    h = a.width // 2
    if a.cache and os.path.exists(a.cache):
        frames = np.load(a.cache, allow_pickle=False)
    else:
        frames = synthetic_frames(a.width, h, a.frames)
        if a.cache:
            np.save(a.cache, frames, allow_pickle=False)
    print(f"{a.width}×{h}, {len(frames)} frames (yaw 1.5°/frame + pitch 0.8°/frame), "
          f"{cv2.getNumThreads()} OpenCV threads, {os.cpu_count()} CPUs")
    for backward in (False, True):
        params = TrackingParams(backward_pass=backward)
        best = (math.inf, math.inf)
        for _ in range(a.repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            tracks = track_frames(frames, params)
            best = min(best, (time.perf_counter() - t0, time.process_time() - c0))
        print(f"  backward pass {'on ' if backward else 'off'}: {1e3 * best[0] / len(frames):6.1f} ms/frame"
              f" wall, {1e3 * best[1] / len(frames):6.1f} ms/frame CPU (all threads)")
    for k, v in tracks.stats().items():
        print(f"    {k}: {v}")


if __name__ == "__main__":
    main()
