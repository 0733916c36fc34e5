"""The training data of the learned inverse tone mapper (tools/train_itm.py): HDR maps (the shared
real maps less the benchmark's hold-out, synthetic-room renders, procedural skies and rooms) and
LDR samples made from them the way a camera would (rotation, auto exposure, camera curve, clip,
8 bit). The module docstring of train_itm.py says how each choice was made."""
from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path

import numpy as np

from panocomp.engine.colour import LUMA
from panocomp.engine.geometry import rotate_equirect, rotation_from_rotvec
from panocomp.engine.io import read_hdr_image
from panocomp.lighting.hdr_metrics import downsample_env
from panocomp.lighting.itm import features as F

ROOT = Path(__file__).resolve().parents[1]
HDR_DIR = ROOT.parent / "shared" / "assets" / "hdr"
# Never read by this script: the benchmark's "never seen in training" maps.
HOLDOUT = ["venice.hdr", "immenstadter_horn_1k.hdr", "hall.hdr", "forest_slope_1k.hdr",
           "empty_warehouse_01_1k.hdr"]
SYNTH_SEEDS = [(101, "sun"), (102, "lamp"), (103, "sun"), (104, "lamp"), (105, "sun"), (106, "lamp")]


def load_maps(use_synth: bool, log, exclude: tuple[str, ...] = ()) -> list[tuple[str, np.ndarray]]:
    maps = []
    files = sorted(p for p in HDR_DIR.glob("*") if p.suffix.lower() in (".hdr", ".exr"))
    for p in files:
        if p.name in HOLDOUT or p.name in exclude:
            continue
        img = read_hdr_image(p)
        if img.shape[:2] != (512, 1024):
            img = downsample_env(img, 1024) if img.shape[1] >= 1024 else _upsize(img)
        maps.append((p.name, img))
    log(f"real training maps: {[n for n, _ in maps]}")
    if use_synth:
        from panocomp.engine.gl_context import gl_unavailable_reason
        from panocomp.engine.synth import render_synthetic

        why = gl_unavailable_reason()
        if why:
            log(f"no synthetic renders (no GL: {why})")
        else:
            with tempfile.TemporaryDirectory() as tmp:
                for seed, light in SYNTH_SEEDS:
                    out = Path(tmp) / f"s{seed}"
                    render_synthetic(out, path="circle", frames=2, width=1024, seed=seed, light=light,
                                     samples=1, env_width=1024, crf=28)
                    for k, exr in enumerate(sorted((out / "env").glob("*.exr"))):
                        maps.append((f"synth_{light}_s{seed}_f{k}", read_hdr_image(exr)))
            log(f"synthetic maps: {len(maps) - len(files) + len(HOLDOUT) + len(exclude)}")
    return maps


def _upsize(img):
    import cv2

    return cv2.resize(img, (1024, 512), interpolation=cv2.INTER_LINEAR)


def _srgb_oetf32(y: np.ndarray) -> np.ndarray:
    y = np.clip(y, 0.0, 1.0).astype(np.float32)
    return np.where(y <= 0.0031308, 12.92 * y, 1.055 * np.power(np.maximum(y, 0.0031308), 1 / 2.4) - 0.055)


def camera_curve(x: np.ndarray, rng) -> tuple[np.ndarray, str]:
    """8-bit codes through a random camera curve (sRGB / pure gamma / Reinhard shoulder + sRGB)."""
    kind = rng.choice(["srgb", "gamma", "reinhard"], p=[0.4, 0.3, 0.3])
    x = np.maximum(x, 0.0).astype(np.float32)
    if kind == "srgb":
        e = _srgb_oetf32(x)
        name = "srgb"
    elif kind == "gamma":
        g = rng.uniform(1.8, 2.4)
        e = np.power(np.clip(x, 0, 1), np.float32(1.0 / g))
        name = f"gamma{g:.2f}"
    else:
        w = np.float32(rng.uniform(2.0, 24.0))
        y = x * (1.0 + x / (w * w)) / (1.0 + x)
        e = _srgb_oetf32(y)
        name = f"reinhard{w:.1f}"
    return np.clip(np.round(255.0 * e), 0, 255).astype(np.uint8), name


def _median_luma(img: np.ndarray) -> float:
    lum = img @ LUMA.astype(np.float32)
    med = float(np.median(lum))
    return med if med > 0 else max(float(lum.mean()), 1e-6)


