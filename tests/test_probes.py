"""Reflection probes (lighting.probes) and their filtered forms: SH9 irradiance (lighting.sh) and
the GGX prefiltered mip chain (lighting.prefilter). No GL needed: videos are rotations of an
analytic world map."""
from __future__ import annotations

import json
import time

import numpy as np
import pytest

from panocomp.engine.camera_response import parse_response
from panocomp.engine.colour import srgb_eotf
from panocomp.engine.errors import InputError
from panocomp.engine.geometry import (Trajectory, pixel_grid_bearings, rotate_equirect, rotation_from_rotvec)
from panocomp.lighting.prefilter import GGXChain, ggx_d, prefilter_ggx, prefilter_level
from panocomp.lighting.probes import (build_probes, choose_probe_frames, default_segments, fill_hole, load_probes,
                             nadir_mask, nearest_probe, probe_hdr, segment_bounds)
from panocomp.lighting.sh import (COSINE_LOBE, irradiance_map, irradiance_sh9, project_sh9, radiance_sh9, rotate_sh9,
                         sh_basis)
from panocomp.engine.geometry import row_solid_angles


def smooth_map(w=128, h=64, seed=0):
    rng = np.random.default_rng(seed)
    d = pixel_grid_bearings(w, h)
    out = np.zeros((h, w, 3))
    for c in range(3):
        for _ in range(5):
            k = rng.normal(size=3) * 3.0
            out[..., c] += np.cos(d @ k + rng.uniform(0, 2 * np.pi))
    return (1.0 + 0.15 * out).astype(np.float32)


def brute_irradiance(img, normals):
    h, w = img.shape[:2]
    d = pixel_grid_bearings(w, h).reshape(-1, 3)
    om = np.repeat(row_solid_angles(w, h), w)
    return (np.maximum(normals @ d.T, 0) * om) @ img.reshape(-1, 3).astype(np.float64)


# ---------------------------------------------------------------------------------------------
# SH9


def test_solid_angles_sum_to_4pi():
    assert row_solid_angles(64, 32).sum() * 64 == pytest.approx(4 * np.pi, rel=1e-12)


def test_sh_irradiance_of_constant_and_band_limited_maps():
    n = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1], [0.6, -0.8, 0.0]])
    e = irradiance_sh9(project_sh9(np.ones((64, 128, 3))), n)
    np.testing.assert_allclose(e, np.pi, rtol=2e-3)
    # L = Y_lm exactly → E = Â_l · Y_lm (the Ramamoorthi–Hanrahan constants)
    d = pixel_grid_bearings(256, 128)
    for k in (1, 2, 4, 6, 8):
        img = np.repeat(sh_basis(d)[..., k:k + 1], 3, axis=2) + 1.0
        coeffs = project_sh9(img)
        want = np.pi + COSINE_LOBE[k] * sh_basis(n)[:, k]
        np.testing.assert_allclose(irradiance_sh9(coeffs, n)[:, 0], want, atol=5e-3)
        np.testing.assert_allclose(radiance_sh9(coeffs, n)[:, 0], sh_basis(n)[:, k] + 1.0, atol=5e-3)


def test_sh_irradiance_close_to_brute_force_and_rotates():
    img = smooth_map()
    n = pixel_grid_bearings(16, 8).reshape(-1, 3)
    c = project_sh9(img)
    bf = brute_irradiance(img, n)
    assert np.max(np.abs(irradiance_sh9(c, n) - bf) / bf) < 0.03
    assert irradiance_map(c, 32, 16).shape == (16, 32, 3)
    r = rotation_from_rotvec([0.4, -0.9, 0.3])
    rotated = project_sh9(rotate_equirect(img, r))      # out(d) = img(R d)
    np.testing.assert_allclose(rotate_sh9(c, r.T), rotated, atol=2e-3 * np.abs(c).max())
    with pytest.raises(ValueError):
        project_sh9(np.full((8, 16, 3), np.nan))


