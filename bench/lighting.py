"""HDR-recovery (ITM) benchmark: every method on every HDR map of ../shared/assets/hdr + synth maps.

    python bench/lighting.py [--methods gamma,regions,classical,learned,blend] [--no-synth] [--out bench/results]

For each ground-truth HDR map: an 8-bit LDR is made (auto exposure: median Rec.709 luminance → 0.18,
clip at 1, sRGB OETF, round), each method recovers HDR from it, and lighting/hdr_metrics.py measures
diffuse and glossy sphere renders (scale-invariant RMSE relative to the mean ground-truth render),
the shadow-share error (share of ground irradiance from the brightest 0.5 % of the sky), and the sun
direction error on sun scenes (only when lighting.key_light.estimate_key_light exists; else "n/a"),
from the LDR itself on the clear-sun maps and on 60 procedural hazy skies with a known sun.
Time is per frame at 1024×512 (the map's own size), wall clock, this machine. The maps in
tools/train_itm.py HOLDOUT and the synthetic maps (seeds not used in training) were never seen by the
learned model; the headline medians are over the held-out real maps. Skips cleanly when the maps are
absent. Results: bench/results/lighting.md and lighting.json. Five held-out maps are few and
alike: the evaluation over every real map, each scored by a choice made without it, is
bench/itm_loo.py (bench/results/itm_loo.md).
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from common import machine  # noqa: E402

from panocomp.engine.io import read_hdr_image  # noqa: E402
from panocomp.engine.colour import srgb_oetf  # noqa: E402
from panocomp.engine.colour import LUMA  # noqa: E402
from panocomp.lighting.hdr_metrics import lighting_errors  # noqa: E402

HDR_DIR = ROOT.parent / "shared" / "assets" / "hdr"
RESULTS = ROOT / "bench" / "results"
SUN_SCENES = {"sky.hdr", "immenstadter_horn_1k.hdr", "kiara_1_dawn_1k.hdr"}
BENCH_SYNTH = [(7, "sun"), (8, "lamp")]          # disjoint from tools/train_itm.py SYNTH_SEEDS
METRICS = ("diffuse_si_rmse", "glossy_si_rmse", "shadow_share_error")


def holdout() -> list[str]:
    sys.path.insert(0, str(ROOT / "tools"))
    from itm_training_data import HOLDOUT

    return list(HOLDOUT)


def make_ldr(hdr: np.ndarray, key: float = 0.18) -> np.ndarray:
    lum = hdr @ LUMA.astype(np.float32)
    med = float(np.median(lum))
    if not med > 0:
        med = max(float(lum.mean()), 1e-6)
    x = np.clip(hdr * np.float32(key / med), 0.0, 1.0)
    return np.clip(np.round(255.0 * srgb_oetf(x)), 0, 255).astype(np.uint8)


def synth_maps() -> list[tuple[str, np.ndarray]]:
    from panocomp.engine.gl_context import gl_unavailable_reason
    from panocomp.engine.synth import render_synthetic

    if gl_unavailable_reason():
        return []
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed, light in BENCH_SYNTH:
            d = Path(tmp) / f"s{seed}"
            render_synthetic(d, path="circle", frames=1, width=1024, seed=seed, light=light,
                             samples=1, env_width=1024, crf=28)
            out.append((f"synth_{light}_s{seed}", read_hdr_image(d / "env" / "frame_000000.exr")))
    return out


PROCEDURAL_SUN_SEEDS = range(5000, 5060)   # tools/procedural_env.py skies; the trainer's seeds are < 5000


def procedural_sun_errors() -> dict:
    """Sun direction from the 8-bit LDR of hazy procedural skies with a known sun (an aureole
    30–3000× the sky, clouds, hills or buildings); only skies whose sun disc is visible count."""
    import math

    sys.path.insert(0, str(ROOT / "tools"))
    from procedural_env import outdoor_with_sun

    from panocomp.engine.geometry import angular_distance, bearing_to_pixel
    from panocomp.lighting.key_light import estimate_key_light

    errs, missed = [], 0
    for seed in PROCEDURAL_SUN_SEEDS:
        rng = np.random.default_rng(seed)
        aureole = math.exp(rng.uniform(math.log(30.0), math.log(3000.0)))
        hdr, sun = outdoor_with_sun(rng, 1024, aureole=aureole)
        lum = hdr @ LUMA.astype(np.float32)
        u, v = bearing_to_pixel(sun, 1024, 512)
        if not lum[int(v), int(u) % 1024] > 20 * np.median(lum[:256]):
            continue                                 # behind a hill or a cloud: not a clear sun
        res = estimate_key_light(make_ldr(hdr))
        missed += not res                            # a miss counts as 180° off
        errs.append(float(np.degrees(angular_distance(res[0].direction, sun))) if res else 180.0)
    e = np.array(errs)
    return {"n": len(errs), "none_found": missed, "median_deg": float(np.median(e)),
            "p75_deg": float(np.percentile(e, 75)), "share_over_5deg": float(np.mean(e > 5.0)),
            "seeds": [PROCEDURAL_SUN_SEEDS.start, PROCEDURAL_SUN_SEEDS.stop - 1]}


def sun_dir_gt(hdr: np.ndarray) -> np.ndarray:
    """Ground-truth sun direction: luminance-weighted centroid of the brightest 0.01 % of pixels."""
    from panocomp.engine.geometry import pixel_grid_bearings

    h, w = hdr.shape[:2]
    lum = hdr @ LUMA.astype(np.float32)
    thr = np.quantile(lum, 0.9999)
    sel = lum >= thr
    d = pixel_grid_bearings(w, h)[sel]
    v = (d * lum[sel][:, None]).sum(0)
    return v / np.linalg.norm(v)


def sun_error(est: np.ndarray, gt: np.ndarray):
    """Degrees between the key light found in ``est`` and the true sun, "none found", or None
    for an image the key light refuses (nothing to find in it)."""
    from panocomp.engine.errors import InputError
    from panocomp.engine.geometry import angular_distance
    from panocomp.lighting.key_light import estimate_key_light

    try:
        lights = estimate_key_light(est)
    except InputError:
        return None
    if not lights:
        return "none found"
    return float(np.degrees(angular_distance(lights[0].direction, sun_dir_gt(gt))))


def run(methods: list[str], use_synth: bool) -> dict:
    from panocomp.lighting.itm.api import recover_hdr

    files = sorted(p for p in HDR_DIR.glob("*") if p.suffix.lower() in (".hdr", ".exr"))
    maps = [(p.name, read_hdr_image(p)) for p in files]
    if use_synth:
        maps += synth_maps()
    held = set(holdout())
    rows = []
    sun_ldr = {}       # the light stage's path: the key light of the 8-bit frame itself
    for name, gt in maps:
        ldr = make_ldr(gt)
        if name in SUN_SCENES:
            sun_ldr[name] = sun_error(ldr, gt)
        for m in methods:
            recover_hdr(ldr[:64, :128], m)               # warm up (session load) outside the timing
            t0 = time.perf_counter()
            est = recover_hdr(ldr, m)
            dt = time.perf_counter() - t0
            err = lighting_errors(est, gt)
            sun = sun_error(est, gt) if name in SUN_SCENES else None
            row = {"map": name, "method": m, "heldout": name in held or name.startswith("synth_"),
                   "real": not name.startswith("synth_"), "size": [int(gt.shape[1]), int(gt.shape[0])],
                   "seconds": dt, "sun_error_deg": sun, **err}
            rows.append(row)
            print(f"{name:28s} {m:9s} diff {err['diffuse_si_rmse']:.3f} gloss {err['glossy_si_rmse']:.3f} "
                  f"share {err['shadow_share_gt']:.3f}/{err['shadow_share_est']:.3f} "
                  f"err {err['shadow_share_error']:.3f} {dt * 1000:.0f} ms", flush=True)
    summary = {}
    groups = {"heldout_real": lambda r: r["heldout"] and r["real"],
              "heldout_all": lambda r: r["heldout"],
              "all": lambda r: True}
    for m in methods:
        summary[m] = {}
        for g, pred in groups.items():
            sel = [r for r in rows if r["method"] == m and pred(r)]
            summary[m][g] = {k: float(np.median([r[k] for r in sel])) for k in METRICS} if sel else {}
            summary[m][g]["n"] = len(sel)
        suns = [r["sun_error_deg"] for r in rows if r["method"] == m and isinstance(r["sun_error_deg"], float)]
        summary[m]["sun_error_deg_median"] = float(np.median(suns)) if suns else "n/a"
        ts = [r["seconds"] for r in rows if r["method"] == m and r["size"] == [1024, 512]]
        summary[m]["seconds_per_1024x512"] = float(np.median(ts)) if ts else None
    found = [v for v in sun_ldr.values() if isinstance(v, float)]
    procedural = procedural_sun_errors() if use_synth else None
    return {"schema_version": 1, "machine": machine(), "holdout": sorted(held),
            "sun_from_ldr": {"per_map": sun_ldr, "median": float(np.median(found)) if found else "n/a",
                             "procedural": procedural},
            "ldr": "median Rec.709 luminance → 0.18, clip to [0, 1], sRGB OETF, 8 bit",
            "key_light": "lighting.key_light.estimate_key_light",
            "summary": summary, "rows": rows}


def write_md(res: dict, path: Path) -> None:
    m = res["machine"]
    lines = ["# Lighting benchmark: HDR recovery (inverse tone mapping)", "",
             f"- Date: {m['date']}; machine: {m['cpu']}, {m['cores']} cores; Python {m['python']}",
             f"- Command: `{m['command']}`",
             f"- LDR: {res['ldr']}",
             f"- Held-out maps (never seen in training): {', '.join(res['holdout'])}; synthetic maps "
             "use seeds not in training.",
             f"- Sun direction: {res['key_light']}", "",
             "## Medians on the held-out real maps (targets: diffuse ≤ 0.20, shadow share ≤ 0.08)", "",
             "| method | diffuse si-RMSE | glossy si-RMSE | shadow-share error | sun error (°) | s / 1024×512 frame |",
             "|---|---|---|---|---|---|"]
    for meth, s in res["summary"].items():
        h = s["heldout_real"]
        sun = s["sun_error_deg_median"]
        sun = f"{sun:.1f}" if isinstance(sun, float) else sun
        t = s["seconds_per_1024x512"]
        t = "n/a" if t is None else f"{t:.3f}"
        lines.append(f"| {meth} | {h['diffuse_si_rmse']:.3f} | {h['glossy_si_rmse']:.3f} | "
                     f"{h['shadow_share_error']:.3f} | {sun} | {t} |")
    lines.append("")
    for meth, s in res["summary"].items():
        h = s["heldout_real"]
        ok_d, ok_s = h["diffuse_si_rmse"] <= 0.20, h["shadow_share_error"] <= 0.08
        lines.append(f"- {meth}: diffuse target {'met' if ok_d else 'missed'}, shadow-share target "
                     f"{'met' if ok_s else 'missed'}")
    sl = res.get("sun_from_ldr")
    if sl:
        fmt = lambda v: f"{v:.1f}" if isinstance(v, float) else str(v)
        lines += ["", "## Sun direction on the clear-sun maps (target ≤ 5° median)", "",
                  "From the 8-bit LDR itself, as the light stage finds the key light in video frames, "
                  "and from each method's recovered HDR (the per-map column below).", "",
                  "| map | from the LDR (°) |", "|---|---|"]
        lines += [f"| {k} | {fmt(v)} |" for k, v in sl["per_map"].items()]
        lines.append(f"| **median** | **{fmt(sl['median'])}** |")
        pr = sl.get("procedural")
        if pr:
            lines += ["", f"Procedural hazy skies with a visible sun (tools/procedural_env.py "
                      f"`outdoor_with_sun`, seeds {pr['seeds'][0]}–{pr['seeds'][1]}, n = {pr['n']}): "
                      f"median {pr['median_deg']:.2f}°, 75th percentile {pr['p75_deg']:.2f}°, "
                      f"{100 * pr['share_over_5deg']:.0f} % over 5°, no light found in {pr['none_found']} "
                      "(counted as 180°)."]
    for g, title in (("heldout_all", "held-out real + synthetic"), ("all", "all maps (training maps included)")):
        lines += ["", f"## Medians on {title}", "", "| method | n | diffuse | glossy | shadow share |",
                  "|---|---|---|---|---|"]
        for meth, s in res["summary"].items():
            h = s[g]
            lines.append(f"| {meth} | {h['n']} | {h['diffuse_si_rmse']:.3f} | {h['glossy_si_rmse']:.3f} "
                         f"| {h['shadow_share_error']:.3f} |")
    lines += ["", "## Per map", "", "| map | held out | method | diffuse | glossy | share gt | share est | "
              "share err | sun (°) | ms |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in res["rows"]:
        sun = r["sun_error_deg"]
        sun = "n/a" if sun is None else (f"{sun:.1f}" if isinstance(sun, float) else sun)
        lines.append(f"| {r['map']} | {'yes' if r['heldout'] else ''} | {r['method']} | {r['diffuse_si_rmse']:.3f} "
                     f"| {r['glossy_si_rmse']:.3f} | {r['shadow_share_gt']:.3f} | {r['shadow_share_est']:.3f} "
                     f"| {r['shadow_share_error']:.3f} | {sun} | {r['seconds'] * 1000:.0f} |")
    path.write_text("\n".join(lines) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--methods", default="gamma,regions,classical,learned,blend")
    ap.add_argument("--no-synth", action="store_true")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    if not HDR_DIR.is_dir():
        print(f"skipped: no HDR maps at {HDR_DIR}")
        return 0
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    from panocomp.lighting.itm.learned import model_available

    if not model_available():
        print("learned model missing (resources/models/itm.onnx): skipping learned and blend")
        methods = [m for m in methods if m not in ("learned", "blend")]
    res = run(methods, not args.no_synth)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "lighting.json").write_text(json.dumps(res, indent=2) + "\n")
    write_md(res, args.out / "lighting.md")
    print((args.out / "lighting.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
