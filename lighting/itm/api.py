"""HDR recovery (inverse tone mapping) of 8-bit 360° frames: ``recover_hdr``, ``load_ldr``, ``itm_file``.

Methods: ``gamma`` (inverse sRGB only), ``regions`` (expansion.py: inverse sRGB + each clipped
region's hidden energy from what the region is), ``classical`` (classical.py: inverse sRGB +
saturated-blob expansion), ``learned`` (learned.py: ONNX model), ``blend`` (the two blended,
``blend_itm``), ``auto`` = ``AUTO_METHOD``, the benchmark winner.
Output is linear float32 RGB, scaled so that the LDR clip level is 1.0; always finite and ≥ 0.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from panocomp.engine.errors import InputError
from panocomp.engine.project import ITM_METHODS
from panocomp.engine.io.image import HDR_EXTENSIONS

METHODS = ITM_METHODS          # the names project.json accepts (engine.project.model.ItmMethod)
# blend = learned^w · classical^(1−w) per pixel (the same inverse sRGB outside the saturated pixels);
# w by 5-fold cross-validation on the training maps (tools/itm_blend_cv.py: models trained without
# a fold's maps score those; median diffuse si-RMSE + median shadow-share error over the 10
# out-of-fold maps: learned alone 0.369 + 0.196, classical 0.355 + 0.141, w = 0.5 0.252 + 0.091)
# — never on the held-out maps.
BLEND_WEIGHT = 0.5
# Winner of bench/results/lighting.md (python bench/lighting.py, 2026-12-13): on the held-out real
# maps blend / learned / classical / gamma = diffuse si-RMSE 0.168 / 0.266 / 0.326 / 0.531, glossy
# 0.88 / 1.10 / 1.25 / 1.44, shadow-share error 0.050 / 0.098 / 0.112 / 0.319, at 0.28 / 0.14 / 0.14
# / 0.03 s per 1024×512 frame (on the two synthetic held-out rooms learned alone does better:
# diffuse 0.144 and 0.171 against 0.225 and 0.297).
# Leave one map out over all 15 real maps (bench/results/itm_loo.md, 2026-12-17, log-average auto
# exposure): regions 0.263 diffuse / 0.150 shadow share (its parameters never chosen on the map
# scored) against blend 0.247 / 0.043 on the five maps its model never saw (on those five regions
# is 0.233 / 0.169): regions is not better at shadows, so blend stays the default. Its glare model
# (a region's energy extrapolated from the unclipped ring around it, expansion.py item 4) was chosen
# in 0 of 15 folds; forced on it scores 0.331 / 0.163 — not kept.
AUTO_METHOD = "blend"
UNCLIPPED_BELOW = 250          # codes under which no channel is near the clip (another camera's units)


def _as_rgb8(img: np.ndarray, path=None) -> np.ndarray:
    from panocomp.engine.io.image import rgb_channels

    a = np.asarray(img)
    if a.ndim not in (2, 3) or a.shape[0] < 2 or a.shape[1] < 2 or (a.ndim == 3 and a.shape[2] > 4):
        raise InputError(f"expected an (H, W, 3) RGB image, got shape {a.shape}", path)
    a = rgb_channels(a)
    if a.dtype != np.uint8:
        if np.issubdtype(a.dtype, np.floating):
            raise InputError("expected 8-bit LDR codes; a float image is already HDR (linear) and "
                             "needs no inverse tone mapping", path)
        a = np.clip(a, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(a)


def validate_ldr(ldr: np.ndarray, path=None) -> np.ndarray:
    """uint8 (H, W, 3) or an InputError for images with nothing to recover."""
    from panocomp.engine.io.image import check_ldr_frame

    a = _as_rgb8(ldr, path)
    check_ldr_frame(a, path, "recover HDR from")
    return a


def recover_hdr(ldr_uint8_rgb: np.ndarray, method: str = "auto", response=None) -> np.ndarray:
    """(H, W, 3) uint8 → (H, W, 3) float32 linear HDR (clip level 1), never NaN/inf.

    ``response`` (engine.camera_response; None = sRGB): the methods were made for sRGB footage;
    for another camera unclipped light is the camera's own inverse curve and the energy a method
    finds above the sRGB curve is added onto it (:func:`_through_response`; multiplying the
    camera's clip by the method's factor instead made a white card 1.7× too bright on median in
    a synthetic lamp room, bench/results/plane_match_notes.md).
    """
    if method not in METHODS:
        raise InputError(f"unknown ITM method {method!r}; valid: {', '.join(METHODS)}")
    ldr = validate_ldr(ldr_uint8_rgb)
    if method == "auto":
        method = resolve_auto()
    if method == "gamma":
        from .classical import inverse_gamma

        out = inverse_gamma(ldr)
    elif method == "regions":
        from .expansion import expand_regions

        out = expand_regions(ldr)
    elif method == "classical":
        from .classical import classical_itm

        out = classical_itm(ldr)
    elif method == "learned":
        from .learned import learned_itm

        out = learned_itm(ldr)
    else:
        out = blend_itm(ldr)
    out = np.nan_to_num(np.asarray(out, np.float32), nan=0.0, posinf=0.0, neginf=0.0)
    if response is not None and not response.is_srgb:
        out = _through_response(out, ldr, response)
    return np.ascontiguousarray(np.maximum(out, 0.0))


def _through_response(srgb_hdr: np.ndarray, ldr: np.ndarray, response) -> np.ndarray:
    """The sRGB-made recovery on another camera: unclipped pixels by the camera's own inverse curve,
    and in clipped ones the energy the method found above the sRGB curve added onto the camera's
    own clip value, converted to the camera's units by the ratio of the two decodings over the
    unclipped pixels (the method judged that energy against the scene's own content)."""
    from panocomp.engine.camera_response import SRGB
    from panocomp.engine.colour import LUMA

    base = SRGB.decode_codes(ldr).astype(np.float64)
    own = response.decode_codes(ldr).astype(np.float64)
    hdr = np.asarray(srgb_hdr, np.float64)
    unclipped = ldr.max(axis=2) < UNCLIPPED_BELOW
    den = float((base[unclipped] @ LUMA).sum()) if unclipped.any() else 0.0
    k = float((own[unclipped] @ LUMA).sum()) / den if den > 0.0 else 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        lowered = np.where(base > 0.0, own * hdr / np.maximum(base, 1e-12), own)
    out = np.where(hdr >= base, own + k * (hdr - base), lowered)
    return np.nan_to_num(out.astype(np.float32), nan=0.0, posinf=0.0, neginf=0.0)


def geometric_blend(learned: np.ndarray, classical: np.ndarray, weight: float = BLEND_WEIGHT) -> np.ndarray:
    """learned^w · classical^(1−w) per pixel (zero where either is zero), float32."""
    lrn = np.maximum(learned, 1e-8)
    cls = np.maximum(classical, 1e-8)
    out = np.exp(weight * np.log(lrn) + (1.0 - weight) * np.log(cls))
    return np.where(out > 1e-7, out, 0.0).astype(np.float32)


def blend_itm(ldr: np.ndarray, weight: float = BLEND_WEIGHT) -> np.ndarray:
    """The learned and the classical expansion, blended geometrically (see ``BLEND_WEIGHT``)."""
    from .classical import classical_itm
    from .learned import learned_itm

    return geometric_blend(learned_itm(ldr), classical_itm(ldr), weight)


def resolve_auto() -> str:
    """``AUTO_METHOD``, or ``classical`` when the learned model file is missing."""
    if AUTO_METHOD in ("learned", "blend"):
        from .learned import model_available

        if not model_available():
            return "classical"
    return AUTO_METHOD


def load_ldr(path: str | os.PathLike) -> np.ndarray:
    """Read an 8-bit PNG/JPEG (etc.) as uint8 RGB; InputError for HDR files and unusable images."""
    from panocomp.engine.io import read_image

    path = Path(path)
    if path.suffix.lower() in HDR_EXTENSIONS:
        raise InputError("the image is already HDR (linear radiance); it needs no inverse tone "
                         "mapping — use it directly as an environment map", path)
    img = read_image(path)
    if img.dtype != np.uint8:
        raise InputError("the image is already HDR (float pixels); it needs no inverse tone mapping",
                         path)
    return validate_ldr(img, path)


def itm_file(in_path, out_path, method: str = "auto", response: str = "srgb") -> dict:
    """Read an LDR image, recover HDR, write an EXR atomically; returns stats for the CLI.
    ``response``: the camera's curve (engine.camera_response's names, or a response file)."""
    from panocomp.engine.camera_response import parse_response
    from panocomp.engine.io import write_exr

    t0 = time.perf_counter()
    curve = parse_response(response, root=Path.cwd())
    ldr = load_ldr(in_path)
    used = resolve_auto() if method == "auto" else method
    hdr = recover_hdr(ldr, used, response=curve)
    peak = float(hdr.max())
    write_exr(out_path, hdr, half=peak < 60000.0)
    from panocomp.engine.io.image import equirect_aspect_warning

    aspect = equirect_aspect_warning(ldr.shape[1], ldr.shape[0])
    return {"input": str(in_path), "output": str(out_path), "method": used, "camera_response": curve.name,
            "warnings": [aspect] if aspect else [],
            "width": int(ldr.shape[1]), "height": int(ldr.shape[0]),
            "saturated_fraction": float((ldr.max(axis=-1) >= 250).mean()),
            "max": peak, "mean": float(hdr.mean()), "dynamic_range_over_clip": peak,
            "exr_dtype": "half" if peak < 60000.0 else "float32",
            "seconds": round(time.perf_counter() - t0, 3)}