# ---------------------------------------------------------------------------------------------
# GGX prefilter


def test_prefilter_conserves_constant_and_energy():
    ch = prefilter_ggx(np.full((128, 256, 3), 2.0, np.float32))
    assert [m.shape[1] for m in ch.mips] == [256, 128, 64, 32, 16, 8]
    np.testing.assert_allclose(ch.roughness, np.linspace(0, 1, 6))
    for m in ch.mips:
        np.testing.assert_allclose(m, 2.0, rtol=1e-4)
    img = np.zeros((128, 256, 3), np.float32)
    img[40, 100] = 1.0 / row_solid_angles(256, 128)[40]           # ∫ L dω = 1
    peaks = []
    for m in prefilter_ggx(img).mips:
        h, w = m.shape[:2]
        assert (m[..., 0] * row_solid_angles(w, h)[:, None]).sum() == pytest.approx(1.0, rel=0.06)
        peaks.append(m.max())
    assert all(a > b for a, b in zip(peaks, peaks[1:]))        # rougher = blurrier


def test_prefilter_level_matches_direct_sum():
    rng = np.random.default_rng(1)
    src = rng.uniform(0.5, 1.5, (16, 32, 3)).astype(np.float32)
    out = prefilter_level(src, 0.6)
    d = pixel_grid_bearings(32, 16).reshape(-1, 3)
    om = np.repeat(row_solid_angles(32, 16), 32)
    alpha = 0.36
    for j, i in [(3, 5), (8, 0), (12, 31)]:
        nrm = d[j * 32 + i]
        c = d @ nrm
        wgt = ggx_d(0.5 * (1 + c), alpha) * np.maximum(c, 0) * om
        want = wgt @ src.reshape(-1, 3) / wgt.sum()
        np.testing.assert_allclose(out[j, i], want, rtol=1e-4)


def test_prefilter_is_fast_and_round_trips(tmp_path):
    img = smooth_map(1024, 512)
    t = time.perf_counter()
    ch = prefilter_ggx(img, base_width=256)
    elapsed = time.perf_counter() - t
    print(f"GGX chain 256×128 base: {elapsed:.2f} s")
    assert elapsed < 5.0
    ch.save(tmp_path / "g.npz")
    back = GGXChain.load(tmp_path / "g.npz")
    for a, b in zip(ch.mips, back.mips):
        np.testing.assert_array_equal(a, b)
    assert back.level_for(0.5) == pytest.approx(2.5)


# ---------------------------------------------------------------------------------------------
# choosing frames


def line_traj(n=40, length=4.0, jitter=0.0):
    t = np.linspace(0, 1, n)
    c = np.c_[t * length, np.full(n, 1.5), np.zeros(n)]
    c += np.random.default_rng(0).normal(size=c.shape) * jitter
    return Trajectory(np.arange(n) / 30.0, np.repeat(np.eye(3)[None], n, 0), c)


def test_segments_by_arc_length_and_default_count():
    traj = line_traj()
    b = segment_bounds(traj, 4)
    assert b[0][0] == 0 and b[-1][1] == 40 and all(s < e for s, e in b)
    assert all(b[k][1] == b[k + 1][0] for k in range(3))
    assert [e - s for s, e in b] == [10, 10, 10, 10]
    assert default_segments(traj) == 4                               # 4 m at 1 m spacing
    assert default_segments(line_traj(length=0.02)) == 1             # barely moves: one probe
    assert default_segments(line_traj(length=100.0)) == 8            # capped
    assert len(segment_bounds(line_traj(5), 9)) == 5                 # never an empty segment
    with pytest.raises(InputError):
        segment_bounds(traj, 0)


