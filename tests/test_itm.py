"""lighting.itm: classical and learned inverse tone mapping, input validation, never NaN."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from panocomp.engine.errors import InputError
from panocomp.engine.colour import srgb_eotf, srgb_oetf
from panocomp.lighting.itm import itm_file, load_ldr, recover_hdr
from panocomp.lighting.itm.classical import classical_itm, inverse_gamma
from panocomp.lighting.itm.learned import MODEL_PATH, learned_itm, model_available


def _scene(w=256, seed=0):
    """A smooth sky with a small very bright 'sun' and a larger moderately bright window."""
    rng = np.random.default_rng(seed)
    h = w // 2
    yy, xx = np.mgrid[0:h, 0:w]
    hdr = (0.2 + 0.3 * (1 - yy / h))[..., None] * np.array([0.8, 0.9, 1.1]) * rng.uniform(0.9, 1.1, (h, w, 1))
    hdr[(yy - 20) ** 2 + (xx - 60) ** 2 < 16] = 500.0
    hdr[50:70, 150:190] = 3.0
    return hdr.astype(np.float32)


def _ldr(hdr):
    return np.clip(np.round(255 * srgb_oetf(np.clip(hdr, 0, 1))), 0, 255).astype(np.uint8)


def test_classical_expands_saturated_and_keeps_the_rest():
    ldr = _ldr(_scene())
    out = classical_itm(ldr)
    lin = inverse_gamma(ldr)
    assert out.dtype == np.float32 and np.all(np.isfinite(out)) and out.min() >= 0
    sat = ldr.max(-1) >= 250
    unsat = ldr.max(-1) < 230
    assert out[sat].max() > 1.5
    assert np.allclose(out[unsat], lin[unsat], atol=1e-6)
    assert np.allclose(lin, srgb_eotf(ldr / 255.0), atol=1e-6)
    # the small bright blob gets more per-pixel boost than the big window
    assert out[18:23, 58:63].mean() > out[52:68, 152:188].mean()


def test_classical_is_monotone_in_the_code():
    ramp = np.tile(np.arange(256, dtype=np.uint8)[None, :, None], (8, 1, 3))
    out = classical_itm(ramp)[4, :, 0]
    assert np.all(np.diff(out[:250]) >= 0)
    assert np.all(np.isfinite(out))


def test_methods_give_finite_nonnegative_hdr():
    ldr = _ldr(_scene())
    for m in ("gamma", "regions", "classical", "auto"):
        out = recover_hdr(ldr, m)
        assert out.shape == ldr.shape and out.dtype == np.float32
        assert np.all(np.isfinite(out)) and out.min() >= 0


@pytest.mark.parametrize("size", [(128, 256), (125, 250)])
def test_expand_keeps_each_cells_energy(size):
    """The learned model predicts each cell's saturated energy; the full-resolution map must carry it."""
    from panocomp.engine.geometry import row_solid_angles
    from panocomp.lighting.itm import features as F

    h, w = size
    ldr = _ldr(_scene(w))[:h]
    lin, mask = F.linearise(ldr), F.soft_mask(ldr)
    _, m_low, _ = F.lowres_stack(ldr, lin)
    rng = np.random.default_rng(1)
    y = (1.0 + rng.uniform(0.0, 50.0, (F.MODEL_H, F.MODEL_W, 3)) * (m_low[..., None] > 0)).astype(np.float32)
    out = F.expand(lin, mask, y)
    assert np.all(np.isfinite(out)) and out.min() >= 0
    unsat = mask == 0
    assert np.array_equal(out[unsat], lin[unsat])
    sa = np.broadcast_to(row_solid_angles(w, h)[:, None], (h, w))[..., None]
    got = float(((out - lin) * sa).sum())
    want = float(((m_low[..., None] * (y - 1.0)) * row_solid_angles(F.MODEL_W, F.MODEL_H)[:, None][..., None]).sum())
    assert got == pytest.approx(want, rel=0.03)
    # a barely saturated cell's large y stays in that cell, not on its neighbours' saturated pixels
    big = np.full((512, 1024, 3), 100, np.uint8)
    big[200:208, 400:408] = 255                      # cell (25, 50) fully saturated
    big[200:208, 408] = 255                          # cell (25, 51): one column of 8
    lin, mask = F.linearise(big), F.soft_mask(big)
    y = np.ones((F.MODEL_H, F.MODEL_W, 3), np.float32)
    y[25, 50], y[25, 51] = 3.0, 1.0 + 2.0 * 8        # the same extra energy in both cells
    out = F.expand(lin, mask, y) - lin
    assert out[200:208, 400:408].sum() == pytest.approx(out[200:208, 408].sum(), rel=0.02)


