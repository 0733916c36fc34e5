"""Feature tracker (sfm.tracking) on synthetic equirect video with known camera rotations.

The world is a textured sphere at infinity: a band-limited noise function of the bearing (a sum
of random plane waves, so it is isotropic and seamless everywhere, poles included), rendered once
as a finer equirect "base" image. Frame i is ``rotate_equirect(base, R_i)``: its pixel with bearing
d shows the world at ``R_i d``. A feature seen at bearing d_a in frame a is therefore the world
point ``w = R_a d_a`` and appears in frame i at ``R_iᵀ w`` — every observation can be checked.
For parallax, a camera walking through a textured box room is ray cast the same way.
"""
from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from panocomp.engine.errors import Cancelled, InputError
from panocomp.engine.geometry import (
    angular_distance,
    bearing_to_pixel,
    pixel_grid_bearings,
    rotate_equirect,
    rotation_from_rotvec,
)
from panocomp.engine.progress import Progress
from panocomp.sfm.params import TrackingParams
from panocomp.sfm.sphere_views import POLE_ROTATION, SphereViews
from panocomp.sfm.tracking import track_frames
from panocomp.sfm.tracks import Tracks

W, H = 512, 256          # working size of the test videos
BASE = (1024, 512)       # the world texture is rendered finer than the frames


# --- synthetic world ---------------------------------------------------------------------------

@functools.lru_cache(maxsize=None)
def world(seed: int) -> np.ndarray:
    """Float32 equirect image (BASE size) of a random band-limited texture on the sphere."""
    rng = np.random.default_rng(seed)
    d = pixel_grid_bearings(*BASE)
    px = 2.0 * np.pi / W                      # one frame pixel at the equator, in radians
    tex = np.zeros(d.shape[:2])
    for _ in range(64):
        k = rng.normal(size=3)
        k /= np.linalg.norm(k)
        lam = rng.uniform(5.0, 30.0) * px     # wavelengths of 5–30 frame pixels
        tex += lam * np.cos(2.0 * np.pi / lam * (d @ k) + rng.uniform(0.0, 2.0 * np.pi))
    tex = np.tanh(1.5 * tex / tex.std())
    return (127.5 + 120.0 * tex).astype(np.float32)


def rotations(axis: int, step_deg: float, n: int) -> np.ndarray:
    v = np.zeros((n, 3))
    v[:, axis] = np.radians(step_deg) * np.arange(n)
    return np.stack([rotation_from_rotvec(r) for r in v])


def render(base: np.ndarray, rots: np.ndarray) -> np.ndarray:
    return np.stack([np.clip(np.rint(rotate_equirect(base, r, (W, H))), 0, 255).astype(np.uint8)
                     for r in rots])


@functools.lru_cache(maxsize=None)
def video(kind: str, n: int, step_deg: float, seed: int = 1):
    rots = rotations({"yaw": 1, "pitch": 0}[kind], step_deg, n)
    return render(world(seed), rots), rots


@functools.lru_cache(maxsize=None)
def tracked(kind: str, n: int, step_deg: float, **kw) -> Tracks:
    frames, _ = video(kind, n, step_deg)
    return track_frames(frames, TrackingParams(**kw))


def world_bearings(tracks: Tracks, rots: np.ndarray) -> np.ndarray:
    return np.einsum("nij,nj->ni", rots[tracks.frame], tracks.bearings())


def errors_px(tracks: Tracks, rots: np.ndarray) -> np.ndarray:
    """Per observation: angle between where it says the feature is and where the feature's
    detection says it is (both as world directions), in pixels at the equator."""
    w = world_bearings(tracks, rots)
    ref_idx = np.flatnonzero(tracks.frame == tracks.detected_frame[tracks.track])
    ref = np.zeros((tracks.n_tracks, 3))
    ref[tracks.track[ref_idx]] = w[ref_idx]
    assert np.all(np.isin(np.arange(tracks.n_tracks), tracks.track[ref_idx])), \
        "every track has its detection observation"
    return angular_distance(w, ref[tracks.track]) * tracks.width / (2.0 * np.pi)


