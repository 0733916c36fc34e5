"""Leave-one-map-out benchmark of HDR recovery (lighting.itm) over every real map in ../shared/assets/hdr.

    python bench/itm_loo.py [--procedural 4] [--out bench/results]

For each real HDR map an 8-bit LDR is made as a camera would (auto exposure: the log-average
luminance → 0.18, the protocol of issue 17; and the median → 0.18, bench/lighting.py's), clipped
at 1, sRGB, 8 bit. The ``regions`` method (lighting/itm/expansion.py) has five numbers, one
switch and the glare model's slope and core (``GRID``; ``--glare-slopes 3`` forces the glare model on); for each map M they are chosen on the *other* real maps (both exposures) and
``--procedural`` maps of tools/procedural_env.py (which train, never score), by

    median diffuse si-RMSE + median shadow-share error + mean max(0, diffuse − gamma's − 0.02)

(the last term: never worse than doing nothing), and M is scored with them at full resolution
(lighting/hdr_metrics.py: diffuse and glossy sphere renders, shadow share; sun direction from
the recovered HDR on the clear-sun maps). The selection runs on a fast linear evaluator (each
region's excess energy is one coefficient: renders and the upper hemisphere are linear in it),
built from the method's own terms (``expansion_terms``). ``gamma`` (the inverse response alone)
and ``classical`` need no choice; ``learned`` / ``blend`` are listed too, but their model was
trained on ten of these maps, so only their five hold-out maps (tools/itm_training_data.py
HOLDOUT) are honest and they are flagged. The final parameters (chosen on all maps) are printed
for lighting/itm/expansion.py. LDRs are cached in bench/data/itm_loo/. Results:
bench/results/itm_loo.md and itm_loo.json (machine, command, date).
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import sys
import time
from pathlib import Path

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")      # many small products: threads only contend on a shared machine

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import machine  # noqa: E402

from panocomp.engine.colour import LUMA, srgb_oetf  # noqa: E402

HDR_DIR = ROOT.parent / "shared" / "assets" / "hdr"
RESULTS = ROOT / "bench" / "results"
CACHE = ROOT / "bench" / "data" / "itm_loo"
EXPOSURES = ("logavg", "median")          # the first is scored in the headline
SUN_SCENES = {"sky.hdr", "immenstadter_horn_1k.hdr", "kiara_1_dawn_1k.hdr"}
GRID = {"log_ratio": (2.0, 2.5, 3.0, 3.5, 4.0), "size_exponent": (0.25, 0.5), "colour_weight": (1.0, 2.0, 4.0),
        "energy_cap": (3.0, 5.0, float("inf")), "source_deg": (2.0, 6.0, 20.0, float("inf")),
        "glare_exponent": (0.0,), "per_channel": (False,), "glare_slope": (0.0, 2.5, 3.0), "core_deg": (0.27,)}
PROCEDURAL_SEEDS = 7000                    # tools/procedural_env.py; the trainer's seeds are < 5000
LOW_WIDTH = 128                            # the sphere renders' map width (hdr_metrics default)
SHARE_CANDIDATES = 6000
DENSE_REGIONS = 48                         # regions whose sphere renders the fast evaluator keeps
METRICS = ("diffuse_si_rmse", "glossy_si_rmse", "shadow_share_error")


def make_ldr(hdr: np.ndarray, exposure: str) -> np.ndarray:
    y = np.maximum(hdr @ LUMA.astype(np.float32), 0.0)
    key = float(np.exp(np.log(np.maximum(y, 1e-6)).mean())) if exposure == "logavg" else float(np.median(y))
    x = np.clip(hdr * np.float32(0.18 / max(key, 1e-6)), 0.0, 1.0)
    return np.clip(np.round(255.0 * srgb_oetf(x)), 0, 255).astype(np.uint8)


def cached_ldr(name: str, hdr: np.ndarray, exposure: str, stamp: str) -> np.ndarray:
    f = CACHE / f"{Path(name).stem}_{exposure}_{stamp}.npz"
    if f.is_file():
        return np.load(f)["ldr"]
    ldr = make_ldr(hdr, exposure)
    CACHE.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(f, ldr=ldr)
    return ldr


# --------------------------------------------------------------------------------------------
# the fast evaluator


class FastMap:
    """One LDR with its ground truth: for every (source_deg, per_channel) the renders and the
    upper-hemisphere luminance as linear functions of each region's excess energy."""

    def __init__(self, name: str, exposure: str, ldr: np.ndarray, gt: np.ndarray):
        import scipy.sparse as sp

        from panocomp.engine.geometry import pixel_grid_bearings, row_solid_angles
        from panocomp.lighting.hdr_metrics import DEFAULT_VIEWS, TOP_FRACTION, downsample_env, shadow_share, sphere_kernels
        from panocomp.lighting.itm.expansion import ExpansionParams, expansion_terms
        from panocomp.lighting.itm.features import linearise
        from panocomp.lighting.itm.regions import find_regions

        self.name, self.exposure = name, exposure
        h, w = ldr.shape[:2]
        lin = linearise(ldr).astype(np.float64)
        regions = find_regions(ldr, lin, glare=True)
        self.regions = regions
        sa = np.broadcast_to(row_solid_angles(w, h)[:, None], (h, w))
        y = lin @ LUMA
        self.unclipped = float((y * sa).sum() - regions.clip_energy[1:].sum())
        kd, kg = sphere_kernels(LOW_WIDTH, 32, tuple(float(v) for v in DEFAULT_VIEWS), 64.0)
        low = lambda img: downsample_env(img.astype(np.float32), LOW_WIDTH).reshape(-1, 3).astype(np.float64)
        lin_low, gt_low = low(lin), low(gt)
        self.base_d, self.base_g = kd @ lin_low, kg @ lin_low
        self.gt_d, self.gt_g = kd @ gt_low, kg @ gt_low
        self.gt_share = shadow_share(gt)
        mask = regions.labels > 0
        hu = h // 2
        up_dirs = pixel_grid_bearings(w, h)[:hu]
        sau = sa[:hu].ravel()
        wc = np.maximum(up_dirs[..., 1], 0.0).ravel() * sau
        self.budget = TOP_FRACTION * float(sau.sum())
        y0 = y[:hu].ravel()
        self.total0 = float(y0 @ wc)
        un = np.flatnonzero(~mask[:hu].ravel())
        order = un[np.argsort(-y0[un], kind="stable")]
        n_un = int(np.searchsorted(np.cumsum(sau[order]), self.budget)) + 2
        pix = np.flatnonzero(mask.ravel())
        up = pix < hu * w
        cand = np.concatenate([order[:n_un], pix[up]])
        self.y0, self.wc, self.sa = y0[cand], wc[cand], sau[cand]
        rows, cols = np.minimum((np.arange(h) * (LOW_WIDTH // 2)) // h, LOW_WIDTH // 2 - 1), \
            np.minimum((np.arange(w) * LOW_WIDTH) // w, LOW_WIDTH - 1)
        cells = rows[:, None] * LOW_WIDTH + cols[None, :]
        cell = cells[mask]
        cell_sa = np.bincount(cells.ravel(), sa.ravel(), LOW_WIDTH * LOW_WIDTH // 2)[cell]
        lab = regions.labels[mask]
        n = regions.n + 1
        # the largest regions' render rows are precomputed; the many small ones go through the
        # few low-resolution cells they touch
        big = np.zeros(n, bool)
        big[np.argsort(-regions.clip_energy)[:DENSE_REGIONS]] = True
        big[0] = False
        small_px = ~big[lab]
        touched, small_cell = np.unique(cell[small_px], return_inverse=True)
        self.big = np.flatnonzero(big)
        self.kd_t, self.kg_t = kd[:, touched].astype(np.float64), kg[:, touched].astype(np.float64)
        self.terms = {}
        for p, pc, gs, cd in itertools.product(GRID["source_deg"], GRID["per_channel"], GRID["glare_slope"],
                                               GRID["core_deg"]):
                _, _, weight, norm, _ = expansion_terms(
                    ldr, ExpansionParams(source_deg=p, per_channel=pc, glare_slope=gs, core_deg=cd), regions)
                pat = lin[mask] * weight[mask] / np.where(norm[lab] > 0, norm[lab], 1.0)[:, None]
                val = pat * (sa[mask] / cell_sa)[:, None]     # low-resolution radiance per unit excess
                big_d = np.zeros((len(self.big), kd.shape[0], 3))
                big_g = np.zeros_like(big_d)
                small_mats = []
                for c in range(3):
                    full = sp.csr_matrix((val[:, c], (lab, cell)), shape=(n, LOW_WIDTH * LOW_WIDTH // 2))[self.big]
                    big_d[..., c], big_g[..., c] = (full @ kd.T), (full @ kg.T)
                    small_mats.append(sp.csr_matrix((val[small_px, c], (small_cell, lab[small_px])),
                                                    shape=(len(touched), n)))
                yu = (pat @ LUMA)[up]
                ymat = sp.csr_matrix((yu, (np.arange(len(yu)) + n_un, lab[up])), shape=(len(cand), n))
                dtot = np.bincount(lab[up], yu * wc[pix[up]], n)
                self.terms[(p, pc, gs, cd)] = (big_d, big_g, small_mats, ymat, dtot)

    def errors(self, params) -> tuple[float, float, float]:
        from panocomp.lighting.hdr_metrics import si_rmse
        from panocomp.lighting.itm.expansion import region_ratios

        ratio = region_ratios(self.regions, self.unclipped, params)
        c = (ratio - 1.0) * self.regions.clip_energy
        c[0] = 0.0
        big_d, big_g, small_mats, ymat, dtot = self.terms[(params.source_deg, params.per_channel,
                                                     params.glare_slope, params.core_deg)]
        cb = c[self.big]
        extra = np.stack([m @ c for m in small_mats], axis=-1)
        de = self.base_d + np.tensordot(cb, big_d, 1) + self.kd_t @ extra
        ge = self.base_g + np.tensordot(cb, big_g, 1) + self.kg_t @ extra
        share = _top_share(self.y0 + ymat @ c, self.wc, self.sa, self.budget, self.total0 + float(dtot @ c))
        return si_rmse(de, self.gt_d), si_rmse(ge, self.gt_g), abs(share - self.gt_share)


def _top_share(y, wc, sa, budget, total) -> float:
    """hdr_metrics.shadow_share on the candidate pixels (the top fraction's ties broken by order)."""
    if total <= 0:
        return 0.0
    if len(y) > SHARE_CANDIDATES:
        idx = np.argpartition(-y, SHARE_CANDIDATES)[:SHARE_CANDIDATES]
        order = idx[np.argsort(-y[idx], kind="stable")]
        if sa[order].sum() < budget:
            order = np.argsort(-y, kind="stable")
    else:
        order = np.argsort(-y, kind="stable")
    cum = np.cumsum(sa[order])
    k = min(int(np.searchsorted(cum, budget)), len(order) - 1)
    top = float((y[order[:k]] * wc[order[:k]]).sum())
    rest = budget - (cum[k - 1] if k else 0.0)
    top += float(y[order[k]] * wc[order[k]]) * min(max(rest / sa[order[k]], 0.0), 1.0)
    return top / total


# --------------------------------------------------------------------------------------------
# leave one map out


def grid_params():
    from panocomp.lighting.itm.expansion import ExpansionParams

    keys = list(GRID)
    return [ExpansionParams(**dict(zip(keys, vals))) for vals in itertools.product(*GRID.values())]


def objective(err: np.ndarray, gamma_diffuse: np.ndarray) -> np.ndarray:
    """(G,) score of every grid point from its (G, M, 3) errors on M training LDRs."""
    d, s = err[..., 0], err[..., 2]
    return np.median(d, -1) + np.median(s, -1) + np.mean(np.maximum(0.0, d - gamma_diffuse - 0.02), -1)


def full_errors(est: np.ndarray, gt: np.ndarray, name: str, bench_lighting) -> dict:
    from panocomp.lighting.hdr_metrics import lighting_errors

    row = lighting_errors(est, gt)
    row["sun_error_deg"] = bench_lighting.sun_error(est, gt) if name in SUN_SCENES else None
    return row


def _bench_lighting():
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_lighting", ROOT / "bench" / "lighting.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def run(n_procedural: int) -> dict:
    from panocomp.engine.io import read_hdr_image
    from panocomp.lighting.itm.api import recover_hdr
    from panocomp.lighting.itm.expansion import expand_regions
    from panocomp.lighting.itm.learned import model_available

    bl = _bench_lighting()
    files = sorted(p for p in HDR_DIR.glob("*") if p.suffix.lower() in (".hdr", ".exr"))
    real = {p.name: read_hdr_image(p) for p in files}
    stamps = {p.name: f"{p.stat().st_size}" for p in files}
    t0 = time.perf_counter()
    fast: list[FastMap] = []
    for name, gt in real.items():
        for e in EXPOSURES:
            fast.append(FastMap(name, e, cached_ldr(name, gt, e, stamps[name]), gt))
            print(f"prepared {name} ({e}) {time.perf_counter() - t0:.0f} s", flush=True)
    if n_procedural:
        sys.path.insert(0, str(ROOT / "tools"))
        from procedural_env import procedural_map

        for i in range(n_procedural):
            kind, gt = procedural_map(np.random.default_rng(PROCEDURAL_SEEDS + i), 1024)
            fast.append(FastMap(f"procedural_{kind}_{PROCEDURAL_SEEDS + i}", "logavg", make_ldr(gt, "logavg"), gt))
    grid = grid_params()
    t1 = time.perf_counter()
    err = np.array([[fm.errors(g) for fm in fast] for g in grid])          # (G, M, 3)
    ones = ExpansionParamsGamma()
    gam = np.array([fm.errors(ones) for fm in fast])
    t_grid = time.perf_counter() - t1
    print(f"grid of {len(grid)} on {len(fast)} LDRs: {t_grid:.0f} s", flush=True)
    names = np.array([fm.name for fm in fast])
    held = set(bl.holdout())
    rows, chosen = [], {}
    for name, gt in real.items():
        train = names != name
        gi = int(np.argmin(objective(err[:, train], gam[train, 0])))
        params = grid[gi]
        chosen[name] = params.to_dict()
        for e in EXPOSURES:
            ldr = cached_ldr(name, gt, e, stamps[name])
            ests = {"regions": expand_regions(ldr, params), "gamma": recover_hdr(ldr, "gamma"),
                    "classical": recover_hdr(ldr, "classical")}
            if model_available():
                ests["learned"] = recover_hdr(ldr, "learned")
                ests["blend"] = recover_hdr(ldr, "blend")
            for meth, est in ests.items():
                r = full_errors(est, gt, name, bl)
                rows.append({"map": name, "exposure": e, "method": meth,
                             "honest": meth not in ("learned", "blend") or name in held, **r})
            g = next(r for r in rows if r["map"] == name and r["exposure"] == e and r["method"] == "gamma")
            rr = next(r for r in rows if r["map"] == name and r["exposure"] == e and r["method"] == "regions")
            print(f"{name:28s} {e:6s} regions diff {rr['diffuse_si_rmse']:.3f} share {rr['shadow_share_error']:.3f}"
                  f" | gamma {g['diffuse_si_rmse']:.3f} {g['shadow_share_error']:.3f}  ({params.to_dict()})", flush=True)
    final = grid[int(np.argmin(objective(err, gam[:, 0])))]
    return {"schema_version": 1, "machine": machine(), "exposures": list(EXPOSURES),
            "ldr": "auto exposure (log-average or median luminance → 0.18), clip to [0, 1], sRGB OETF, 8 bit",
            "grid": {k: [v if np.isfinite(v) else None for v in vals] for k, vals in GRID.items()},
            "objective": "median diffuse + median shadow-share error + mean max(0, diffuse − gamma − 0.02)",
            "procedural_training_maps": n_procedural, "real_maps": list(real), "holdout_of_learned": sorted(held),
            "chosen_per_fold": chosen, "final_params": final.to_dict(), "grid_seconds": round(t_grid, 1),
            "summary": summarise(rows, sorted(held)), "rows": rows}


def ExpansionParamsGamma():
    """Parameters under which ``regions`` is the inverse response alone (every R_b = 1)."""
    from panocomp.lighting.itm.expansion import ExpansionParams

    return ExpansionParams(log_ratio=-50.0, size_exponent=0.0, colour_weight=0.0, energy_cap=0.0,
                           source_deg=GRID["source_deg"][0], per_channel=GRID["per_channel"][0],
                           glare_slope=GRID["glare_slope"][0], core_deg=GRID["core_deg"][0])


def summarise(rows: list[dict], holdout: list[str]) -> dict:
    """Medians per exposure and method over all real maps, and over the learned model's hold-out
    (the five maps every method can be compared on honestly)."""
    out = {}
    for e in EXPOSURES:
        gamma = {r["map"]: r["diffuse_si_rmse"] for r in rows if r["exposure"] == e and r["method"] == "gamma"}
        for subset in ("all", "holdout"):
            for meth in sorted({r["method"] for r in rows}):
                sel = [r for r in rows if r["exposure"] == e and r["method"] == meth
                       and (subset == "all" or r["map"] in holdout)]
                if not sel:
                    continue
                d = np.array([r["diffuse_si_rmse"] for r in sel])
                vs = np.array([r["diffuse_si_rmse"] - gamma[r["map"]] for r in sel])
                suns = [r["sun_error_deg"] for r in sel if isinstance(r["sun_error_deg"], float)]
                out[f"{e}:{subset}:{meth}"] = {
                    "n": len(sel), "honest": all(r["honest"] for r in sel),
                    **{f"median_{k}": float(np.median([r[k] for r in sel])) for k in METRICS},
                    "worst_diffuse": float(d.max()), "worst_diffuse_map": sel[int(np.argmax(d))]["map"],
                    "worst_vs_gamma": float(vs.max()), "worst_vs_gamma_map": sel[int(np.argmax(vs))]["map"],
                    "sun_error_deg_median": float(np.median(suns)) if suns else None,
                    "sun_found": f"{len(suns)}/{sum(1 for r in sel if r['map'] in SUN_SCENES)}"}
    return out


def write_md(res: dict, path: Path) -> None:
    m = res["machine"]
    s = res["summary"]
    lines = ["# HDR recovery, leave one map out (issue 17)", "",
             f"- Date: {m['date']}; machine: {m['cpu']}, {m['cores']} cores; Python {m['python']}",
             f"- Command: `{m['command']}`",
             f"- LDR: {res['ldr']}; real maps: {len(res['real_maps'])} (every map in ../shared/assets/hdr); "
             f"procedural training maps: {res['procedural_training_maps']} (train only, never scored)",
             f"- `regions` (lighting/itm/expansion.py): its parameters chosen per map on the other maps by "
             f"{res['objective']}, over the grid {json.dumps(res['grid'])}",
             "- `learned` / `blend`: their model was trained on ten of these maps; rows marked * are "
             "maps it saw, only the others (its hold-out) are honest", "",
             "## Summary (targets: median diffuse ≤ 0.20, shadow share ≤ 0.08, no map worse than gamma by > 0.02)", "",
             "Maps: *all* = the 15 real maps; *hold-out* = the five the learned model never saw "
             f"({', '.join(res['holdout_of_learned'])}), where every method is scored honestly. "
             "A method marked * was trained on some maps of its row.", "",
             "| exposure | maps | method | n | diffuse (median) | glossy | shadow share | worst diffuse (map) | worst vs gamma (map) | sun ° (median, found) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for key, v in s.items():
        e, subset, meth = key.split(":")
        label = meth + ("" if v["honest"] else "*")
        sun = "n/a" if v["sun_error_deg_median"] is None else f"{v['sun_error_deg_median']:.1f} ({v['sun_found']})"
        lines.append(f"| {e} | {subset} | {label} | {v['n']} | {v['median_diffuse_si_rmse']:.3f} | {v['median_glossy_si_rmse']:.3f} "
                     f"| {v['median_shadow_share_error']:.3f} | {v['worst_diffuse']:.3f} ({v['worst_diffuse_map']}) "
                     f"| {v['worst_vs_gamma']:+.3f} ({v['worst_vs_gamma_map']}) | {sun} |")
    lines += ["", f"Final parameters (chosen on all maps, in lighting/itm/expansion.py): `{json.dumps(res['final_params'])}`",
              "", "## Per map", "",
              "| map | exposure | method | diffuse | glossy | share gt | share est | share err | sun (°) |",
              "|---|---|---|---|---|---|---|---|---|"]
    for r in res["rows"]:
        sun = r["sun_error_deg"]
        sun = "n/a" if sun is None else (f"{sun:.1f}" if isinstance(sun, float) else sun)
        star = "" if r["honest"] else "*"
        lines.append(f"| {r['map']} | {r['exposure']} | {r['method']}{star} | {r['diffuse_si_rmse']:.3f} | "
                     f"{r['glossy_si_rmse']:.3f} | {r['shadow_share_gt']:.3f} | {r['shadow_share_est']:.3f} | "
                     f"{r['shadow_share_error']:.3f} | {sun} |")
    lines += ["", "## Parameters chosen per held-out map", "", "| map | a | k | β | Γ | τ (°) | g | per channel | glare p | θ_c (°) |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for name, p in res["chosen_per_fold"].items():
        lines.append(f"| {name} | {p['a']} | {p['k']} | {p['beta']} | {p['gamma_cap']} | {p['tau_deg']} | {p['g']} "
                     f"| {p['per_channel']} | {p.get('p', 0.0)} | {p.get('core_deg', '')} |")
    path.write_text("\n".join(lines) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--procedural", type=int, default=4, help="procedural training maps (never scored)")
    ap.add_argument("--out", type=Path, default=RESULTS)
    ap.add_argument("--resummarise", action="store_true",
                    help="recompute the summary and the markdown from the rows of OUT/itm_loo.json")
    ap.add_argument("--glare-slopes", type=float, nargs="+", default=None,
                    help="replace the grid's glare slopes p (e.g. 3 alone: the glare model forced on)")
    args = ap.parse_args(argv)
    if args.glare_slopes:
        GRID["glare_slope"] = tuple(args.glare_slopes)
    if args.resummarise:
        res = json.loads((args.out / "itm_loo.json").read_text())
        res["summary"] = summarise(res["rows"], res["holdout_of_learned"])
        (args.out / "itm_loo.json").write_text(json.dumps(res, indent=1) + "\n")
        write_md(res, args.out / "itm_loo.md")
        print((args.out / "itm_loo.md").read_text().split("## Per map")[0])
        return 0
    if not HDR_DIR.is_dir() or not any(HDR_DIR.glob("*.hdr")):
        print(f"skipped: no HDR maps at {HDR_DIR}")
        return 0
    res = run(args.procedural)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "itm_loo.json").write_text(json.dumps(res, indent=1, default=float) + "\n")
    write_md(res, args.out / "itm_loo.md")
    print((args.out / "itm_loo.md").read_text().split("## Per map")[0])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