@pytest.mark.skipif(not model_available(), reason=f"learned model not trained yet ({MODEL_PATH})")
def test_learned_model_runs_on_256x128():
    ldr = _ldr(_scene())
    out = learned_itm(ldr)
    assert out.shape == (128, 256, 3) and np.all(np.isfinite(out)) and out.min() >= 0
    unsat = ldr.max(-1) < 230
    assert np.allclose(out[unsat], inverse_gamma(ldr)[unsat], atol=1e-6)
    assert out[ldr.max(-1) == 255].max() > 1.0
    out2 = recover_hdr(ldr, "learned")
    assert np.array_equal(out, out2)


def test_bad_inputs_raise_input_error(tmp_path):
    import cv2

    black = tmp_path / "black.png"
    white = tmp_path / "white.jpg"
    cv2.imwrite(str(black), np.zeros((32, 64, 3), np.uint8))
    cv2.imwrite(str(white), np.full((32, 64, 3), 255, np.uint8))
    with pytest.raises(InputError, match="all black") as e:
        load_ldr(black)
    assert e.value.path == str(black)
    with pytest.raises(InputError, match="all white") as e:
        load_ldr(white)
    assert "white.jpg" in str(e.value)
    flat = tmp_path / "grey.png"
    cv2.imwrite(str(flat), np.full((32, 64, 3), (90, 120, 200), np.uint8))
    with pytest.raises(InputError, match="one flat colour"):
        load_ldr(flat)
    tiny = tmp_path / "tiny.png"
    cv2.imwrite(str(tiny), np.random.default_rng(0).integers(0, 256, (4, 8, 3)).astype(np.uint8))
    with pytest.raises(InputError, match="too small") as e:
        load_ldr(tiny)
    assert "4" in e.value.message and e.value.path == str(tiny)
    from panocomp.engine.io import write_exr

    exr = tmp_path / "env.exr"
    write_exr(exr, np.ones((8, 16, 3), np.float32))
    with pytest.raises(InputError, match="already HDR"):
        load_ldr(exr)
    with pytest.raises(InputError, match="already HDR"):
        itm_file(exr, tmp_path / "out.exr")
    with pytest.raises(InputError):
        load_ldr(tmp_path / "missing.png")
    with pytest.raises(InputError, match="already HDR"):
        recover_hdr(np.ones((8, 16, 3), np.float32))
    with pytest.raises(InputError, match="unknown ITM method"):
        recover_hdr(_ldr(_scene(64)), "magic")
    assert not (tmp_path / "out.exr").exists()


def test_itm_file_writes_exr(tmp_path):
    import cv2

    from panocomp.engine.io import read_hdr_image

    ldr = _ldr(_scene())
    src = tmp_path / "frame.png"
    cv2.imwrite(str(src), ldr[..., ::-1])
    stats = itm_file(src, tmp_path / "frame.exr", method="classical")
    out = read_hdr_image(tmp_path / "frame.exr")
    assert out.shape == ldr.shape and np.all(np.isfinite(out))
    assert stats["method"] == "classical" and stats["max"] > 1.0
    assert np.allclose(load_ldr(src), ldr)


@pytest.mark.skipif(not model_available(), reason=f"learned model not trained yet ({MODEL_PATH})")
def test_blend_is_the_geometric_mean_of_learned_and_classical():
    from panocomp.lighting.itm.api import BLEND_WEIGHT

    ldr = _ldr(_scene())
    lrn, cls, out = learned_itm(ldr), classical_itm(ldr), recover_hdr(ldr, "blend")
    unsat = ldr.max(-1) < 230
    assert np.allclose(out[unsat], inverse_gamma(ldr)[unsat], rtol=1e-5, atol=1e-7)
    sat = ldr.max(-1) >= 250
    want = lrn[sat] ** BLEND_WEIGHT * cls[sat] ** (1 - BLEND_WEIGHT)
    np.testing.assert_allclose(out[sat], want, rtol=1e-4)
    lo, hi = np.minimum(lrn, cls), np.maximum(lrn, cls)
    assert np.all(out >= lo * (1 - 1e-5) - 1e-7) and np.all(out <= hi * (1 + 1e-5) + 1e-7)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(arrays(np.uint8, st.tuples(st.integers(16, 24), st.integers(32, 48), st.just(3))),
       st.sampled_from(["gamma", "regions", "classical", "learned", "blend", "auto"]))