def latitude_deg(tracks: Tracks) -> np.ndarray:
    return np.degrees(np.arcsin(np.clip(tracks.bearings()[:, 1], -1.0, 1.0)))


def check_invariants(tracks: Tracks) -> None:
    assert tracks.frame.dtype == np.int32 and tracks.track.dtype == np.int32
    assert tracks.u.dtype == np.float64 and tracks.v.dtype == np.float64
    assert np.all(np.isfinite(tracks.u)) and np.all(np.isfinite(tracks.v))
    if len(tracks):
        assert tracks.u.min() >= 0.0 and tracks.u.max() < tracks.width
        assert tracks.v.min() >= 0.0 and tracks.v.max() <= tracks.height
        key = tracks.frame.astype(np.int64) * (tracks.n_tracks + 1) + tracks.track
        assert np.all(np.diff(key) > 0), "sorted by (frame, track), one observation per frame"
        assert set(np.unique(tracks.track)) == set(range(tracks.n_tracks))
        assert np.all(tracks.track_lengths() >= 2)
    for k, v in tracks.stats().items():
        assert np.isfinite(v), k


# --- (1) accuracy under yaw ----------------------------------------------------------------------

def test_yaw_tracks_match_ground_truth():
    frames, rots = video("yaw", 40, 1.5)
    tracks = tracked("yaw", 40, 1.5)
    check_invariants(tracks)
    err = errors_px(tracks, rots)
    target = TrackingParams().features_for(W, H)
    stats = tracks.stats()
    assert np.median(err) < 0.3
    assert np.percentile(err, 99) < 0.5          # templates: no sliding, even after 40 frames
    assert stats["features_per_frame_min"] >= 0.9 * target
    assert stats["mean_track_length"] > 30


# --- (2) the seam ----------------------------------------------------------------------------------

def test_tracks_cross_the_seam_and_stay_accurate():
    frames, rots = video("yaw", 50, 4.0)           # 196° in all: every feature passes u = 0 ≡ W
    tracks = tracked("yaw", 50, 4.0)
    check_invariants(tracks)
    # where each observed feature truly is in its frame: its world point (from the detection)
    # seen through the known camera rotation, mapped to pixels by the geometry module
    ref = np.flatnonzero(tracks.frame == tracks.detected_frame[tracks.track])
    world_point = np.zeros((tracks.n_tracks, 3))
    world_point[tracks.track[ref]] = world_bearings(tracks, rots)[ref]
    true_u, _ = bearing_to_pixel(np.einsum("nji,nj->ni", rots[tracks.frame],
                                           world_point[tracks.track]), W, H)
    order = np.lexsort((tracks.frame, tracks.track))
    t, u = tracks.track[order], true_u[order]
    jump = (t[1:] == t[:-1]) & (np.abs(np.diff(u)) > W / 2)
    crossing = np.unique(t[1:][jump])
    assert crossing.size >= 100
    # the report counts them (up to tracks ending within their error of the seam)
    assert abs(tracks.stats()["tracks_crossing_seam"] - crossing.size) <= 0.02 * crossing.size
    err = errors_px(tracks, rots)
    on = np.isin(tracks.track, crossing)
    assert np.median(err[on]) < 0.3
    assert np.percentile(err[on], 99) < 1.0
    # the crossing tracks are long: they were not cut at the seam
    assert np.median(tracks.track_lengths()[crossing]) >= 45


# --- (3) the poles ---------------------------------------------------------------------------------

def _through_pole(tracks: Tracks) -> np.ndarray:
    """Tracks seen below 50° |latitude|, then above 75°, then below 50° again."""
    lat = np.abs(latitude_deg(tracks))
    out = []
    order = np.lexsort((tracks.frame, tracks.track))
    t, la = tracks.track[order], lat[order]
    starts = np.flatnonzero(np.r_[True, t[1:] != t[:-1]])
    for s, e in zip(starts, np.r_[starts[1:], t.size]):   # per track, only to classify (test)
        seg = la[s:e]
        top = np.flatnonzero(seg > 75.0)
        if top.size and np.any(seg[:top[0]] < 50.0) and np.any(seg[top[-1]:] < 50.0):
            out.append(t[s])
    return np.array(out, np.int64)