def test_choose_prefers_sharp_unclipped_frames():
    traj = line_traj()
    sharp = np.ones(40)
    sharp[12] = 1.8
    clipped = np.zeros(40)
    clipped[5] = 0.5
    ch = choose_probe_frames(traj, 2, sharpness=sharp, clipped_fraction=clipped)
    assert ch[0].frame == 12 and abs(ch[1].frame - 29.5) <= 1
    assert all(c.frame != 5 for c in ch)
    middles = [c.frame for c in choose_probe_frames(traj, 4)]
    assert np.abs(np.array(middles) - [4.5, 14.5, 24.5, 34.5]).max() <= 0.5
    with pytest.raises(InputError):
        choose_probe_frames(traj, 2, sharpness=np.ones(3))


def test_nearest_probe_and_bad_position(tmp_path):
    probes = [{"index": k, "position": [float(k), 1.5, 0.0]} for k in range(3)]
    assert nearest_probe(probes, [1.2, 1.0, 0.3])["index"] == 1
    assert nearest_probe({"probes": probes}, [9, 0, 0])["index"] == 2
    for bad in ([0, 0], [np.nan, 0, 0]):
        with pytest.raises(InputError):
            nearest_probe(probes, bad)
    with pytest.raises(InputError, match="panocomp light"):
        load_probes(tmp_path)


# ---------------------------------------------------------------------------------------------
# the nadir hole


