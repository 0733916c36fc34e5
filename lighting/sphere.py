"""Regions and directions on the sphere of an equirect map: what a flat image library gets wrong at
the seam (column W−1 touches column 0) and at the poles (every column of the top row meets at one
point), and the central direction of a cloud of bearings."""
from __future__ import annotations

import numpy as np

from panocomp.engine.geometry import angular_distance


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


def dilate_seam(mask: np.ndarray, radius: int) -> np.ndarray:
    """``mask`` grown by ``radius`` pixels (square), wrapped across the seam."""
    import cv2

    k = 2 * radius + 1
    padded = np.pad(mask.astype(np.uint8), ((0, 0), (radius, radius)), mode="wrap")
    return cv2.dilate(padded, np.ones((k, k), np.uint8))[:, radius:-radius].astype(bool)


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


__all__ = ["sphere_components", "dilate_seam", "median_direction"]
