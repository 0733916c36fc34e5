"""Probes from the user's own HDR panorama (``settings.hdri``) instead of the recovered HDR.

:func:`replace_probe_maps` runs after lighting.probes.build_probes (which chose the probe frames and
wrote their maps): each probe frame is read and stabilised again (its ``rotation_world_from_camera``),
the HDRI is aligned to all of them at once (lighting.hdri_align: one rotation, the nadir hole and
the user's mask left out) and written in each probe's place — ``probe_XX.exr``, its GGX mips and
SH9 — scaled to that frame's exposure. The HDRI was shot at one place, so every probe gets the same
light, turned into the levelled world; what the 8-bit frames clip (the sun, lamps) now comes from
a real measurement. probes.json records the file, the rotation, the scales and the residual.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from panocomp.engine.errors import InputError

HDRI_EXTENSIONS = (".exr", ".hdr")


def read_hdri(path: str | os.PathLike) -> np.ndarray:
    """The user's HDR panorama (.exr / .hdr), float32 RGB; one clear line for anything else."""
    from panocomp.engine.io import read_hdr_image
    from panocomp.engine.io.image import check_equirect_size

    p = Path(path)
    if p.suffix.lower() not in HDRI_EXTENSIONS:
        raise InputError("the HDRI must be an HDR panorama (.exr or .hdr); an 8-bit image has "
                         "no more light in it than the video", p)
    img = read_hdr_image(p)
    check_equirect_size(img, p)
    if not np.all(np.isfinite(img)) or float(img.max()) <= 0.0:
        raise InputError("the HDRI has no finite, non-black pixels", p)
    return np.maximum(img, 0.0)


def probe_frames(video, doc: dict, nadir_mask_deg: float, user_mask: np.ndarray | None):
    """(stabilised uint8 frames, usable masks) of the probes in ``doc`` (probes.json)."""
    import cv2

    from panocomp.engine.video import VideoReader

    from .probes import nadir_mask
    from .stabilise import stabilise_frame

    with VideoReader(video) as probe:
        native = (probe.width, probe.height)
    frames, usable = [], []
    for pr in doc["probes"]:
        size = tuple(int(v) for v in pr["size"])
        with VideoReader(video, size=None if size == native else size) as reader:
            raw = reader.read(int(pr["frame"]))
        hole = nadir_mask(size[0], size[1], nadir_mask_deg)
        if user_mask is not None:
            m = np.asarray(user_mask)
            keep = cv2.resize(m.astype(np.uint8) * 255, size, interpolation=cv2.INTER_AREA) >= 128
            hole |= ~keep
        rot = np.asarray(pr["rotation_world_from_camera"], np.float64)
        frames.append(stabilise_frame(raw, rot))
        usable.append(stabilise_frame(hole.astype(np.float32), rot) < 0.5)
    return frames, usable


def replace_probe_maps(video, probes_dir: str | os.PathLike, hdri_path: str | os.PathLike,
                       nadir_mask_deg: float, user_mask: np.ndarray | None = None,
                       ggx_levels: int | None = None, ggx_base_width: int | None = None,
                       response=None) -> dict:
    """Write the aligned HDRI as every probe's map; returns the alignment report (and updates
    probes.json). ``response``: the footage's camera response (None = sRGB), which decodes the
    frames the HDRI's exposure is matched to. InputError naming the HDRI when it cannot be read or
    aligned."""
    from panocomp.engine.atomic import atomic_write_text
    from panocomp.engine.io import write_exr

    from .hdri_align import align_hdri, aligned_hdri
    from .prefilter import DEFAULT_BASE_WIDTH, DEFAULT_LEVELS, prefilter_ggx
    from .probes import load_probes
    from .sh import project_sh9

    out = Path(probes_dir)
    doc = load_probes(out)
    hdri = read_hdri(hdri_path)
    frames, usable = probe_frames(video, doc, nadir_mask_deg, user_mask)
    if response is not None:
        frames = [response.decode_codes(f) for f in frames]
    alignment = align_hdri(hdri, frames, usable, path=hdri_path)
    for k, pr in enumerate(doc["probes"]):
        size = tuple(int(v) for v in pr["size"])
        hdr = aligned_hdri(hdri, alignment, size, k)
        write_exr(out / pr["exr"], hdr, half=float(hdr.max()) < 60000.0)
        chain = prefilter_ggx(hdr, levels=ggx_levels or DEFAULT_LEVELS,
                              base_width=ggx_base_width or DEFAULT_BASE_WIDTH)
        chain.save(out / pr["ggx"])
        pr["sh9"] = np.round(project_sh9(chain.mips[0]), 9).tolist()
        pr["itm"] = "hdri"
        pr["hdri_scale"] = alignment.scales[k]
    report = {"file": str(hdri_path), **alignment.to_dict()}
    doc["itm"] = ["hdri"]
    doc["hdri"] = report
    atomic_write_text(out / "probes.json", json.dumps(doc, indent=1) + "\n")
    return report