def test_fill_hole_only_changes_the_hole_and_blends_the_ring():
    img = (smooth_map(256, 128, 3) * 120).astype(np.uint8)
    hole = nadir_mask(256, 128, 20.0)
    assert hole[-1].all() and not hole[: 128 * 7 // 9 - 2].any()
    dirty = img.copy()
    dirty[hole] = [255, 0, 255]
    out = fill_hole(dirty, hole)
    np.testing.assert_array_equal(out[~hole], img[~hole])
    ring = img[(~hole) & (pixel_grid_bearings(256, 128)[..., 1] < -np.cos(np.deg2rad(28)))]
    filled = out[hole].astype(float)
    assert np.all(filled.mean(0) > ring.min(0) - 5) and np.all(filled.mean(0) < ring.max(0) + 5)
    assert np.abs(filled - [255, 0, 255]).max(axis=1).min() > 40    # no magenta left
    with pytest.raises(InputError):
        fill_hole(img, np.ones((128, 256), bool))


# ---------------------------------------------------------------------------------------------
# building probes from a video


@pytest.fixture(scope="module")
def rotating_video(tmp_path_factory):
    """A video whose frames are the analytic world seen by rotated cameras along a 3 m line."""
    from panocomp.engine.video import VideoWriter

    base = tmp_path_factory.mktemp("probes")
    world = (np.clip(smooth_map(256, 128, 5) * 0.45, 0, 1) * 255).astype(np.uint8)
    rng = np.random.default_rng(4)
    n = 12
    rots = np.stack([rotation_from_rotvec(rng.normal(size=3) * 0.25) for _ in range(n)])
    with VideoWriter(base / "v.mp4", 256, 128, 10.0, crf=10) as vw:
        for r in rots:
            vw.write(rotate_equirect(world, r))
    traj = Trajectory(np.arange(n) / 10.0, rots,
                      np.c_[np.linspace(0, 3, n), np.full(n, 1.5), np.zeros(n)])
    return base / "v.mp4", traj, world


def test_build_probes_outputs_world_aligned_hdr(rotating_video, tmp_path):
    from panocomp.engine.io import read_hdr_image

    video, traj, world = rotating_video
    t = time.perf_counter()
    doc = build_probes(video, traj, tmp_path / "p", n_segments=3, nadir_mask_deg=15, up=[0, 1, 0],
                       itm_method="gamma")
    print(f"3 probes from a 256×128 video: {time.perf_counter() - t:.2f} s")
    on_disk = json.loads((tmp_path / "p" / "probes.json").read_text())
    assert on_disk == json.loads(json.dumps(doc)) and list(on_disk)[0] == "schema_version"
    assert len(doc["probes"]) == 3
    lin_world = (world.astype(np.float32) / 255.0) ** 2.2
    keep = pixel_grid_bearings(256, 128)[..., 1] > -np.cos(np.deg2rad(25))
    for pr in doc["probes"]:
        assert pr["segment"][0] <= pr["frame"] < pr["segment"][1]
        hdr = read_hdr_image(tmp_path / "p" / pr["exr"])
        assert hdr.shape == (128, 256, 3)
        err = np.abs(hdr - lin_world)[keep]
        assert np.median(err) < 0.01                              # world-aligned
        ch = GGXChain.load(tmp_path / "p" / pr["ggx"])
        assert len(ch.mips) == len(pr["ggx_roughness"]) == 6
        sh = np.asarray(pr["sh9"])
        assert sh.shape == (9, 3) and np.all(np.isfinite(sh))
        np.testing.assert_allclose(pr["position"], traj.centres[pr["frame"]], atol=1e-9)
    assert doc["probes"][0]["position"][0] < doc["probes"][-1]["position"][0]
    assert nearest_probe(tmp_path / "p", [3.0, 1.5, 0])["index"] == 2


def test_occluded_frames_are_measured_and_avoided(tmp_path):
    """A dark shape passing the rotating camera in frames 9–12: those frames score as occluded
    (the static world is found through stabilisation) and the probe avoids them."""
    from panocomp.engine.video import VideoWriter
    from panocomp.lighting.probes import frame_quality

    world = (np.clip(smooth_map(256, 128, 7) * 0.45, 0, 1) * 255).astype(np.uint8)
    rng = np.random.default_rng(2)
    n = 22
    rots = np.stack([rotation_from_rotvec(rng.normal(size=3) * 0.3) for _ in range(n)])
    with VideoWriter(tmp_path / "occ.mp4", 256, 128, 10.0, crf=12) as vw:
        for i, r in enumerate(rots):
            frame = rotate_equirect(world, r)
            if 9 <= i <= 12:
                frame[30:90, 60 + 4 * i:140 + 4 * i] = 12    # about a fifth of the view
            vw.write(frame)
    q = frame_quality(tmp_path / "occ.mp4", rotations=rots)
    occ = q["occluded"]
    assert occ.shape == (n,) and np.all(np.isfinite(occ))
    assert np.all(occ[9:13] > 0.08), occ
    assert np.all(np.delete(occ, range(9, 13)) < 0.03), occ
    traj = Trajectory(np.arange(n) / 10.0, rots, np.c_[np.linspace(0, 0.5, n), np.zeros(n), np.zeros(n)])
    plain = choose_probe_frames(traj, 1, q["sharpness"], q["clipped"])[0].frame
    aware = choose_probe_frames(traj, 1, q["sharpness"], q["clipped"], occ)[0].frame
    assert 9 <= plain <= 12 or aware == plain     # the middle frame is occluded …
    assert not 9 <= aware <= 12                    # … and is not chosen once occlusion counts
    with pytest.raises(InputError, match="rotations"):
        frame_quality(tmp_path / "occ.mp4", rotations=rots[:5])


def test_a_blank_probe_frame_keeps_its_codes_and_says_why():
    ldr = np.full((8, 16, 3), 128, np.uint8)                 # one flat colour: nothing to expand
    hdr, method = probe_hdr(ldr, "blend")
    assert method.startswith("inverse srgb (")
    np.testing.assert_allclose(hdr[1, 1], srgb_eotf(128 / 255), rtol=1e-5)
    curve = parse_response("shoulder:8")                     # the camera's own curve when it has one
    hdr, method = probe_hdr(ldr, "blend", curve)
    assert method.startswith("inverse shoulder:8 (")
    np.testing.assert_allclose(hdr[1, 1], curve.decode(np.full(3, 128 / 255)), rtol=1e-5)
    with pytest.raises(InputError, match="ITM method"):
        probe_hdr(ldr, "sharpen")