def test_tracks_survive_the_pole_region_under_pitch():
    frames, rots = video("pitch", 60, 3.0)         # the view sweeps 177°, over zenith and nadir
    tracks = tracked("pitch", 60, 3.0)
    check_invariants(tracks)
    through = _through_pole(tracks)
    assert through.size >= 20
    err = errors_px(tracks, rots)
    on = np.isin(tracks.track, through)
    assert np.median(err[on]) < 0.5
    assert np.percentile(err[on], 95) < 0.5
    assert np.median(err) < 0.5
    assert tracks.stats()["tracks_above_60deg"] >= 80


def test_pole_copy_is_what_rotate_equirect_gives():
    frames, _ = video("pitch", 60, 3.0)
    params = TrackingParams()
    views = SphereViews(W, H, params, None)
    m = params.margin_px
    for f in (frames[0], frames[37]):
        padded = views.rotate(f)
        assert np.array_equal(padded[:, m:m + W], rotate_equirect(f, POLE_ROTATION))
        assert np.array_equal(padded[:, :m], padded[:, W:W + m])        # wrapped columns
        assert np.array_equal(padded[:, m + W:], padded[:, m:2 * m])


def test_pole_points_are_tracked_in_the_rotated_copy():
    """Same video without the pole copy: the polar observations are much worse."""
    frames, rots = video("pitch", 60, 3.0)
    with_copy = tracked("pitch", 60, 3.0)
    without = tracked("pitch", 60, 3.0, pole_latitude_deg=90.0, pole_hysteresis_deg=0.0)
    def polar_p99(tr):
        err = errors_px(tr, rots)
        return np.percentile(err[np.abs(latitude_deg(tr)) > 70.0], 99)
    assert polar_p99(with_copy) < 0.5
    assert polar_p99(without) > 2.0 * polar_p99(with_copy)
    assert _through_pole(without).size < 0.5 * _through_pole(with_copy).size


# --- (4) forward–backward check --------------------------------------------------------------------

def test_no_track_continues_across_a_cut():
    n_cut = 12
    rots = rotations(1, 1.5, 2 * n_cut)
    frames = np.concatenate([render(world(1), rots[:n_cut]), render(world(7), rots[n_cut:])])
    params = TrackingParams(max_features=1500)   # not the default: the counts below assume it
    tracks = track_frames(frames, params)
    check_invariants(tracks)
    first, last = tracks.first_frames(), tracks.last_frames()
    assert np.sum(first < n_cut) > 200 and np.sum(last >= n_cut) > 200
    assert not np.any((first < n_cut) & (last >= n_cut))
    # and tracking resumes at once after the cut
    target = params.features_for(W, H)
    assert tracks.features_per_frame()[n_cut:].min() >= 0.9 * target


# --- (5) backward pass -----------------------------------------------------------------------------

@functools.lru_cache(maxsize=None)
def _brightening_video():
    """Yawing camera; one world hemisphere (x < 0) starts at a quarter of its contrast and
    brightens from frame 8: its corners are only detected some frames in."""
    n = 30
    rots = rotations(1, 1.0, n)
    base = world(3)
    side = pixel_grid_bearings(*BASE)[..., 0]
    dark = np.clip((0.2 - side) / 0.4, 0.0, 1.0)            # 1 on x < −0.2, 0 on x > 0.2
    frames = []
    for i, r in enumerate(rots):
        g = 0.25 * 1.15 ** max(0, i - 8)
        gain = 1.0 - dark * (1.0 - min(g, 1.0))
        img = 127.5 + gain * (base - 127.5)
        frames.append(np.clip(np.rint(rotate_equirect(img.astype(np.float32), r, (W, H))), 0, 255)
                      .astype(np.uint8))
    return np.stack(frames), rots


