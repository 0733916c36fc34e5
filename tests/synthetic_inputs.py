"""Synthetic inputs shared by several test files: video frames that carry their index, bearings of
known room points seen by two views or along a camera path (ground truth known), the textured
equirect worlds of the lighting tests, and bracketed photos of a camera of known response."""
import numpy as np

from panocomp.engine.geometry import pixel_grid_bearings, rotation_from_rotvec


def pattern(i: int, w: int = 128, h: int = 64) -> np.ndarray:
    """Frame ``i``: its index as 8 black/white bars (top half), a gradient and a moving block."""
    a = np.zeros((h, w, 3), np.uint8)
    a[h // 2:, :, 0] = np.linspace(0, 255, w, dtype=np.uint8)[None, :]
    a[h // 2:, :, 1] = np.linspace(0, 255, h - h // 2, dtype=np.uint8)[:, None]
    x = (i * 5) % (w - 8)
    a[h // 2 + 2:h // 2 + 10, x:x + 8, 2] = 255
    bar = w // 8
    for b in range(8):
        if (i >> b) & 1:
            a[:h // 2, b * bar:(b + 1) * bar] = 255
    return a


def index_of(frame: np.ndarray) -> int:
    """Read the index bars back (robust to compression)."""
    h, w = frame.shape[:2]
    bar = w // 8
    row = frame[h // 4]
    return sum(1 << b for b in range(8) if row[b * bar + bar // 2].mean() > 128)


def room_points(n, rng):
    x = rng.uniform(-4, 4, (n, 3))
    x[:, 1] = rng.uniform(0.0, 3.0, n)
    return x


def bearings_of(points_cam):
    return points_cam / np.linalg.norm(points_cam, axis=1, keepdims=True)


def two_views(rng, r, t, n=600, noise=0.0, outliers=0.0):
    """Camera 1 at the origin; camera 2 with X₁ = R X₂ + t; points around both, all directions."""
    x = room_points(n, rng) - np.array([0, 1.5, 0])
    b1 = bearings_of(x)
    b2 = bearings_of((x - t) @ r)
    b2 = bearings_of(b2 + rng.normal(0, noise, b2.shape))
    bad = rng.random(n) < outliers
    b2[bad] = bearings_of(rng.normal(size=(bad.sum(), 3)))
    return x, b1, b2, bad


def synthetic_tracks(kind, n=60, n_pts=1500, noise_px=0.3, width=1920, seed=0, sliding=0.0):
    """Bearing tracks of random room points; ``sliding``: that share of the features slides over
    its object (4 mm per frame, in a random direction) after its first 10 frames."""
    rng = np.random.default_rng(seed)
    f = np.arange(n)
    a = np.pi * f / n
    if kind == "circle":
        cen = np.c_[1.2 * np.cos(a), np.full(n, 1.6), 1.2 * np.sin(a)]
        rvec = np.c_[np.zeros(n), -a, np.zeros(n)]
    elif kind == "tumble":   # rotates a full turn about a horizontal axis: points cross both poles
        cen = np.c_[np.linspace(-1, 1, n), np.full(n, 1.6), 0.3 * np.sin(a)]
        rvec = np.c_[2 * np.pi * f / n, 0.3 * a, np.zeros(n)]
    elif kind == "rotation":
        cen = np.zeros((n, 3))
        rvec = np.c_[0.2 * a, a, np.zeros(n)]
    elif kind == "static":
        cen = np.zeros((n, 3))
        rvec = np.zeros((n, 3))
    rot = rotation_from_rotvec(rvec)
    x = rng.uniform([-4, 0, -3.5], [4, 3, 3.5], (n_pts, 3))
    start = rng.integers(-30, n, n_pts)
    life = rng.integers(15, 80, n_pts)
    vis = (start[None] <= f[:, None]) & (f[:, None] < (start + life)[None])
    fr, tr = np.nonzero(vis)
    slides = rng.random(n_pts) < sliding
    age = fr - np.maximum(start, 0)[tr]
    drift = rng.normal(size=(n_pts, 3)) * 0.004
    pos = x[tr] + np.where((slides[tr] & (age > 10))[:, None], drift[tr] * (age - 10)[:, None], 0.0)
    pc = np.einsum("mji,mj->mi", rot[fr], pos - cen[fr])
    b = pc / np.linalg.norm(pc, axis=1, keepdims=True)
    b = b + rng.normal(0, noise_px * np.pi / width, b.shape)
    return fr, tr, b / np.linalg.norm(b, axis=1, keepdims=True), rot, cen


def wall_texture(w: int, h: int, seed) -> np.ndarray:
    """(h, w, 3) smooth random texture of an equirect world (six plane waves a channel), about ±3;
    ``seed``: a number or a numpy Generator (then drawn from, and left where the texture ends)."""
    d = pixel_grid_bearings(w, h)
    rng = np.random.default_rng(seed)
    tex = np.zeros((h, w, 3))
    for c in range(3):
        for _ in range(6):
            k = rng.normal(size=3) * 5.0
            tex[..., c] += np.cos(d @ k + rng.uniform(0, 2 * np.pi))
    return tex


def bracketed_photos(tmp_path, curve, times, exif: bool) -> list:
    """A still view (patches of a high dynamic range) photographed by a camera of response ``curve``
    (engine.camera_response) at each exposure time: JPEGs with the time in their EXIF, or PNGs
    without EXIF."""
    from PIL import Image

    rng = np.random.default_rng(5)
    light = np.exp(rng.normal(-2.5, 1.5, (60, 80, 1))) * np.array([1.0, 0.85, 0.7])
    light = np.kron(light, np.ones((4, 4, 1)))                     # patches, as a scene has
    paths = []
    for k, t in enumerate(times):
        img = Image.fromarray(curve.encode_codes(light * t))
        path = tmp_path / f"shot_{k}.jpg"
        if exif:
            e = Image.Exif()
            e.get_ifd(0x8769)[33434] = float(t)
            img.save(path, quality=98, exif=e)
        else:
            img.save(path.with_suffix(".png"))
            path = path.with_suffix(".png")
        paths.append(path)
    return paths