def test_recover_hdr_never_nan(img, method):
    if method in ("learned", "blend") and not model_available():
        method = "classical"
    try:
        out = recover_hdr(img, method)
    except InputError:
        flat = int((img.reshape(-1, 3).max(0).astype(int) - img.reshape(-1, 3).min(0)).max()) <= 2
        assert img.max() <= 3 or img.min() >= 252 or flat
        return
    assert out.shape == img.shape and np.all(np.isfinite(out)) and out.min() >= 0


@pytest.mark.parametrize("fill", [0, 255])
def test_pathological_saturation_patterns(fill):
    img = np.full((16, 32, 3), fill, np.uint8)
    img[::2, ::3] = 255 - fill
    for m in ("gamma", "regions", "classical", *(("learned", "blend") if model_available() else ())):
        out = recover_hdr(img, m)
        assert np.all(np.isfinite(out)) and out.min() >= 0


# --- regions (lighting/itm/expansion.py) -------------------------------------------------------

def test_regions_is_the_inverse_response_where_nothing_clips():
    """Never worse than doing nothing: no clipped pixel, no expansion (within 1 %: exactly)."""
    from panocomp.lighting.itm.expansion import expand_regions

    rng = np.random.default_rng(3)
    ldr = np.clip(_ldr(_scene()) * 0.9, 0, 249).astype(np.uint8)        # up to code 249: no clip
    ldr[10:20, 10:40] = rng.integers(230, 250, (10, 30, 3))             # nearly clipped, not clipped
    out = recover_hdr(ldr, "regions")
    np.testing.assert_allclose(out, inverse_gamma(ldr), rtol=0.01, atol=0)
    assert np.array_equal(expand_regions(ldr), inverse_gamma(ldr))


def test_regions_expands_only_clipped_pixels_and_compact_sources_most():
    from panocomp.lighting.itm.expansion import expand_regions

    ldr = _ldr(_scene())
    out, lin = expand_regions(ldr), inverse_gamma(ldr)
    clipped = ldr.max(-1) >= 250
    assert np.array_equal(out[~clipped], lin[~clipped])
    assert out.dtype == np.float32 and np.all(np.isfinite(out)) and out.min() >= 0
    # the small white sun hides far more per pixel than the 3× window (same law, decided by size)
    assert out[18:23, 58:63].mean() > 2 * out[52:68, 152:188].mean() > 2 * 1.0
    # the expansion ramps up from the rim: deepest pixel of the sun brightest, rim near the clip
    sun = out[..., 0][14:27, 54:67]
    r, c = np.unravel_index(np.argmax(sun), sun.shape)
    assert abs(r + 14 - 20) <= 1 and abs(c + 54 - 60) <= 1
    assert out[20, 57, 0] < 0.5 * sun.max()