def mix_wedge(hdr: np.ndarray, other: np.ndarray, rng) -> np.ndarray:
    """``hdr`` with a full-height wedge (54–180° of longitude) of ``other``, both at one median
    luminance: new combinations of lights and surroundings, so the model cannot learn a map by heart."""
    h, w = hdr.shape[:2]
    if other.shape[:2] != (h, w):
        other = _upsize(other) if (h, w) == (512, 1024) else downsample_env(other, w)
    out = hdr * np.float32(1.0 / _median_luma(hdr))
    other = np.roll(other, int(rng.integers(0, w)), axis=1) * np.float32(1.0 / _median_luma(other))
    width = int(rng.uniform(0.15, 0.5) * w)
    cols = (int(rng.integers(0, w)) + np.arange(width)) % w
    out[:, cols] = other[:, cols]
    return out


def make_sample(hdr: np.ndarray, rng) -> np.ndarray:
    """One (8, 64, 128) float32 sample: lin_low (3), soft mask, white mask, ground truth (3)."""
    h, w = hdr.shape[:2]
    img = np.roll(hdr, int(rng.integers(0, w)), axis=1)            # yaw: exact column roll
    if rng.random() < 0.5:                                          # small pitch/roll
        rv = np.array([rng.normal(0, 0.08), 0.0, rng.normal(0, 0.08)])
        img = rotate_equirect(img, rotation_from_rotvec(rv))
    if rng.random() < 0.5:
        img = img[:, ::-1]
    if rng.random() < 0.25:
        img = downsample_env(img, w // 2)
    img = np.ascontiguousarray(img, dtype=np.float32)
    med = _median_luma(img)
    key = math.exp(rng.uniform(math.log(0.08), math.log(0.45)))
    x = img * np.float32(key / med)
    ldr, _ = camera_curve(x, rng)
    lin_low, m_low, w_low = F.lowres_stack(ldr)
    gt_low = downsample_env(x, F.MODEL_W)
    return np.concatenate([lin_low, m_low[..., None], w_low[..., None], gt_low], -1).transpose(2, 0, 1)


DEFAULT_PROCEDURAL_SHARE = 0.4
"""Share of the samples drawn from the procedural maps when there are any."""


def map_source(name: str) -> str:
    return "synth" if name.startswith("synth_") else "procedural" if name.startswith("proc_") else "real"


def source_shares(procedural: float) -> dict[str, float]:
    """Sample shares per kind of map: ``procedural``, the rest 3:1 real maps : renders."""
    rest = 1.0 - procedural
    return {"real": 0.75 * rest, "synth": 0.25 * rest, "procedural": procedural}


def add_procedural(maps, count: int, seed: int, log) -> None:
    """``count`` maps of tools/procedural_env.py (outdoor sun/sky/clouds, indoor windows/lamps)."""
    from procedural_env import procedural_map

    rng = np.random.default_rng(seed + 7919)
    for i in range(count):
        kind, img = procedural_map(rng, 1024)
        maps.append((f"proc_{kind}_{i:03d}", img))
    log(f"procedural maps: {count}")


def build_dataset(maps, n: int, seed: int, max_seconds: float, log,
                  procedural_share: float = DEFAULT_PROCEDURAL_SHARE, mix: float = 0.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    kinds = np.array([map_source(name) for name, _ in maps])
    if not np.any(kinds == "procedural"):   # every map equally often (how the shipped model was trained)
        order = rng.permutation(np.resize(np.arange(len(maps)), n))
    else:
        shares = source_shares(procedural_share)
        weight = np.array([shares[k] / np.sum(kinds == k) for k in kinds])
        order = rng.choice(len(maps), size=n, p=weight / weight.sum())
    out = []
    t0 = time.time()
    for i, k in enumerate(order):
        hdr = maps[k][1]
        if mix and rng.random() < mix:
            hdr = mix_wedge(hdr, maps[int(rng.integers(0, len(maps)))][1], rng)
        out.append(make_sample(hdr, rng).astype(np.float32))
        if time.time() - t0 > max_seconds:
            log(f"dataset: stopped at {i + 1} samples (time budget)")
            break
    data = np.stack(out)
    log(f"dataset: {len(data)} samples in {time.time() - t0:.0f} s")
    return data