def test_backward_pass_extends_late_tracks_to_the_start():
    frames, rots = _brightening_video()
    params = dict(max_features=4000, quality_level=0.1)      # every good corner is wanted
    fwd = track_frames(frames, TrackingParams(backward_pass=False, **params))
    both = track_frames(frames, TrackingParams(**params))
    check_invariants(both)
    # forward only: tracks start where they were detected
    assert np.array_equal(fwd.first_frames(), fwd.detected_frame)
    late = fwd.detected_frame >= 10
    assert late.sum() >= 50
    # with the backward pass, late features reach back to frame 0, accurately
    ext = (both.detected_frame >= 10) & (both.first_frames() == 0)
    assert ext.sum() >= 30
    err = errors_px(both, rots)
    on = np.isin(both.track, np.flatnonzero(ext)) & (both.frame < both.detected_frame[both.track])
    assert on.sum() >= 300
    assert np.median(err[on]) < 0.3
    assert np.percentile(err[on], 95) < 1.0
    assert both.stats()["tracks_extended_backward"] >= ext.sum()


def test_backward_pass_makes_no_duplicates():
    frames, rots = _brightening_video()
    tracks = track_frames(frames, TrackingParams(max_features=4000, quality_level=0.1))
    w = world_bearings(tracks, rots)
    min_angle = TrackingParams().min_distance_px * 2 * np.pi / W
    from scipy.spatial import cKDTree
    for f in range(0, tracks.n_frames, 5):
        idx = tracks.in_frame(f)
        pairs = cKDTree(w[idx]).query_pairs(2 * math.sin(0.25 * min_angle))  # half min distance
        assert len(pairs) <= 0.01 * idx.size, f


# --- translation: parallax and perspective -----------------------------------------------------

ROOM = np.array([3.0, 1.5, 4.0])       # half extents of a box room (m), camera frame y up


