"""SfM over many synthetic scenes: defaults chosen by leave-one-seed-out, worst seed beside the median.

    python bench/sfm_seeds.py render  [--seeds 0 … 23] [--width 640 --frames 60]   # varied scenes
    python bench/sfm_seeds.py sweep   [--seeds …] [--configs NAME …]                  # ours, JSON grows
    python bench/sfm_seeds.py colmap  [--seeds …]                                      # the peer
    python bench/sfm_seeds.py choose                                                   # LOSO + plot

Each seed's scene varies what SfM accuracy depends on (``engine.synth.Variation.draw(seed)``:
texture frequency, room size, furniture, exposure, sensor noise, motion blur) and its camera path
cycles through circle_jitter, line_jitter, tum, circle and tumble. Leave-one-seed-out: for every
seed the configuration is chosen on the other seeds alone (lowest mean error among those within
the time budget) and scored on the seed left out; the median and the worst of those held-out
errors are what the defaults are expected to do on footage they were not tuned on.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import SHARED_TUM, machine  # noqa: E402

RESULTS = ROOT / "bench" / "results"
PATH_CYCLE = ["circle_jitter", "line_jitter", "tum", "circle", "tumble"]
CONFIGS = {  # name: (working width, features at 1024 px, keyframe parallax °, loop closure[, split rounds])
    "w512_f800": (512, 800, 2.5, True),
    "w512_f800_noloop": (512, 800, 2.5, False),
    "w640_f800": (640, 800, 2.5, True),
    "w512_f1600": (512, 1600, 2.5, True),
    "w640_f1600": (640, 1600, 2.5, True),
    "w640_f1600_p1.5": (640, 1600, 1.5, True),
    "w640_f800_split1": (640, 800, 2.5, True, 1),
    "w640_f800_split2": (640, 800, 2.5, True, 2),
    "w640_f800_split1_rob1": (640, 800, 2.5, True, 1, {"robust_min_dropped": 0.01}),
    "w640_f800_split1_warp1": (640, 800, 2.5, True, 1, {}, {"affine_every": 1, "template_max_deform": 2.0}),
}
"""``…_rob1`` stops the robust BA rounds once one leaves out < 1 % of the observations
(``sfm.bundle.robust_min_dropped``; the defaults run rounds until nothing changes). ``…_warp1``
re-estimates every template's affine warp every frame and re-anchors past a deformation of 2.0
(tracking ``affine_every``, ``template_max_deform``; the earlier rows ran every 3rd frame with the
warp frozen at 0.3, and were measured on the code before that change)."""
TIME_BUDGET_FACTOR = 2.0
"""Configurations slower than this many times the fastest (median wall time over the training
seeds) are not chosen: on 640-px clips the ×decode ratio measures the SfM's fixed cost, not the
per-pixel work the 6× target of 1920×960 footage is about."""


def _bench_sfm():
    """bench/sfm.py as a module (its name would shadow the package's sfm)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_sfm", Path(__file__).resolve().parent / "sfm.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def seq_dir(data: Path, seed: int, width: int, frames: int) -> Path:
    return data / "seeds" / f"s{seed:02d}_{PATH_CYCLE[seed % len(PATH_CYCLE)]}_{width}_{frames}"


def cmd_render(args):
    from panocomp.engine.synth import Variation, render_synthetic

    for seed in args.seeds:
        out = seq_dir(args.data, seed, args.width, args.frames)
        if (out / "video.mp4").is_file():
            continue
        name = PATH_CYCLE[seed % len(PATH_CYCLE)]
        path = f"tum:{SHARED_TUM}" if name == "tum" else name
        t = time.perf_counter()
        v = Variation.draw(seed)
        render_synthetic(out, path=path, frames=args.frames, width=args.width, seed=seed, samples=1,
                         env_width=16, variation=v)
        print(f"rendered {out.name} in {time.perf_counter() - t:.0f} s: {v}", flush=True)


def _results_path(args) -> Path:
    return RESULTS / f"sfm_seeds_{args.width}x{args.frames}.json"


def _load(path: Path) -> dict:
    return json.loads(path.read_text()) if path.is_file() else {"rows": []}


def cmd_sweep(args):
    run_ours = _bench_sfm().run_ours

    path = _results_path(args)
    payload = _load(path)
    done = {(r["seed"], r["config"]) for r in payload["rows"]}
    for seed in args.seeds:
        seq = seq_dir(args.data, seed, args.width, args.frames)
        if not (seq / "video.mp4").is_file():
            print(f"{seq.name}: not rendered, skipped", flush=True)
            continue
        for name in args.configs:
            if (seed, name) in done and not args.again:
                continue
            ww, feat, par, loop, *rest = CONFIGS[name]
            r = run_ours(seq, args.data / "seeds_runs" / f"{seq.name}_{name}", ww, feat, par, None, loop=loop,
                         split_rounds=rest[0] if rest else None, bundle=rest[1] if len(rest) > 1 else None,
                         tracking=rest[2] if len(rest) > 2 else None)
            r.update({"seed": seed, "config": name, "path": PATH_CYCLE[seed % len(PATH_CYCLE)],
                      "variation": json.loads((seq / "scene.json").read_text()).get("variation")})
            payload["rows"] = [x for x in payload["rows"] if (x["seed"], x["config"]) != (seed, name)] + [r]
            payload["machine"] = machine()
            path.write_text(json.dumps(payload, indent=1))
            print(f"s{seed:02d} {name}: {r['pos_mean_mm']:.3f} mm, ends {r['ends_mm']:.3f} / middle "
                  f"{r['middle_mm']:.3f}, {r['ratio_to_decode']:.1f}× decode", flush=True)


def cmd_colmap(args):
    run_colmap = _bench_sfm().run_colmap

    path = RESULTS / f"sfm_seeds_colmap_{args.width}x{args.frames}.json"
    payload = _load(path)
    done = {r["seed"] for r in payload["rows"]}
    for seed in args.seeds:
        seq = seq_dir(args.data, seed, args.width, args.frames)
        if seed in done or not (seq / "video.mp4").is_file():
            continue
        r = run_colmap(seq, args.data / "seeds_runs" / f"{seq.name}_colmap", args.step)
        r["seed"] = seed
        payload["rows"].append(r)
        payload["machine"] = machine()
        path.write_text(json.dumps(payload, indent=1))
        print(f"s{seed:02d} pycolmap: {r.get('pos_mean_mm')}", flush=True)


def leave_one_seed_out(rows: list[dict], budget: float = TIME_BUDGET_FACTOR) -> dict:
    """For each seed: the configuration chosen on the others and its error on this one."""
    configs = sorted({r["config"] for r in rows})
    seeds = sorted({r["seed"] for r in rows})
    table = {(r["seed"], r["config"]): r for r in rows}
    complete = [c for c in configs if all((s, c) in table for s in seeds)]

    def choose(train):
        wall = {c: float(np.median([table[(s, c)]["wall_s"] for s in train])) for c in complete}
        fastest = min(wall.values())
        ok = [c for c in complete if wall[c] <= budget * fastest]
        return min(ok, key=lambda c: float(np.mean([table[(s, c)]["pos_mean_mm"] for s in train])))

    held = []
    for s in seeds:
        c = choose([x for x in seeds if x != s])
        r = table[(s, c)]
        held.append({"seed": s, "chosen": c, "mm": r["pos_mean_mm"], "ends_mm": r["ends_mm"],
                     "middle_mm": r["middle_mm"], "ratio_to_decode": r["ratio_to_decode"], "path": r["path"]})
    errs = np.array([h["mm"] for h in held])
    worst = held[int(np.argmax(errs))]
    per_config = {c: {"median_mm": float(np.median([table[(s, c)]["pos_mean_mm"] for s in seeds])),
                      "worst_mm": float(np.max([table[(s, c)]["pos_mean_mm"] for s in seeds])),
                      "mean_mm": float(np.mean([table[(s, c)]["pos_mean_mm"] for s in seeds])),
                      "median_ratio": float(np.median([table[(s, c)]["ratio_to_decode"] for s in seeds]))}
                  for c in complete}
    return {"chosen_on_all": choose(seeds), "held_out": held, "median_mm": float(np.median(errs)),
            "worst_mm": float(errs.max()), "worst_seed": worst["seed"], "worst_path": worst["path"],
            "per_config": per_config, "seeds": seeds, "budget_x_fastest": budget}


def plot_spread(rows, loso, path: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    for c, st in sorted(loso["per_config"].items()):
        rr = [r for r in rows if r["config"] == c]
        x = np.array([r["ratio_to_decode"] for r in rr])
        y = np.array([r["pos_mean_mm"] for r in rr])
        sc = ax.scatter(x, y, s=8, alpha=0.35)
        col = sc.get_facecolor()[0]
        ax.errorbar([np.median(x)], [st["median_mm"]], yerr=[[st["median_mm"] - np.min(y)], [st["worst_mm"] - st["median_mm"]]],
                    fmt="o", color=col, ms=7, capsize=3, label=f"{c} (median, min–worst)")
        if c == loso["chosen_on_all"]:
            ax.scatter([np.median(x)], [st["median_mm"]], s=160, facecolors="none", edgecolors=col, lw=2)
    ax.axhline(0.5, color="grey", ls=":", lw=1)
    ax.set_yscale("log")
    ax.set_xlabel("decode + tracking + SfM ÷ merely decoding (same run)")
    ax.set_ylabel("mean position error after Sim(3) (mm)")
    ax.set_title(f"SfM over {len(loso['seeds'])} varied scenes: spread per configuration (ringed: chosen)", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")


def cmd_choose(args):
    path = _results_path(args)
    payload = _load(path)
    loso = leave_one_seed_out(payload["rows"], args.budget)
    payload["leave_one_seed_out"] = loso
    path.write_text(json.dumps(payload, indent=1))
    plot_spread(payload["rows"], loso, RESULTS / f"sfm_seeds_spread_{args.width}x{args.frames}.png")
    print(json.dumps({k: v for k, v in loso.items() if k != "held_out"}, indent=1))


def markdown(results: Path = RESULTS) -> list[str]:
    """The bench/results/sfm.md section of every sfm_seeds_*.json that has a LOSO result."""
    lines = []
    for path in sorted(results.glob("sfm_seeds_[0-9]*x*.json")):
        payload = json.loads(path.read_text())
        loso = payload.get("leave_one_seed_out")
        if not loso:
            continue
        m = payload["machine"]
        size = path.stem.split("_")[-1]
        peer = _load(results / f"sfm_seeds_colmap_{size}.json")["rows"]
        peer = {r["seed"]: r for r in peer}
        lines += [f"## {path.stem}: {len(loso['seeds'])} varied scenes, defaults by leave-one-seed-out "
                  f"(plot: sfm_seeds_spread_{size}.png)", "",
                  f"Machine: {m['cpu']}, {m['cores']} cores; date {m['date']}; command "
                  "`python bench/sfm_seeds.py render|sweep|colmap|choose`.", "",
                  f"Chosen on all seeds: **{loso['chosen_on_all']}**. Held out (each seed scored with the "
                  f"configuration chosen on the others): median **{loso['median_mm']:.3f} mm**, worst "
                  f"**{loso['worst_mm']:.3f} mm** (seed {loso['worst_seed']}, {loso['worst_path']}).", "",
                  "| configuration | median mm | worst mm | mean mm | median ×decode |", "|---|---|---|---|---|"]
        for c, st in sorted(loso["per_config"].items()):
            lines.append(f"| {c} | {st['median_mm']:.3f} | {st['worst_mm']:.3f} | {st['mean_mm']:.3f} | "
                         f"{st['median_ratio']:.1f} |")
        lines += ["", "| seed | path | chosen (on the others) | mm | ends mm | middle mm | ×decode | pycolmap mm |"
                  " texture freq. | room scale | noise | shutter |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        rows = {(r["seed"], r["config"]): r for r in payload["rows"]}
        for h in loso["held_out"]:
            v = rows[(h["seed"], h["chosen"])].get("variation") or {}
            p = peer.get(h["seed"], {})
            pm = f"{p['pos_mean_mm']:.3f}" if p.get("pos_mean_mm") is not None else (p.get("error", "–") if p else "–")
            lines.append(f"| {h['seed']} | {h['path']} | {h['chosen']} | {h['mm']:.3f} | {h['ends_mm']:.3f} | "
                         f"{h['middle_mm']:.3f} | {h['ratio_to_decode']:.1f} | {pm} | "
                         f"{v.get('texture_frequency', 1):.2f} | {v.get('room_scale', 1):.2f} | "
                         f"{v.get('noise_codes', 0):.1f} | {v.get('shutter', 0):.2f} |")
        lines += ["", "Clips of 60 frames at 640×320 (a full circle in 2 s: fast motion), rendered by "
                  "`engine.synth` with `Variation.draw(seed)`; errors after Sim(3) alignment; \"ends\" = first "
                  "and last 10 % of the frames, \"middle\" = the central 10 %. ×decode on such small clips is "
                  "dominated by the SfM's fixed cost (not comparable to the 1920×960 target); the LOSO choice "
                  f"only admits configurations within {loso['budget_x_fastest']:g}× the fastest one's median wall "
                  "time.", ""]
    return lines


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("command", choices=["render", "sweep", "colmap", "choose"])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(24)))
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--step", type=int, default=3)
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS))
    ap.add_argument("--again", action="store_true", help="sweep: rerun rows already in the JSON")
    ap.add_argument("--budget", type=float, default=TIME_BUDGET_FACTOR,
                    help="choose: admit configurations within this many times the fastest median wall "
                         "(a large value when the rows' walls were measured at different loads)")
    ap.add_argument("--data", type=Path, default=ROOT / "bench" / "data")
    args = ap.parse_args()
    {"render": cmd_render, "sweep": cmd_sweep, "colmap": cmd_colmap, "choose": cmd_choose}[args.command](args)


if __name__ == "__main__":
    main()