def test_regions_caps_a_wide_clipped_sky():
    """A broad sky just over the clip is no sun: its energy stays within Γ × the rest's."""
    from panocomp.engine.geometry import row_solid_angles
    from panocomp.lighting.itm.expansion import DEFAULT_PARAMS, expand_regions

    h, w = 128, 256
    hdr = np.full((h, w, 3), 0.2, np.float32)
    hdr[: h // 3] = 1.3                                             # an overcast sky over the clip
    ldr = _ldr(hdr)
    out = expand_regions(ldr)
    sa = row_solid_angles(w, h)[:, None]
    y = out.mean(-1) * sa
    sky = ldr.max(-1) >= 250
    assert y[sky].sum() <= DEFAULT_PARAMS.energy_cap * y[~sky].sum() * 1.0001
    assert np.all(np.isfinite(out)) and out[sky].max() < 1e3


def test_region_depth_is_the_angle_to_the_unclipped_rim_across_the_seam():
    from panocomp.lighting.itm.regions import find_regions

    h, w = 64, 128
    ldr = np.full((h, w, 3), 100, np.uint8)
    ldr[28:36, -4:] = 255                                           # one blob across u = 0
    ldr[28:36, :4] = 255
    reg = find_regions(ldr, inverse_gamma(ldr))
    assert reg.n == 1 and reg.white[1] == pytest.approx(1.0)
    px = np.pi / h
    assert reg.depth_max[1] == pytest.approx(3.5 * px, rel=0.15)     # 4 px from the rim, less ½
    assert reg.depth[32, 0] == pytest.approx(reg.depth[32, -1], rel=1e-6)
    assert reg.omega[1] == pytest.approx(64 * (2 * np.pi / w) * px, rel=0.02)


def _glare_scene(w=256, p=3.0, core_deg=3.0, amp=2.0):
    """A grey sky and a source at (row h/3, col w/3) whose radiance falls off as
    amp · (max(θ, θ_c) / 10°)^−p — a compact source in its own radial glare; its bearing."""
    from panocomp.engine.geometry import pixel_grid_bearings

    h = w // 2
    dirs = pixel_grid_bearings(w, h)
    c = dirs[h // 3, w // 3]
    th = np.arccos(np.clip(dirs @ c, -1, 1))
    prof = amp * (np.maximum(th, np.deg2rad(core_deg)) / np.deg2rad(10.0)) ** -p
    hdr = (0.05 + prof)[..., None] * np.ones(3)
    return hdr.astype(np.float32), c


def test_glare_fit_finds_a_radial_falloff_around_a_source_and_none_around_a_sky():
    from panocomp.lighting.itm.regions import find_regions

    hdr, c = _glare_scene()
    ldr = _ldr(hdr)
    reg = find_regions(ldr, inverse_gamma(ldr), glare=True)
    assert reg.n == 1
    assert np.degrees(np.arccos(np.clip(reg.centre[1] @ c, -1, 1))) < 1.5      # within a pixel or two
    assert reg.ring_q[1] > 0.9                                                   # the ring falls off radially
    flat = np.full((128, 256, 3), 0.2, np.float32)
    flat[:40] = 1.5                                                              # a broad clipped sky
    ldr2 = _ldr(flat)
    reg2 = find_regions(ldr2, inverse_gamma(ldr2), glare=True)
    assert reg2.n == 1 and reg2.ring_q[1] < 0.1


def test_glare_ratio_recovers_the_clipped_energy_of_a_matching_profile():
    from panocomp.engine.geometry import row_solid_angles
    from panocomp.lighting.itm.expansion import ExpansionParams, glare_ratio
    from panocomp.lighting.itm.regions import find_regions

    hdr, _ = _glare_scene()
    ldr = _ldr(hdr)
    reg = find_regions(ldr, inverse_gamma(ldr), glare=True)
    sa = row_solid_angles(256, 128)[:, None]
    m = reg.labels == 1
    true_ratio = float((hdr.mean(-1) * sa)[m].sum()) / reg.clip_energy[1]
    est = glare_ratio(reg, ExpansionParams(glare_slope=3.0, core_deg=3.0))[1]
    assert true_ratio > 5 and 0.5 < est / true_ratio < 2.0
    # a shallower assumed slope extrapolates less energy
    assert glare_ratio(reg, ExpansionParams(glare_slope=2.0, core_deg=3.0))[1] < est


def test_regions_with_the_glare_model_puts_the_energy_at_the_fitted_centre():
    from panocomp.engine.geometry import pixel_grid_bearings
    from panocomp.lighting.itm.expansion import ExpansionParams, expand_regions

    hdr, c = _glare_scene()
    ldr = _ldr(hdr)
    out = expand_regions(ldr, ExpansionParams(glare_slope=3.0, core_deg=3.0, energy_cap=float("inf")))
    lin = inverse_gamma(ldr)
    clipped = ldr.max(-1) >= 250
    assert np.array_equal(out[~clipped], lin[~clipped]) and np.all(np.isfinite(out))
    y = out.mean(-1)
    peak = pixel_grid_bearings(256, 128)[np.unravel_index(np.argmax(y), y.shape)]
    assert np.degrees(np.arccos(np.clip(peak @ c, -1, 1))) < 1.5
    # off by default: the defaults' output is unchanged by the fit
    assert np.array_equal(expand_regions(ldr), expand_regions(ldr, ExpansionParams(glare_slope=0.0)))