def _room_hit(c: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Distance along world directions d from c (inside the room) to its walls."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(d > 0, (ROOM - c) / d, np.where(d < 0, (-ROOM - c) / d, np.inf))
    return t.min(axis=-1)


def room_video(n: int, size=(W, H), waves: int = 48, wavelengths=(0.25, 1.0), seed: int = 5,
               step=(0.02, 0.005, -0.05), gain: float | None = 0.4):
    """A camera walking (``step`` a frame) and turning inside a box room whose walls carry a 3-D
    band-limited texture (``waves`` plane waves of ``wavelengths`` metres); every pixel is ray
    cast along the exact mapping. ``gain`` None: 0.8 over the mean wavelength."""
    rng = np.random.default_rng(seed)
    k = rng.normal(size=(waves, 3))
    k /= np.linalg.norm(k, axis=1, keepdims=True)
    lam = rng.uniform(*wavelengths, waves)
    phase = rng.uniform(0.0, 2.0 * np.pi, waves)
    gain = 0.8 / lam.mean() if gain is None else gain
    rots = rotations(1, 1.0, n)
    centres = np.arange(n)[:, None] * np.array(step)
    grid = pixel_grid_bearings(*size)
    frames = []
    for c, r in zip(centres, rots):
        d = grid @ r.T
        x = c + d * _room_hit(c, d)[..., None]
        tex = sum(l * np.cos(x @ (kk * 2 * np.pi / l) + p) for kk, l, p in zip(k, lam, phase))
        frames.append(np.clip(np.rint(127.5 + 120.0 * np.tanh(gain * tex)), 0, 255).astype(np.uint8))
    return np.stack(frames), rots, centres


@functools.lru_cache(maxsize=None)
def _room_video(n: int = 30):
    """The room walked at 1.5 m/s at 30 fps."""
    return room_video(n)


def _room_errors(tracks: Tracks, rots, centres) -> np.ndarray:
    w = world_bearings(tracks, rots)
    ref = np.flatnonzero(tracks.frame == tracks.detected_frame[tracks.track])
    c_ref = centres[tracks.frame[ref]]
    points = np.zeros((tracks.n_tracks, 3))
    points[tracks.track[ref]] = c_ref + w[ref] * _room_hit(c_ref, w[ref])[:, None]
    seen = points[tracks.track] - centres[tracks.frame]
    return angular_distance(w, seen) * W / (2.0 * np.pi)


def test_translating_camera_tracks_follow_the_parallax():
    frames, rots, centres = _room_video()
    plain = track_frames(frames, TrackingParams(template_affine=False))
    affine = track_frames(frames, TrackingParams())          # template_affine is the default
    for tracks in (plain, affine):
        check_invariants(tracks)
        assert tracks.stats()["mean_track_length"] > 20
        assert tracks.stats()["features_per_frame_min"] >= 0.9 * TrackingParams().features_for(W, H)
    e_plain, e_affine = _room_errors(plain, rots, centres), _room_errors(affine, rots, centres)
    assert np.median(e_plain) < 1.0
    # estimating the templates' perspective deformation removes most of the drift
    assert np.median(e_affine) < 0.35
    assert np.median(e_affine) < 0.6 * np.median(e_plain)
    assert np.percentile(e_affine, 90) < np.percentile(e_plain, 90)



def test_template_warp_refined_every_frame_does_not_slide():
    """A warp re-estimated only every 3rd frame and frozen at a small deformation lags the
    perspective change of a fast walk: the template match slides along the texture (the drift
    issue 18's fast circle showed). Refined every frame, bounded only where an affine model of
    the patch stops making sense, the same tracks stay on their points."""
    frames, rots, centres = _room_video()
    lagging = track_frames(frames, TrackingParams(affine_every=3, template_max_deform=0.3))
    current = track_frames(frames, TrackingParams())
    check_invariants(current)
    e_lag, e_cur = _room_errors(lagging, rots, centres), _room_errors(current, rots, centres)
    assert np.median(e_cur) < 0.7 * np.median(e_lag)
    assert np.percentile(e_cur, 90) < 0.7 * np.percentile(e_lag, 90)
    assert current.stats()["mean_track_length"] >= 0.95 * lagging.stats()["mean_track_length"]

# --- (6) mask -------------------------------------------------------------------------------------

def test_mask_excludes_detections_and_ends_tracks():
    frames, rots = video("yaw", 40, 1.5)
    mask = np.ones((H, W), bool)
    mask[:, W // 2 - 20:W // 2 + 20] = False        # e.g. the operator, in front
    mask[int(0.85 * H):, :] = False                 # and the nadir cap (tracked in the pole copy)
    params = TrackingParams(max_features=1500)   # the counts below assume it, not the default
    tracks = track_frames(frames[:20], params, mask=mask)
    check_invariants(tracks)
    cols = np.floor(tracks.u).astype(int)
    rows = np.clip(np.floor(tracks.v).astype(int), 0, H - 1)
    assert mask[rows, cols].all(), "no observation in the masked area"
    # tracks moving into the stripe end there; the zenith cap still has features
    assert tracks.stats()["tracks_above_60deg"] > 20
    last = tracks.last_frames()
    ends = np.flatnonzero(last < 19)
    assert ends.size > 10
    # uint8 masks work the same
    again = track_frames(frames[:20], params, mask=mask.astype(np.uint8) * 255)
    assert np.array_equal(again.u, tracks.u) and np.array_equal(again.frame, tracks.frame)


# --- (7) files -------------------------------------------------------------------------------------

def test_save_load_round_trip_without_pickle(tmp_path):
    tracks = tracked("yaw", 40, 1.5)
    path = tmp_path / "tracks.npz"
    tracks.save(path)
    with np.load(path, allow_pickle=False) as z:      # loads without pickle
        assert all(z[k].dtype != object for k in z.files)
        assert int(z["schema_version"]) == 1
    back = Tracks.load(path)
    for name in ("frame", "track", "u", "v", "detected_frame"):
        assert np.array_equal(getattr(back, name), getattr(tracks, name)), name
        assert getattr(back, name).dtype == getattr(tracks, name).dtype
    assert (back.width, back.height, back.n_frames, back.n_tracks) == \
        (tracks.width, tracks.height, tracks.n_frames, tracks.n_tracks)
    assert back.stats() == tracks.stats()


def test_load_rejects_bad_files(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(InputError):
        Tracks.load(bad)
    np.savez(tmp_path / "other.npz", x=np.arange(3))
    with pytest.raises(InputError):
        Tracks.load(tmp_path / "other.npz")
    t = Tracks(frame=[0, 1], track=[0, 0], u=[1.0, 2.0], v=[3.0, 4.0], width=8, height=4,
               n_frames=2, n_tracks=1)
    t.save(tmp_path / "ok.npz")
    z = dict(np.load(tmp_path / "ok.npz"))
    z["frame"] = np.array([0, 5], np.int32)           # out of range
    np.savez(tmp_path / "broken.npz", **z)
    with pytest.raises(InputError):
        Tracks.load(tmp_path / "broken.npz")


@settings(max_examples=25, deadline=None)
@given(n_obs=st.integers(0, 40), n_frames=st.integers(1, 6), n_tracks=st.integers(1, 9),
       seed=st.integers(0, 2**31 - 1))
def test_tracks_round_trip_property(tmp_path_factory, n_obs, n_frames, n_tracks, seed):
    rng = np.random.default_rng(seed)
    frame = rng.integers(0, n_frames, n_obs)
    track = rng.integers(0, n_tracks, n_obs)
    key = np.unique(frame * n_tracks + track)             # one observation per (frame, track)
    frame, track = key // n_tracks, key % n_tracks
    u = rng.uniform(0, 64, key.size)
    v = rng.uniform(0, 32, key.size)
    t = Tracks(frame, track, u, v, 64, 32, n_frames, n_tracks)
    path = tmp_path_factory.mktemp("t") / "t.npz"
    t.save(path)
    back = Tracks.load(path)
    assert np.array_equal(back.frame, t.frame) and np.array_equal(back.u, t.u)
    assert np.array_equal(back.detected_frame, t.detected_frame)
    assert back.track_lengths().sum() == key.size
    assert back.stats() == t.stats()
    for f in range(n_frames):
        assert np.all(back.frame[back.in_frame(f)] == f)
    assert sum(back.in_frame(f).size for f in range(n_frames)) == key.size


def test_tracks_accessors():
    t = Tracks(frame=[1, 0, 1, 2], track=[0, 1, 1, 1], u=[5.0, 0.5, 7.9, 0.1], v=[2.0, 2.0, 2.0, 2.0],
               width=8, height=4, n_frames=3, n_tracks=2)
    assert t.frame.tolist() == [0, 1, 1, 2] and t.track.tolist() == [1, 0, 1, 1]
    assert t.track_lengths().tolist() == [1, 3]
    assert t.in_frame(1).tolist() == [1, 2] and t.in_frame(5).size == 0
    assert t.first_frames().tolist() == [1, 0]
    b = t.bearings()                    # v = H/2: all on the equator, in observation order
    assert b.shape == (4, 3) and np.allclose(np.linalg.norm(b, axis=1), 1.0)
    assert np.allclose(b[1], [np.sqrt(0.5), 0.0, -np.sqrt(0.5)])     # u = 5/8 W: 45° right of forward
    # u = 7.9 and 0.1: 0.1 px either side of the seam, behind the camera (+z), right then left
    beta = 2 * np.pi * 0.1 / 8
    assert np.allclose(b[2], [np.sin(beta), 0.0, np.cos(beta)])
    assert np.allclose(b[3], [-np.sin(beta), 0.0, np.cos(beta)])
    s = t.stats()
    assert s["tracks_crossing_seam"] == 1 and s["features_per_frame_min"] == 1
    with pytest.raises(ValueError):
        Tracks(frame=[0], track=[3], u=[0.0], v=[0.0], width=8, height=4, n_frames=1, n_tracks=1)


# --- (8) degenerate input --------------------------------------------------------------------------

@pytest.mark.parametrize("value", [0, 128])
def test_constant_video_gives_no_tracks(value):
    tracks = track_frames(np.full((5, H, W), value, np.uint8))
    assert len(tracks) == 0 and tracks.n_tracks == 0 and tracks.n_frames == 5
    assert (tracks.width, tracks.height) == (W, H)
    check_invariants(tracks)
    assert tracks.bearings().shape == (0, 3)


def test_one_and_zero_frames():
    frames, _ = video("yaw", 40, 1.5)
    one = track_frames(frames[:1])
    assert one.n_frames == 1 and one.n_tracks == 0 and len(one) == 0     # no track of length 1
    one_all = track_frames(frames[:1], TrackingParams(min_track_length=1))
    assert one_all.n_tracks > 100 and np.all(one_all.frame == 0)
    for empty in (np.zeros((0, H, W), np.uint8), []):
        t = track_frames(empty)
        assert t.n_frames == 0 and len(t) == 0 and t.n_tracks == 0
        check_invariants(t)


def test_bad_input_is_a_clear_error():
    frames, _ = video("yaw", 40, 1.5)
    with pytest.raises(InputError):
        track_frames(frames[:3].astype(np.float32))
    with pytest.raises(InputError):
        track_frames([frames[0], frames[1][:, :-1]])
    with pytest.raises(InputError):
        track_frames(frames[:3], mask=np.ones((H, W + 1), bool))
    with pytest.raises(InputError):
        track_frames(np.zeros((3, 8, 16), np.uint8))
    with pytest.raises(InputError):
        track_frames(frames[:3], TrackingParams(lk_win_size=4))
    with pytest.raises(InputError):
        TrackingParams.from_dict({"max_features": 10, "nonsense": 1})


def test_rgb_input_is_converted_once():
    frames, _ = video("yaw", 40, 1.5)
    rgb = np.repeat(frames[:6, :, :, None], 3, axis=3)
    a = track_frames(rgb)
    b = track_frames(list(frames[:6]))
    assert np.array_equal(a.u, b.u) and np.array_equal(a.track, b.track)


# --- progress / cancel ---------------------------------------------------------------------------

def test_progress_reports_every_frame_and_cancel_stops():
    frames, _ = video("yaw", 40, 1.5)
    seen = []
    track_frames(frames[:8], progress=Progress(lambda stage, done, total, text: seen.append(done)))
    assert seen[0] == 0 and seen[-1] == 8 + 7 and len(seen) >= 15

    def listener(stage, done, total, text):
        if done >= 3:
            prog.cancel()

    prog = Progress(listener)
    with pytest.raises(Cancelled):
        track_frames(frames[:8], progress=prog)


def test_params_are_checked_where_they_are_given():
    for bad in ({"lk_win_size": 10}, {"quality_level": 0.0}, {"duplicate_distance_px": -1.0},
                {"pole_latitude_deg": 20.0, "pole_hysteresis_deg": 20.0}):
        with pytest.raises(InputError, match=list(bad)[-1]):     # the message names the field
            TrackingParams(**bad)
    p = TrackingParams()
    with pytest.raises(InputError, match="max_features"):
        p.max_features = 0                                       # e.g. --features on the CLI
    with pytest.raises(InputError, match="pole_hysteresis_deg"):
        p.pole_latitude_deg = 5.0                                # below the hysteresis
    assert (p.max_features, p.pole_latitude_deg) == (800, 50.0)  # a refused value is not kept
    p.max_features = 900
    assert p.features_for(1024, 512) == 900


def test_params_round_trip():
    p = TrackingParams(max_features=900, fb_max_error_px=1.0)
    assert TrackingParams.from_dict(p.to_dict()) == p
    assert TrackingParams().fb_max_error_px == 2.0
    assert TrackingParams().features_for(2048, 1024) == 4 * TrackingParams().features_for(1024, 512)
